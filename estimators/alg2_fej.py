r"""Alg2 with first-estimates Jacobians in the SEKF (``alg2_fej``).

The SEKF of Algorithm 2 (:mod:`estimators.alg2_slam_ekf`) moves the entries of
the CAUV and of the ranged FAUV ``s`` with the window Jacobians
:math:`\Phi_v = [[I_2, J d_v],[0, 1]]`, :math:`d_v = R(\alpha_v)\,\mathrm{jac}_v` (the
REKF's 2 parameters, rotated into the SEKF frame), applied to the SEKF's
*current* estimate of v. That estimate has been corrected since v's entry was
last moved (by its own range and, through the cross-covariances, by every later
range of the team), while the range Jacobian of that update was evaluated at the
entry *before* those corrections. As for the centralized EKF
(:mod:`estimators.centralized_fej`), the product of the Jacobians then loses the
team's global translation and rotation from its null space, and every range adds
spurious information along the global rotation.

FEJ keeps, for every SEKF entry v, its first estimate :math:`\hat p_v^{f}`: the entry
right after its last move (its prior at that SEKF step). The move uses

.. math::  d_v^{FEJ} = \hat p_v^{-} - \hat p_v^{f} = d_v + (\hat p_v - \hat p_v^{f}),

where :math:`\hat p_v^{-}` is the moved (predicted) entry, so that
:math:`\Phi^{FEJ} N(\hat X^{f}) = N(\hat X^{-})` with the null space :math:`N` of
:func:`~estimators.centralized_fej.team_nullspace`; entries held still (eq. 6:
identity) keep their first estimates. The range Jacobian is evaluated at the
predicted entries of the CAUV and of ``s``, which are their first estimates, and
annihilates :math:`N` there. The information the SEKF gains along the global
translation and rotation is then zero up to round-off (``track_nullspace``; tested).

Messages: unchanged. The FAUV still sends the paper's 2-parameter Jacobian
(``jac`` = its REKF displacement) in the 27-byte :data:`~estimators.alg2_slam_ekf.ALG2_UPLINK`;
the first estimates are SEKF quantities kept on the CAUV (2 floats per vehicle),
so the constraint costs **0 extra bytes**. An absolute message (GPS) replaces the
entry and its first estimate.

``first_estimates=False`` is Alg2 itself (bit-identical to ``alg2``; tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .alg2_slam_ekf import FLAG_ABSOLUTE, Alg2SlamEKF, rotate_cov_into, set_absolute_entry
from .centralized_ekf import joint_propagate_run
from .centralized_fej import FirstEstimates, propagate_nullspace
from .events import GpsEvent, RangeEvent
from .models import f64, wrap1

__all__ = ["Alg2FEJ"]


@njit(cache=True)
def _sekf_predict_fej_kernel(x, P, anchor, rekf_d, rekf_P, heading0, table, s, has_msg, m_jac,
                             m_theta, m_cov, m_abs, m_x, m_y, first, fej, x_out, P_out, d_used,
                             move_out, first_out):
    """Algorithm 2 steps i)-iii) as ``_sekf_predict_kernel``, with FEJ window Jacobians.

    The means move exactly as in Alg2. With ``fej`` the Jacobian of a moved entry v
    uses ``x_out[v] - first[v]`` instead of its displacement. Also returns the
    displacements used (``d_used``), the moved entries (``move_out``) and the
    first estimates after the step (``first_out``: moved entries <- their prediction).
    """
    B, n3 = x.shape
    N = n3 // 3
    Q = np.zeros((N, 3, 3))
    for b in range(B):
        Q[:] = 0.0
        for v in range(N):
            d_used[b, v, 0] = 0.0
            d_used[b, v, 1] = 0.0
            move_out[b, v] = False
            first_out[b, v, 0] = first[b, v, 0]
            first_out[b, v, 1] = first[b, v, 1]
        for i in range(n3):
            x_out[b, i] = x[b, i]
        # i) the CAUV
        a = x[b, 2] - anchor[b, 0, 2]
        c, sn = math.cos(a), math.sin(a)
        d0 = c * rekf_d[b, 0, 0] - sn * rekf_d[b, 0, 1]
        d1 = sn * rekf_d[b, 0, 0] + c * rekf_d[b, 0, 1]
        x_out[b, 0] = x[b, 0] + d0
        x_out[b, 1] = x[b, 1] + d1
        x_out[b, 2] = x[b, 2] + (heading0[b] - anchor[b, 0, 2])
        rotate_cov_into(rekf_P[b, 0], a, Q[0])
        if fej:
            d0 = x_out[b, 0] - first[b, 0, 0]
            d1 = x_out[b, 1] - first[b, 0, 1]
        d_used[b, 0, 0] = d0
        d_used[b, 0, 1] = d1
        move_out[b, 0] = True
        first_out[b, 0, 0] = x_out[b, 0]
        first_out[b, 0, 1] = x_out[b, 1]
        v = s[b]
        o = 3 * v
        # ii) the CCFAUV
        if has_msg and not m_abs[b]:
            a = x_out[b, o + 2] - table[b, v, 2]
            c, sn = math.cos(a), math.sin(a)
            e0 = c * m_jac[b, 0] - sn * m_jac[b, 1]
            e1 = sn * m_jac[b, 0] + c * m_jac[b, 1]
            x_out[b, o] += e0
            x_out[b, o + 1] += e1
            x_out[b, o + 2] += wrap1(m_theta[b] - table[b, v, 2])
            rotate_cov_into(m_cov[b], a, Q[v])
            if fej:
                e0 = x_out[b, o] - first[b, v, 0]
                e1 = x_out[b, o + 1] - first[b, v, 1]
            d_used[b, v, 0] = e0
            d_used[b, v, 1] = e1
            move_out[b, v] = True
            first_out[b, v, 0] = x_out[b, o]
            first_out[b, v, 1] = x_out[b, o + 1]
        # iii) P <- Phi P Phi^T + Q_SEKF (eq. 6)
        joint_propagate_run(P[b], d_used[b], Q, move_out[b], P_out[b])
        if has_msg and m_abs[b]:
            set_absolute_entry(x_out[b], P_out[b], o, m_x[b], m_y[b], m_theta[b], m_cov[b])
            first_out[b, v, 0] = m_x[b]
            first_out[b, v, 1] = m_y[b]


class Alg2FEJ(FirstEstimates, Alg2SlamEKF):
    r"""Algorithm 2 with first-estimates Jacobians in the SEKF (module docstring).

    Parameters
    ----------
    first_estimates : bool
        True (default): FEJ. False: Alg2 itself.
    **kwargs
        As :class:`~estimators.base.Estimator`.

    Attributes
    ----------
    track_nullspace : bool
        Set before ``reset`` to keep ``null`` (B, 3N, 3), the SEKF's unobservable
        directions propagated by the Jacobians it used, and ``null_info`` (B, 3),
        the information its range updates gained along them,
        :math:`\sum_k (H_k N_k)^2 / R`.
    """

    name = "alg2_fej"

    def _reset_extra(self) -> None:
        super()._reset_extra()  # the SEKF entries' first estimates, the null space
        self._pending = None

    def _sekf_predict(self, s: np.ndarray, msg: dict[str, np.ndarray] | None):
        r"""Steps i)-iii) with FEJ Jacobians; the new first estimates wait in ``_pending``
        until the step is accepted (a rejected or invalid range leaves the SEKF as it was)."""
        B, N = self.B, self.N
        s = np.ascontiguousarray(s, np.int64)
        x_out = np.empty_like(self.x)
        P_out = np.empty_like(self.P)
        d_used = np.empty((B, N, 2))
        move = np.empty((B, N), bool)
        first_out = np.empty((B, N, 2))
        if msg is None:
            z1, z2, z3 = self._zero_msg
            m = (False, z2, z1, z3, np.zeros(B, bool), z1, z1)
        else:
            absolute = (np.asarray(msg["flags"]).astype(np.int64) & FLAG_ABSOLUTE) > 0
            m = (True, f64(msg["jac"]), f64(msg["theta"]), f64(msg["cov"]), absolute,
                 f64(msg["x"]), f64(msg["y"]))
        _sekf_predict_fej_kernel(self.x, self.P, self.anchor, self.rekf_d, self.rekf_P,
                                 f64(self.mean[:, 0, 2]), self.table, s, *m, self.first,
                                 self.first_estimates, x_out, P_out, d_used, move, first_out)
        self._pending = (first_out, d_used, move)
        return x_out, P_out

    def _accept(self, ok: np.ndarray) -> None:
        """The SEKF step was kept where ``ok``: its first estimates (and null space) too."""
        first_out, d_used, move = self._pending
        self._pending = None
        if not ok.any():
            return
        self.first[ok] = first_out[ok]
        if self.track_nullspace:
            new = propagate_nullspace(self.null, d_used, move)
            self.null[ok] = new[ok]

    def on_range(self, ev: RangeEvent) -> None:
        """Algorithm 2, step 2a, with FEJ; records the information along the null space."""
        before = self.updates.copy()
        if self.track_nullspace:
            null_before = self.null.copy()
        self._pending = None
        super().on_range(ev)
        if self._pending is None:  # no valid range in any run: nothing was predicted
            return
        ok = self.updates > before
        if self.track_nullspace and ok.any():
            # the range row at the predicted entries, against the propagated null space
            _, d_used, move = self._pending
            nb = propagate_nullspace(null_before, d_used, move)
            self._record_info(ev, nb, ok)
        self._accept(ok)

    def _record_info(self, ev: RangeEvent, nb: np.ndarray, ok: np.ndarray) -> None:
        """null_info += (H N)^2 / R, H the SEKF's range row at the predicted entries."""
        first_out = self._pending[0]
        b = self._b
        s = ev.sender
        lever = self._last_lever
        q0 = first_out[:, 0] - lever
        qs = first_out[b, s]
        r = q0 - qs
        h = np.maximum(np.hypot(r[:, 0], r[:, 1]), 1e-9)
        u = r / h[:, None]
        Ha = np.stack([u[:, 0], u[:, 1], u[:, 0] * lever[:, 1] - u[:, 1] * lever[:, 0]], -1)
        Hb = np.stack([-u[:, 0], -u[:, 1], np.zeros(len(b))], -1)
        n3 = nb.reshape(len(b), self.N, 3, 3)
        hn = np.einsum("bi,bir->br", Ha, n3[:, 0]) + np.einsum("bi,bir->br", Hb, n3[b, s])
        self.null_info += ok[:, None] * hn ** 2 / ev.r_var

    def cauv_lever(self, ev: RangeEvent) -> np.ndarray:
        lever = super().cauv_lever(ev)
        self._last_lever = lever
        return lever

    def on_gps(self, ev: GpsEvent) -> None:
        """As Alg2; a CAUV fix moves the CAUV entry (first estimate <- its prediction)."""
        m0 = ev.mask[:, 0].copy()
        self._pending = None
        super().on_gps(ev)
        if self._pending is not None:
            self._accept(m0)
        # absolute FAUV messages replace entries at their next range (in the kernel)


ESTIMATORS = {"alg2_fej": Alg2FEJ}
