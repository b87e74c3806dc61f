"""The centralized EKF over every vehicle's pose and odometry biases (``cekf_bias``;
:mod:`estimators.bias_augmented`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .bias_filter import BiasAugmented, bias_step
from .ekf import diag_blocks, pose_fix, symmetrize_run
from .events import GpsEvent, RangeEvent
from .models import f64

__all__ = ["CentralizedBias"]


@njit(cache=True, nogil=True)
def _joint_kernel(u, dt, js, ks, lo, q, rw, x, P, traj):
    """The joint 5N-state filter of run b from sub-step js[b] to ks[b], every vehicle's
    odometry each step; the poses at sub-step i go to ``traj[b, i - 1 - lo]``."""
    B, n = x.shape
    N = n // 5
    for b in range(B):
        for i in range(js[b], ks[b]):
            for v in range(N):
                o = 5 * v
                bias_step(u[b, i, v, 0], u[b, i, v, 1], u[b, i, v, 2], dt, q[v, 0], q[v, 1],
                      q[v, 2], x[b], P[b], o, n)
                P[b, o + 3, o + 3] += rw[v, 0]
                P[b, o + 4, o + 4] += rw[v, 1]
                for c in range(3):
                    traj[b, i - lo, v, c] = x[b, o + c]
        symmetrize_run(P[b])


class CentralizedBias(BiasAugmented):
    """The centralized EKF over every vehicle's pose and odometry biases (5N states).

    As :class:`~estimators.centralized_ekf.CentralizedEKF`: fed every vehicle's odometry
    at every step (the bandwidth it would need is the same), ranges update the joint
    state with both lever arms (scaled by each vehicle's speed correction), GPS fixes
    update the pose rows.
    """

    name = "cekf_bias"
    variant_of = "cekf"
    joint = True

    def _sync(self) -> None:
        self.xb = self.x.reshape(self.B, self.N, 5)
        self.Pb = diag_blocks(self.P, 5)
        super()._sync()

    def _step_window(self, js: np.ndarray, ks: np.ndarray, lo: int, traj: np.ndarray) -> None:
        m = self._model
        _joint_kernel(f64(self.odo.u), self.dt, js, ks, lo, m.qn, m.rw_step, self.x, self.P,
                      traj)
        self.bytes_sent += 6 * (self.N - 1) * (ks - js)

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        """Joint range update, CAUV and FAUV ``s`` held at the current time (lever arms)."""
        s = ev.sender
        lever0 = self.cauv_lever(ev) * self.lever_scale(0)[:, None]
        lever_s = self.odo.displacement_since(np.full(self.B, float(ev.tx_index)), self.k,
                                              self.mean[self._b, s, 2], s)
        self.x, self.P, _ = self._joint_range(self.x, self.P, self.mean, ev, lever0,
                                              lever_s * self.lever_scale(s)[:, None], valid)
        self._sync()

    def on_gps(self, ev: GpsEvent) -> None:
        """Pose fixes update the joint state (one 3-row update per surfaced vehicle)."""
        for n in range(self.N):
            if ev.mask[:, n].any():
                self.x, self.P, _ = pose_fix(self.x, self.P, ev.z[:, n], ev.R, ev.mask[:, n], n, 5)
        self._sync()
        self._fix_since_tx |= ev.mask
