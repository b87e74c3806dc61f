"""One simulated slot of every run (:class:`Block`) and the measured controls it carries."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel
from estimators.models import OdometryBlock, integrate_vehicle

__all__ = ["Block", "RangeStats", "measured_controls"]

@dataclass
class RangeStats:
    """What happened to this slot's exchange in each run (for diagnostics and tests)."""

    attempted: np.ndarray  # (B,) bool: a target was scheduled in a complete slot
    delivered: np.ndarray  # (B,) bool: a range and message reached the CAUV
    lost: np.ndarray  # (B,) packet loss
    out_of_range: np.ndarray  # (B,) beyond max_range
    late: np.ndarray  # (B,) travel time longer than the guard time
    outlier: np.ndarray  # (B,) multipath outlier added
    true_range: np.ndarray  # (B,) distance travelled by the signal
    travel_time: np.ndarray  # (B,) s


@dataclass
class Block:
    """One simulated slot of every run.

    ``truth`` is for metrics, rendering and rewards only; estimators get
    ``odometry()`` and ``events``.
    """

    k0: int
    T: int
    t0: float
    dt: float
    truth: np.ndarray  # (B, T+1, N, 3) true poses at sub-steps 0..T
    u_src: np.ndarray  # (B or 1, T, N, 3) true controls (1: open loop, shared by every run)
    u_meas: np.ndarray  # (B, T, N, 3)
    q: tuple[float, float, float]
    target: np.ndarray  # (B,) FAUV index ranged in this slot, 0 = silence
    events: list = field(default_factory=list)
    ranges: RangeStats | None = None
    surfaced: np.ndarray | None = None  # (B, T+1, N) bool: at the surface (GPS available)
    away: np.ndarray | None = None  # (B, T, N) bool: not at depth during step i
    away_steps: np.ndarray | None = None  # (B, N) int: steps away from depth (sum of away)
    #: (B, T+1, N) bool: at the surface with the GPS receiver acquired (fixes possible;
    #: ``surfaced`` for at least ``gps.acquisition_time``)
    acquired: np.ndarray | None = None
    _odo: OdometryBlock | None = None
    _odo_raw: np.ndarray | None = None  # the measured controls' chain from the origin
    _truth_c: np.ndarray | None = None

    @property
    def u_true(self) -> np.ndarray:
        """True controls (B, T, N, 3) (a broadcast view when shared by every run)."""
        B = self.truth.shape[0]
        return self.u_src if self.u_src.shape[0] == B else \
            np.broadcast_to(self.u_src, (B,) + self.u_src.shape[1:])

    @property
    def truth_complex(self) -> np.ndarray:
        """True positions x + i y at sub-steps 1 .. T, (B, N, T) complex, time innermost
        (metrics only)."""
        if self._truth_c is None:
            self._truth_c = self.truth_complex_of(self.truth.shape[2])
        return self._truth_c

    def truth_complex_of(self, V: int) -> np.ndarray:
        """:attr:`truth_complex` of the first ``V`` vehicles, (B, V, T) (for a cost that
        reads only those)."""
        if V == self.truth.shape[2] and self._truth_c is not None:
            return self._truth_c
        c = np.empty((self.truth.shape[0], V, self.T), complex)
        _truth_complex_kernel(self.truth, c)
        return c

    def odometry(self) -> OdometryBlock:
        """The measured controls, integrated once and shared by every estimator."""
        if self._odo is None:
            self._odo = OdometryBlock(self.u_meas, self.dt, self.q, raw=self._odo_raw)
        return self._odo

    @property
    def surface_seconds(self) -> np.ndarray:
        """(B, N) seconds each vehicle spent away from depth (ascending, surfaced, diving)."""
        steps = self.away.sum(axis=1) if self.away_steps is None else self.away_steps
        return steps * self.dt


@batch_kernel("bb", work="8 * out.size")
@njit(cache=True, nogil=True)
def _truth_complex_kernel(truth, out):  # the first out.shape[1] vehicles
    B, N, _ = out.shape
    T1 = truth.shape[1]
    for b in range(B):
        for n in range(N):
            for t in range(1, T1):
                out[b, n, t - 1] = complex(truth[b, t, n, 0], truth[b, t, n, 1])


@batch_kernel("ab-bb--bb", work="8 * out.size // 3")  # u_true: (B or 1, T, N, 3)
@njit(cache=True, nogil=True)
def _measure_kernel(u_true, noise, sq, bias, scale, scaled, dt, out, raw):
    """Measured controls: (1 + scale) u_true + sqrt(q_n) * standard normal draws on the
    velocities (``scale`` (B, N): speed scale errors, read only when ``scaled``), u_true +
    noise + the gyro bias on the turn rate (``sq`` (N, 3): each vehicle's own noise); and
    their raw chain from the origin (:func:`estimators.models.integrate`)."""
    B, T, N, _ = out.shape
    shared = u_true.shape[0] == 1
    for b in range(B):
        ub = 0 if shared else b
        for t in range(T):
            for n in range(N):
                for i in range(2):
                    u = u_true[ub, t, n, i] * (1.0 + scale[b, n]) if scaled else \
                        u_true[ub, t, n, i]
                    out[b, t, n, i] = u + np.float64(noise[b, t, n, i]) * sq[n, i]
                out[b, t, n, 2] = u_true[ub, t, n, 2] + np.float64(noise[b, t, n, 2]) * sq[n, 2]
                out[b, t, n, 2] += bias[b, n]
        for n in range(N):
            integrate_vehicle(out, b, n, 0.0, 0.0, 0.0, dt, raw)


_NO_SCALE = np.zeros((1, 1))  # the scale argument of a World without speed scale errors


def measured_controls(u_src: np.ndarray, noise: np.ndarray, sq: np.ndarray, bias: np.ndarray,
                      dt: float, scale: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Measured controls (B, T, N, 3) from true ones ``u_src`` (B or 1, T, N, 3), standard
    normal ``noise`` (B, T, N, 3) scaled by ``sq`` (N, 3) (each vehicle's standard
    deviations; a (3,) row is used for every vehicle), the gyro ``bias`` (B, N) and the
    speed ``scale`` errors (B, N) (None or all zero: nothing scaled); and their raw
    chain from the origin (B, T + 1, N, 3): the odometry every estimator reads."""
    B, T, N, _ = noise.shape
    if sq.shape != (N, 3):
        sq = np.ascontiguousarray(np.broadcast_to(sq, (N, 3)), dtype=np.float64)
    u_meas = np.empty((B, T, N, 3))
    raw = np.empty((B, T + 1, N, 3))
    scaled = scale is not None and bool(np.any(scale))  # all zero: nothing to scale
    _measure_kernel(u_src, noise, sq, bias,
                    np.ascontiguousarray(scale, dtype=np.float64) if scaled else _NO_SCALE,
                    scaled, dt, u_meas, raw)
    return u_meas, raw
