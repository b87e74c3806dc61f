r"""Centralized EKF (CEKF): the full-information reference (not in the paper).

One joint EKF over all N vehicles, state :math:`X = [x_0^T \dots x_{N-1}^T]^T`
(B, 3N) and covariance (B, 3N, 3N), as if every vehicle's odometry reached a
central processor at every time step (the "standard SLAM algorithm" with
moving features that Section II rules out for lack of bandwidth). Between
events the joint state is propagated with every vehicle's odometry in window
form (eq. 2 applied k - j times, see :mod:`estimators.models`):

.. math::

    P_{ij} \leftarrow \Phi_i P_{ij} \Phi_j^T + \delta_{ij} S_i(j, k), \qquad
    \Phi_i = \begin{bmatrix} I_2 & J d_i \\ 0 & 1 \end{bmatrix}.

A range from FAUV ``s`` updates the joint state (Joseph form, optionally
gated) with both lever arms: the FAUV is held at the current time, so it is
ranged at its transmit instant through
``odo.displacement_since(ev.tx_index, k, heading_s, s)``; the CAUV at its
reception instant through :meth:`~estimators.base.Estimator.cauv_lever`.
GPS pose fixes update the joint state. ``self.mean`` is the joint mean
(reshaped (B, N, 3)); ``self.cov`` its diagonal blocks.

Bandwidth it would need
-----------------------
No acoustic message is modelled (``uplink = None``), but every FAUV would have
to stream its measured control (v_x, v_y, omega: 3 x float16 = 6 bytes) every
time step: ``6 (N - 1) / dt`` bytes/s, i.e. **180 bytes/s** for the paper's
4 AUVs at dt = 0.1 s (54 kB over Table I's 300 s), against one 32-byte frame
per 5 s slot (6.4 bytes/s) for the modem-based algorithms: 28 times the
channel. :attr:`CentralizedEKF.bytes_per_second` gives the figure and
``bytes_sent`` counts these (hypothetical) odometry bytes, so run summaries
compare it on the same axis as the real messages.

With two vehicles, no GPS, exact messages and an instantaneous exchange,
Alg2 gives exactly these estimates (Section III; ``tests/test_alg2_equals_cekf.py``).

Variants: ``fej=True`` evaluates the window and range Jacobians at the first estimates
(:mod:`estimators.centralized_fej`: no information gained along the team's global
translation and rotation), ``window="second_moment"`` gives every vehicle's block its exact
second moments and carries the cross-covariances with the statistically linearized
:math:`\tilde\Phi_i = [[I_2, J\tilde d_i],[0, 1]]` (:mod:`estimators.second_order`; the FEJ
Jacobian then uses :math:`\tilde d`), ``ranges="second_order"`` corrects the predicted
range and its noise by the curvature of the range (:mod:`estimators.range_second_order`;
the FEJ Jacobian row unchanged).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .base import Estimator
from .centralized_fej import propagate_nullspace, team_nullspace
from .ekf import (
    block_diag,
    diag_blocks,
    pose_fix,
    range_measurement,
    range_row,
    symmetrize_run,
)
from .events import GpsEvent, RangeEvent
from .models import f64

__all__ = ["CentralizedEKF", "ODOMETRY_BYTES_PER_STEP", "joint_propagate",
           "joint_propagate_run"]

#: one FAUV's measured control per time step (3 x float16)
ODOMETRY_BYTES_PER_STEP = 6


@njit(cache=True)
def joint_propagate_run(P, d, S, move, out):
    """One run of :func:`joint_propagate`: P (3N, 3N), d (N, 2), S (N, 3, 3), move (N,)."""
    n3 = P.shape[0]
    N = n3 // 3
    for r in range(n3):
        for c in range(n3):
            out[r, c] = P[r, c]
    # Phi P: rows of vehicle i's position += (J d_i) * its heading row
    for i in range(N):
        if move[i]:
            jx, jy = -d[i, 1], d[i, 0]
            for c in range(n3):
                h = out[3 * i + 2, c]
                out[3 * i, c] += jx * h
                out[3 * i + 1, c] += jy * h
    # (Phi P) Phi^T: the same on the columns
    for i in range(N):
        if move[i]:
            jx, jy = -d[i, 1], d[i, 0]
            for r in range(n3):
                h = out[r, 3 * i + 2]
                out[r, 3 * i] += h * jx
                out[r, 3 * i + 1] += h * jy
    for i in range(N):
        if move[i]:
            for r in range(3):
                for c in range(3):
                    out[3 * i + r, 3 * i + c] += S[i, r, c]
    symmetrize_run(out)


@njit(cache=True)
def _joint_propagate_kernel(P, d, S, move, out):
    for b in range(P.shape[0]):
        joint_propagate_run(P[b], d[b], S[b], move[b], out[b])


def joint_propagate(P: np.ndarray, d: np.ndarray, S: np.ndarray,
                    move: np.ndarray | None = None) -> np.ndarray:
    r"""Joint covariance window: :math:`\Phi P \Phi^T + \mathrm{blkdiag}(S)` (symmetrized).

    :math:`\Phi = \mathrm{blkdiag}(\Phi_i)` with :math:`\Phi_i = [[I_2, J d_i],[0, 1]]`:
    left-multiplying adds :math:`J d_i` times vehicle i's heading row to its
    position rows, right-multiplying does the same on the columns.

    Parameters
    ----------
    P : (B, 3N, 3N)
    d : (B, N, 2)
        Per-vehicle displacements (the 2 parameters of each :math:`\Phi_i`).
    S : (B, N, 3, 3)
        Per-vehicle accumulated process noise (added on the diagonal blocks).
    move : (B, N) bool, optional
        Vehicles that move (others: identity, no noise), e.g. Alg2's eq. 6.
    """
    P = f64(P)
    B, n3, _ = P.shape
    N = n3 // 3
    d = f64(d)
    S = f64(S)
    move = np.ones((B, N), bool) if move is None else np.ascontiguousarray(move, bool)
    if P.shape != (B, 3 * N, 3 * N) or d.shape != (B, N, 2) or S.shape != (B, N, 3, 3) \
            or move.shape != (B, N):
        raise ValueError(f"joint_propagate: inconsistent shapes P {P.shape}, d {d.shape}, "
                         f"S {S.shape}, move {move.shape}")
    out = np.empty_like(P)
    _joint_propagate_kernel(P, d, S, move, out)
    return out


class CentralizedEKF(Estimator):
    r"""Joint EKF over all vehicles fed every vehicle's odometry at every step.

    Parameters
    ----------
    fej : bool
        First-estimates Jacobians (:mod:`estimators.centralized_fej`).
    window, ranges
        The prediction windows and the range update (:mod:`estimators.variants`).
    **kwargs
        As :class:`~estimators.base.Estimator`.

    Attributes
    ----------
    first : (B, N, 2)
        The first estimates (the priors), kept with ``fej`` or ``track_nullspace``.
    track_nullspace : bool
        Set before ``reset`` to keep ``null`` (B, 3N, 3), the unobservable
        directions propagated by the Jacobians the filter used, and
        ``null_info`` (B, 3): the information gained along each of them,
        :math:`\sum_k (H_k N_k)^2 / R` over the applied range updates.
    """

    name = "cekf"
    uplink = None
    uses_tx_state = False  # ranges the FAUV at transmission through a lever arm instead
    downlink = None
    window_covs = ()  # the local covariances are the diagonal blocks of the joint P
    choices = ("window", "fej", "ranges")
    track_nullspace = False

    @property
    def bytes_per_second(self) -> float:
        """Odometry stream this filter needs: 6 bytes per FAUV per time step."""
        return ODOMETRY_BYTES_PER_STEP * (self.N - 1) / self.dt

    def _reset_extra(self) -> None:
        self.P = block_diag(self.cov)
        if self.fej or self.track_nullspace:
            self.first = self.mean[..., :2].copy()  # first estimates: the priors (B, N, 2)
        if self.track_nullspace:
            self.null = team_nullspace(self.mean)
            self.null_info = np.zeros((self.B, 3))

    def _sync_cov(self) -> None:
        self.cov = diag_blocks(self.P, 3)

    def _propagate(self, j: int, k: int, d: np.ndarray, S: np.ndarray,
                   heading: np.ndarray) -> None:
        keep = self.fej or self.track_nullspace
        if keep:
            prior = self.mean[..., :2]
            # runs with windows of their own: those whose window is empty stay as they are
            moving = None if not isinstance(k, np.ndarray) else (k > j)[:, None, None]
            if self.fej:
                # Phi N(first) = N(prior at k): the displacement from the last first estimate
                d = prior - self.first if moving is None else \
                    np.where(moving, prior - self.first, d)
        self.P = joint_propagate(self.P, d, S)
        self._sync_cov()
        self.bytes_sent += ODOMETRY_BYTES_PER_STEP * (self.N - 1) * (k - j)
        if keep:
            self.first = prior.copy() if moving is None else np.where(moving, prior, self.first)
            if self.track_nullspace:
                self.null = propagate_nullspace(self.null, d)

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        """Joint range update, CAUV and FAUV ``s`` both held at the current time; with
        ``fej`` the Jacobian is evaluated at the first estimates."""
        g = self.range_geometry(ev)
        h, Ha, Hb = g["h"], g["Ha"], g["Hb"]
        corr, R = self.ranges.terms(ev, self.P, ev.sender, h, Ha)
        if self.fej:
            b = np.arange(self.B)
            f0, fs = self.first[:, 0], self.first[b, ev.sender]
            _, Ha, Hb = range_measurement(f0, g["m0"][:, 2], g["lever0"], fs, g["ms"][:, 2],
                                          g["lever_s"])
        y = (ev.z - h if corr is None else ev.z - h - corr)[:, None]
        H, applied = self.apply_range(ev, valid, Ha, Hb, y, R)
        if self.track_nullspace:
            hn = np.einsum("bmn,bnr->br", H, self.null)
            self.null_info += applied[:, None] * hn ** 2 / ev.r_var

    def range_geometry(self, ev: RangeEvent) -> dict[str, np.ndarray]:
        """The predicted range ``h`` (B,) and its Jacobians ``Ha`` (CAUV) and ``Hb``
        (sender), with the lever arms and the poses they come from."""
        B = self.B
        b = np.arange(B)
        s = ev.sender
        lever0 = self.cauv_lever(ev)
        ms = self.mean[b, s]
        lever_s = self.odo.displacement_since(np.full(B, float(ev.tx_index)), self.k,
                                              ms[:, 2], s)
        m0 = self.mean[:, 0]
        h, Ha, Hb = range_measurement(m0[:, :2], m0[:, 2], lever0, ms[:, :2], ms[:, 2], lever_s)
        return {"h": h, "Ha": Ha, "Hb": Hb, "m0": m0, "ms": ms, "lever0": lever0,
                "lever_s": lever_s}

    def apply_range(self, ev: RangeEvent, valid: np.ndarray, Ha: np.ndarray, Hb: np.ndarray,
                    y: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joseph update of the joint state with the range row [Ha .. Hb at the sender]
        and innovation ``y`` (B, 1); returns the row H (B, 1, 3N) and the applied mask."""
        B, N = self.B, self.N
        H = range_row(ev.sender, Ha, Hb, 3 * N, 3)
        x = self.mean.reshape(B, 3 * N)
        x_new, P_new, res = self._joint_update(x, self.P, H, y, R, valid)
        self.rejected += valid & ~res.applied
        self.updates += res.applied
        self.mean = x_new.reshape(B, N, 3)
        self.P = P_new
        self._sync_cov()
        return H, res.applied

    def on_gps(self, ev: GpsEvent) -> None:
        """Pose fixes update the joint state (one 3-row update per surfaced vehicle)."""
        B, N = self.B, self.N
        for n in range(N):
            if ev.mask[:, n].any():
                x_new, self.P, _ = pose_fix(self.mean.reshape(B, 3 * N), self.P, ev.z[:, n],
                                            ev.R, ev.mask[:, n], n, 3)
                self.mean = x_new.reshape(B, N, 3)
        self._sync_cov()
        self._fix_since_tx |= ev.mask


ESTIMATORS = {"cekf": CentralizedEKF}
