"""The 5-state local filter of the bias-augmented estimators (:mod:`estimators.bias_augmented`):
its kernels, the shared helpers and the base class; ``prediction_bias`` is the base itself."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .base import Estimator
from .ekf import block_diag, joseph_update, range_measurement, range_row, symmetrize_run
from .events import GpsEvent, RangeEvent
from .models import f64
from .validation import number

__all__ = ["BiasAugmented", "PredictionBias", "vehicle_window", "local_kernel", "bias_step",
           "DEFAULT_BIAS_STD", "DEFAULT_BIAS_RW"]

#: prior standard deviations of (speed scale error, gyro bias [rad/s]) by default
DEFAULT_BIAS_STD = (0.02, 0.002)
#: random-walk densities of (speed scale error [1/s], gyro bias [rad^2/s^3]) by default
DEFAULT_BIAS_RW = (1e-7, 1e-9)


@njit(cache=True, inline="always")
def _add_pose_noise(P, o, c, sn, dt, qx, qy, qt):
    """G Q G^T onto the pose block at offset ``o`` of ``P`` (in place): the body-frame
    velocity noise rotated by the heading (cosine ``c``, sine ``sn``), the turn-rate noise."""
    d2 = dt * dt
    cc, ss, cs = c * c, sn * sn, c * sn
    P[o, o] += d2 * (cc * qx + ss * qy)
    P[o + 1, o + 1] += d2 * (ss * qx + cc * qy)
    P[o, o + 1] += d2 * cs * (qx - qy)
    P[o + 1, o] += d2 * cs * (qx - qy)
    P[o + 2, o + 2] += d2 * qt


@njit(cache=True)
def bias_step(ux, uy, uw, dt, qx, qy, qt, m, P, o, n):
    """One prediction step of the 5-state entry at offset ``o`` of mean ``m`` (n,) and
    covariance ``P`` (n, n) (in place; every other entry is held: its rows and columns
    only see this entry's Jacobian). Returns the step's displacement (dpx, dpy)."""
    f = 1.0 / (1.0 + m[o + 3])
    th = m[o + 2]
    c, sn = math.cos(th), math.sin(th)
    vx, vy = ux * f, uy * f
    dpx = dt * (c * vx - sn * vy)
    dpy = dt * (sn * vx + c * vy)
    m[o] += dpx
    m[o + 1] += dpy
    m[o + 2] = th + dt * (uw - m[o + 4])
    # A = I + E: E[p, theta] = J dp = (-dpy, dpx), E[p, s] = -dp f, E[theta, b] = -dt
    a02, a12 = -dpy, dpx
    a03, a13 = -dpx * f, -dpy * f
    a24 = -dt
    for q in range(n):  # rows (theta's row is changed last: the position rows use the old)
        P[o, q] += a02 * P[o + 2, q] + a03 * P[o + 3, q]
        P[o + 1, q] += a12 * P[o + 2, q] + a13 * P[o + 3, q]
        P[o + 2, q] += a24 * P[o + 4, q]
    for q in range(n):  # columns
        P[q, o] += a02 * P[q, o + 2] + a03 * P[q, o + 3]
        P[q, o + 1] += a12 * P[q, o + 2] + a13 * P[q, o + 3]
        P[q, o + 2] += a24 * P[q, o + 4]
    _add_pose_noise(P, o, c, sn, dt, qx, qy, qt)
    return dpx, dpy


@njit(cache=True)
def _rekf_step(dpx, dpy, th, dt, qx, qy, qt, d, g, R, nsteps):
    """The REKF accumulators of one step: g += -dt n J dp, d += dp, and the pose-noise
    covariance R <- A R A^T + G Q G^T (biases held at the anchor's: no bias columns)."""
    g[0] += dt * nsteps * dpy
    g[1] -= dt * nsteps * dpx
    d[0] += dpx
    d[1] += dpy
    a02, a12 = -dpy, dpx
    for q in range(3):
        R[0, q] += a02 * R[2, q]
        R[1, q] += a12 * R[2, q]
    for q in range(3):
        R[q, 0] += a02 * R[q, 2]
        R[q, 1] += a12 * R[q, 2]
    _add_pose_noise(R, 0, math.cos(th), math.sin(th), dt, qx, qy, qt)


@njit(cache=True)
def vehicle_window(u, b, v, j, k, dt, q, rw, m, P, rekf, d, g, R, nsteps, traj, t_off):
    """Vehicle v of run b from sub-step j to k (controls ``u`` (B, T, N, 3)): the 5-state
    mean ``m`` (5,) and covariance ``P`` (5, 5) in place, per-step variances ``q`` (3,),
    per-step random-walk variances ``rw`` (2,). With ``rekf``: also the REKF accumulators
    ``d`` (2,), ``g`` (2,), ``R`` (3, 3), ``nsteps`` (1,) int. Poses at sub-steps j+1 .. k
    go to ``traj[b, t_off + i, v]`` when ``traj`` has rows."""
    qx, qy, qt = q[0], q[1], q[2]
    for i in range(j, k):
        th = m[2]
        dpx, dpy = bias_step(u[b, i, v, 0], u[b, i, v, 1], u[b, i, v, 2], dt, qx, qy, qt, m, P, 0,
                             5)
        P[3, 3] += rw[0]
        P[4, 4] += rw[1]
        if rekf:
            _rekf_step(dpx, dpy, th, dt, qx, qy, qt, d, g, R, nsteps[0])
            nsteps[0] += 1
        if traj.shape[0] > 0:
            for c in range(3):
                traj[b, t_off + i - j, v, c] = m[c]
    symmetrize_run(P)


@njit(cache=True, nogil=True)
def local_kernel(u, dt, js, ks, lo, q, rw, xb, Pb, rekf, rd, rg, rP, rn, traj):
    """Every vehicle's local filter (and REKF) of run b from sub-step js[b] to ks[b]
    (:func:`vehicle_window`); the poses at sub-step i go to ``traj[b, i - 1 - lo]``."""
    B, N = xb.shape[0], xb.shape[1]
    for b in range(B):
        for v in range(N):
            vehicle_window(u, b, v, js[b], ks[b], dt, q[v], rw[v], xb[b, v], Pb[b, v], rekf,
                           rd[b, v], rg[b, v], rP[b, v], rn[b, v:v + 1], traj, js[b] - lo)


# ----------------------------------------------------------------------------- estimators
def _pair(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    try:
        a, c = (float(number(f"{name}[{i}]", v, lo, hi)) for i, v in enumerate(value))
    except TypeError:
        raise ValueError(f"{name} must be 2 numbers, got {value!r}") from None
    return a, c


@dataclass(frozen=True)
class _Model:
    """A bias filter's per-vehicle settings (N rows each; not per-run state)."""

    bias_std: np.ndarray
    bias_rw: np.ndarray
    bias0: np.ndarray
    qn: np.ndarray
    rw_step: np.ndarray


class BiasAugmented(Estimator):
    """Base of the bias-augmented filters: per-vehicle 5-state local filters (the model:
    :mod:`estimators.bias_augmented`).

    Parameters
    ----------
    bias_std : (2,) floats, or (N, 2)
        Prior standard deviations of the speed scale error and of the gyro bias [rad/s]
        (each in [0, 0.5] and [0, 0.5]); one row for every vehicle or one per vehicle.
    bias_rw : (2,) floats, or (N, 2)
        Random-walk densities of the speed scale error [1/s] and of the gyro bias
        [rad^2/s^3] (>= 0).
    bias0 : (2,) floats, or (N, 2)
        Prior means of the speed scale error and of the gyro bias.
    **kwargs
        As :class:`~estimators.base.Estimator`.

    Raises
    ------
    ValueError
        A bias parameter of the wrong shape or outside its range, naming it.
    """

    real_data = True

    uplink = None
    downlink = None
    uses_tx_state = False
    window_covs = ()
    #: whether the filter also holds the joint 5N state ``x`` (B, 5N), ``P`` (B, 5N, 5N)
    joint = False
    #: no variant choice (:mod:`estimators.variants`): the bias states replace the window
    choices: tuple[str, ...] = ()

    def __init__(self, n_vehicles: int, dt: float, q, range_var: float, *,
                 bias_std=DEFAULT_BIAS_STD, bias_rw=DEFAULT_BIAS_RW, bias0=(0.0, 0.0),
                 **kwargs) -> None:
        super().__init__(n_vehicles, dt, q, range_var, **kwargs)
        if self.window.name != "first_order":
            raise ValueError(f"{type(self).name} has no window choice: window must be "
                             f"'first_order' (it predicts one step at a time with its bias "
                             f"states)")
        N = self.N
        q = np.ascontiguousarray(np.broadcast_to(np.asarray(self.q, float), (N, 3)))
        rw = self._rows("bias_rw", bias_rw, 0.0, 1.0)
        # per-vehicle settings, kept out of the per-run state that load_runs copies
        self._model = _Model(bias_std=self._rows("bias_std", bias_std, 0.0, 0.5), bias_rw=rw,
                             bias0=self._rows("bias0", bias0, -0.5, 0.5), qn=q,
                             rw_step=np.ascontiguousarray(rw * self.dt))

    @property
    def bias_std(self) -> np.ndarray:
        """(N, 2) prior standard deviations of (speed scale error, gyro bias)."""
        return self._model.bias_std

    @property
    def bias_rw(self) -> np.ndarray:
        """(N, 2) random-walk densities of (speed scale error, gyro bias)."""
        return self._model.bias_rw

    @property
    def bias0(self) -> np.ndarray:
        """(N, 2) prior means of (speed scale error, gyro bias)."""
        return self._model.bias0

    def _rows(self, name: str, value, lo: float, hi: float) -> np.ndarray:
        a = np.asarray(value, dtype=float) if not isinstance(value, str) else None
        if a is None or a.shape not in ((2,), (self.N, 2)):
            raise ValueError(f"{name} must be 2 numbers or an array of shape ({self.N}, 2), "
                             f"got {value!r}")
        rows = np.broadcast_to(a, (self.N, 2))
        for r in rows:
            _pair(name, r, lo, hi)
        return np.ascontiguousarray(rows, dtype=np.float64)

    # ------------------------------------------------------------------ state
    def _reset_extra(self) -> None:
        B, N = self.B, self.N
        self.xb = np.zeros((B, N, 5))
        self.xb[..., :3] = self.mean
        self.xb[..., 3:] = self.bias0
        self.Pb = np.zeros((B, N, 5, 5))
        self.Pb[..., :3, :3] = self.cov
        self.Pb[..., 3, 3] = self.bias_std[:, 0] ** 2
        self.Pb[..., 4, 4] = self.bias_std[:, 1] ** 2
        if self.joint:  # the joint 5N state (x, P), block diagonal at the start
            self.x = self.xb.reshape(B, 5 * N).copy()
            self.P = block_diag(self.Pb)

    def _sync(self) -> None:
        """The pose beliefs (``mean``, ``cov``) from the 5-state filters."""
        self.mean = np.ascontiguousarray(self.xb[..., :3])
        self.cov = np.ascontiguousarray(self.Pb[..., :3, :3])

    def biases(self) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's bias estimates (B, N, 2) (speed scale error, gyro bias) and their
        covariances (B, N, 2, 2)."""
        return self.xb[..., 3:].copy(), self.Pb[..., 3:, 3:].copy()

    def _advance_window(self, j, k, shared: tuple[int, int] | None = None) -> None:
        """Carry every run from sub-step ``j`` to ``k`` (ints, or (B,) arrays: windows of
        their own, an empty one leaving its run unchanged) one step at a time, and record
        the poses at every sub-step in the track (the window predictor is not used: the
        bias states change the motion model)."""
        B = self.B
        js = np.ascontiguousarray(np.broadcast_to(np.asarray(j, np.int64), (B,)))
        ks = np.ascontiguousarray(np.broadcast_to(np.asarray(k, np.int64), (B,)))
        lo, hi = int(js.min()), int(ks.max())
        start = self.mean
        traj = np.zeros((B, hi - lo, self.N, 3))
        self._step_window(js, ks, lo, traj)
        self._sync()
        self.track.add(j, k, start)
        for t in range(hi - lo):
            step = lo + 1 + t
            ok = (js < step) & (step <= ks)
            if ok.any():
                self.track.mark(step, traj[:, t], None if ok.all() else ok)

    def _step_window(self, js: np.ndarray, ks: np.ndarray, lo: int, traj: np.ndarray) -> None:
        """Run b's filters from sub-step js[b] to ks[b] (poses of sub-step i in traj[:, i-1-lo])."""
        z = np.zeros((self.B, self.N, 2))
        m = self._model
        local_kernel(f64(self.odo.u), self.dt, js, ks, lo, m.qn, m.rw_step, self.xb,
                     self.Pb, False, z, z, np.zeros((self.B, self.N, 3, 3)),
                     np.zeros((self.B, self.N), np.int64), traj)

    def lever_scale(self, v) -> np.ndarray:
        """1 / (1 + s) of vehicle ``v`` (an int or (B,) ints) in every run: the speed
        correction of a lever arm from the raw odometry chain."""
        return 1.0 / (1.0 + self.xb[self._b, v, 3])

    def _joint_range(self, x, P, poses, ev: RangeEvent, lever0, lever_s, valid):
        """The range update of the joint (x, P) (B, 5N), ranged at ``poses`` (B, N, >= 3) with
        lever arms ``lever0`` (CAUV) and ``lever_s`` (FAUV ``ev.sender``, or None), counted in
        ``rejected`` and ``updates``; returns (x+, P+, applied)."""
        s = ev.sender
        p0, ps = poses[:, 0], poses[self._b, s]
        h, Ha, Hb = range_measurement(p0[:, :2], p0[:, 2], lever0, ps[:, :2], ps[:, 2], lever_s)
        x_new, P_new, res = self._joint_update(x, P, range_row(s, Ha, Hb, 5 * self.N, 5),
                                               (ev.z - h)[:, None], np.array([[ev.r_var]]),
                                               valid)
        self.rejected += valid & ~res.applied
        self.updates += res.applied
        return x_new, P_new, res.applied

    # ------------------------------------------------------------------ GPS
    def on_gps(self, ev: GpsEvent) -> None:
        """Each surfaced vehicle's local filter takes a pose update (H = [I_3, 0])."""
        B, N = self.B, self.N
        H = np.zeros((3, 5))
        H[:, :3] = np.eye(3)
        y = (ev.z - self.mean).reshape(B * N, 3)
        x, P, _ = joseph_update(self.xb.reshape(B * N, 5), self.Pb.reshape(B * N, 5, 5), H, y,
                                ev.R, mask=ev.mask.reshape(B * N), angle_rows=(2,),
                                diagnostics=False)
        self.xb = x.reshape(B, N, 5)
        self.Pb = P.reshape(B, N, 5, 5)
        self._sync()
        self._fix_since_tx |= ev.mask


class PredictionBias(BiasAugmented):
    """Dead reckoning with speed scale and gyro bias states (no messages, ranges ignored)."""

    name = "prediction_bias"
    variant_of = "prediction"
