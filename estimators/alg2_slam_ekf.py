r"""Alg2: the SLAM EKF (SEKF) on the CAUV fed by every vehicle's REKF (Algorithm 2).

Section III, eqs. 5-6. Every vehicle runs a *regular* EKF (REKF) that
dead-reckons its pose and accumulates, since its last observation,

* its process-noise covariance
  :math:`P_{REKF} = \sum (A)^{i} B Q B^T (A^T)^{i}` (``rekf_P`` (B, N, 3, 3);
  carried by every prediction window like the local covariance,
  ``rekf_P = apply_phi(rekf_P, d) + S``: ``window_covs``), and
* the product of its motion Jacobians :math:`(A_i)^{k_i}`, which for the
  unicycle is :math:`[[I_2, J d],[0, 1]]`: its 2 free parameters are the
  accumulated displacement ``rekf_d`` (B, N, 2),

from an *anchor* pose (the pose it was last reset to). The SEKF on the CAUV
holds all N poses (eq. 5), ``x`` (B, 3N) and ``P`` (B, 3N, 3N), initialised
from the initial beliefs with zero cross-covariances.

Uplink (:data:`ALG2_UPLINK`, 27 bytes <= 32): id, time, the FAUV's current
pose x, y, theta, ``cov`` = its REKF covariance (cov3), ``jac`` = its
``rekf_d`` (vec2: the 2 Jacobian parameters), ``flags`` (bit 0: the FAUV had
a GPS fix since its last observation; the message is then *absolute* and
``cov`` carries its full local covariance). Downlink
(:data:`~estimators.base.POSE_COV_REPLY`, 18 bytes): the CCFAUV's SEKF
posterior pose and marginal covariance.
Quantization: ``jac`` is sent at 1 cm and ``theta`` at 2 pi / 65536; the
decoded ``cov3`` is inflated by the variance of exactly those roundings
(:mod:`estimators.messages`), so in a relative message the quantization error
of the motion applied to the SEKF is part of its process noise.

At a valid range from FAUV ``s`` (Algorithm 2, step 2a):

i)   CAUV: its REKF motion since the last SEKF step is applied to the SEKF's
     CAUV entry: displacement ``R(alpha) rekf_d[0]`` with alpha = SEKF heading
     - anchor heading, heading change = local heading - anchor heading,
     Jacobian :math:`[[I, J R(\alpha) d],[0,1]]`, process noise
     :math:`T(\alpha)\,P_{REKF,0}\,T(\alpha)^T` with :math:`T = blkdiag(R(\alpha), 1)`.
ii)  CCFAUV ``s``: the same with the message's (theta, cov, jac), applied to
     the SEKF's *own* (possibly corrected) estimate of ``s``; the heading
     change is wrap(message theta - the anchor heading the CAUV last sent to
     ``s``), from the CAUV's table of replies (the paper's "table with the
     last communicated pose"). Every other FAUV is held still (identity
     Jacobian, zero process noise; eq. 6). If the message is absolute, the
     SEKF entry of ``s`` is replaced by the message pose and covariance and
     its cross-covariances are zeroed.
iii) :math:`P \leftarrow \Phi P \Phi^T + Q_{SEKF}` (eq. 6).
iv)  Joseph range update of the SEKF (optionally gated), the FAUV at its
     transmit time, the CAUV through its lever arm to the reception instant.
v)   The CCFAUV's SEKF posterior (pose at transmission, marginal covariance)
     goes back to it (:meth:`~estimators.base.Estimator.reply_to_sender`); its
     REKF restarts at the received pose: anchor = it, ``rekf_P``/``rekf_d`` =
     the window from the transmit sub-step to now from that pose.
vi)  The CAUV's local filter <- the SEKF's CAUV marginal; its REKF resets
     (``rekf_P = 0``, ``rekf_d = 0``, anchor = the SEKF CAUV pose).

A run whose range is invalid (lost packet) or rejected by the gate is left
exactly as it was: no SEKF step, the REKFs keep accumulating, so the next
observation of the same vehicles covers the longer window.

GPS: a FAUV's fix updates its local filter (base class) and sets its absolute
flag, so the fix reaches the CAUV with the next range from it. A CAUV fix
(rare; the CAUV does not surface in the paper) does step i), a SEKF pose
update, then vi).

Beliefs are the local filters (each vehicle's own anchor + REKF), as in the
paper; the SEKF's view of the FAUVs is kept in ``self.x`` / ``self.P``.

Timing convention: the SEKF entry of a FAUV refers to its last transmit
instant, the CAUV entry to the last SEKF step. With two vehicles, no GPS,
exact messages and an instantaneous exchange this is algebraically the
centralized EKF (Section III): ``tests/test_alg2_equals_cekf.py`` checks it, for every
variant.

First-estimates Jacobians (``fej=True``, ``alg2_fej``)
-------------------------------------------------------
Steps i)-ii) move the entries of the CAUV and of the ranged FAUV ``s`` with the window
Jacobians :math:`\Phi_v = [[I_2, J d_v],[0, 1]]`, :math:`d_v = R(\alpha_v)\,\mathrm{jac}_v`,
applied to the SEKF's *current* estimate of v. That estimate has been corrected since
v's entry was last moved (by its own range and, through the cross-covariances, by every
later range of the team), while the range Jacobian of that update was evaluated at the
entry *before* those corrections. As for the centralized EKF
(:mod:`estimators.centralized_fej`), the product of the Jacobians then loses the team's
global translation and rotation from its null space, and every range adds spurious
information along the global rotation.

FEJ keeps, for every SEKF entry v, its first estimate :math:`\hat p_v^{f}` (``first``
(B, N, 2)): the entry right after its last move (its prior at that SEKF step). The move
uses

.. math::  d_v^{FEJ} = \hat p_v^{-} - \hat p_v^{f} = d_v + (\hat p_v - \hat p_v^{f}),

where :math:`\hat p_v^{-}` is the moved (predicted) entry, so that
:math:`\Phi^{FEJ} N(\hat X^{f}) = N(\hat X^{-})` with the null space :math:`N` of
:func:`~estimators.centralized_fej.team_nullspace`; entries held still (eq. 6:
identity) keep their first estimates. The range Jacobian is evaluated at the
predicted entries of the CAUV and of ``s``, which are their first estimates, and
annihilates :math:`N` there. The information the SEKF gains along the global
translation and rotation is then zero up to round-off (``track_nullspace``; tested).
The messages are unchanged (the paper's 2-parameter Jacobian in the 27-byte uplink):
the first estimates are SEKF quantities kept on the CAUV, so the constraint costs
**0 extra bytes**. An absolute message (GPS) replaces the entry and its first estimate.

With ``window="second_moment"`` every REKF accumulates the shrunk displacement
:math:`\tilde d` (still the 2 Jacobian parameters) and the exact process noise
(:mod:`estimators.second_order`); with ``ranges="second_order"`` the SEKF's range update
is the Gaussian second-order one (:mod:`estimators.range_second_order`), from the SEKF's
relative-position covariance: everything it needs is on the CAUV.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel

from .base import POSE_COV_REPLY, Estimator
from .centralized_ekf import joint_propagate_run
from .centralized_fej import propagate_nullspace, team_nullspace
from .components import LinearRange
from .ekf import block_diag, joseph_kernel, pose_fix, range_kernel
from .events import GpsEvent, RangeEvent, TxEvent
from .messages import MessageLayout, roundtrip_kernel
from .models import as_batch, f64, rot, wrap, wrap1
from .window_kernels import displacement_kernel

__all__ = ["Alg2SlamEKF", "ALG2_UPLINK", "FLAG_ABSOLUTE", "rotate_cov_into",
           "set_absolute_entry", "sekf_predict_reference"]

#: A FAUV's Alg2 message (27 bytes): pose, REKF covariance, Jacobian parameters, flags.
ALG2_UPLINK = MessageLayout("alg2_uplink", (
    ("id", "id"), ("time", "time"), ("x", "pos"), ("y", "pos"), ("theta", "angle"),
    ("cov", "cov3"), ("jac", "vec2"), ("flags", "flags"),
))
#: flags bit 0: the FAUV had a GPS fix since its last observation (absolute message)
FLAG_ABSOLUTE = 1


@njit(cache=True)
def rotate_cov_into(P, alpha, out):
    """out = T P T^T with T = blkdiag(R(alpha), 1), P and out (3, 3)."""
    c, s = math.cos(alpha), math.sin(alpha)
    T = np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)))
    TP = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += T[i, k] * P[k, j]
            TP[i, j] = acc
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += TP[i, k] * T[j, k]
            out[i, j] = acc


@njit(cache=True)
def set_absolute_entry(x, P, o, mx, my, mtheta, mcov):
    """Replace the SEKF entry at ``o`` of one run (``x`` (3N,), ``P`` (3N, 3N)) by an
    absolute pose and covariance (a FAUV with a GPS fix): no cross-covariances."""
    n3 = x.shape[0]
    th = x[o + 2]
    x[o] = mx
    x[o + 1] = my
    x[o + 2] = th + wrap1(mtheta - th)
    for r in range(3):
        for q in range(n3):
            P[o + r, q] = 0.0
            P[q, o + r] = 0.0
    for r in range(3):
        for q in range(3):
            P[o + r, o + q] = mcov[r, q]


@njit(cache=True, nogil=True)
def _sekf_predict_kernel(x, P, anchor, rekf_d, rekf_P, heading0, table, s, has_msg, m_jac,
                         m_theta, m_cov, m_abs, m_x, m_y, first, fej, x_out, P_out, d_used,
                         move_out, first_out):
    """Algorithm 2 steps i)-iii) for every run (see :meth:`Alg2SlamEKF._sekf_predict`; the
    same equations in numpy: :func:`sekf_predict_reference`).

    The means move as in Algorithm 2; the Jacobian of a moved entry v uses its
    displacement, or with ``fej`` ``x_out[v] - first[v]`` (first-estimates Jacobians).
    Also writes the displacements used (``d_used``), the moved entries (``move_out``) and
    the first estimates after the step (``first_out``: moved entries <- their prediction).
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
        # i) the CAUV: its REKF motion since the last SEKF step, rotated into the SEKF frame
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
        # ii) the CCFAUV: the message's REKF window applied to the SEKF's own estimate of it
        # (every other FAUV held still); an absolute message replaces the entry instead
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
            # the FAUV surfaced: its entry is the message pose and covariance
            set_absolute_entry(x_out[b], P_out[b], o, m_x[b], m_y[b], m_theta[b], m_cov[b])
            first_out[b, v, 0] = m_x[b]
            first_out[b, v, 1] = m_y[b]


def sekf_predict_reference(x, P, anchor, rekf_d, rekf_P, heading0, table, s, has_msg, m_jac,
                           m_theta, m_cov, m_abs, m_x, m_y, first, fej):
    """Algorithm 2 steps i)-iii) in plain numpy, run by run, filterpy's way (what
    :func:`_sekf_predict_kernel` is tested against): returns the predicted x, P, the
    displacements of the Jacobians (B, N, 2), the moved entries (B, N) and the first
    estimates after the step (B, N, 2)."""
    B, n3 = x.shape
    N = n3 // 3
    x_out, P_out = x.copy(), np.empty_like(P)
    d_used, move, first_out = np.zeros((B, N, 2)), np.zeros((B, N), bool), first.copy()
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    for b in range(B):
        Phi, Q = np.eye(n3), np.zeros((n3, n3))
        T = np.eye(3)
        # i) CAUV: a = theta - theta_anchor; x_0 += (R(a) d_REKF, theta_REKF - theta_anchor)
        a = x[b, 2] - anchor[b, 0, 2]
        T[:2, :2] = rot(a)
        d = rot(a) @ rekf_d[b, 0]
        x_out[b, :2] += d
        x_out[b, 2] += heading0[b] - anchor[b, 0, 2]
        if fej:                                             # FEJ: d = prior - first estimate
            d = x_out[b, :2] - first[b, 0]
        Phi[:2, 2] = J @ d                                  # Phi_0 = [[I, J d], [0, 1]]
        Q[:3, :3] = T @ rekf_P[b, 0] @ T.T                  # Q_0 = T(a) P_REKF T(a)'
        d_used[b, 0], move[b, 0], first_out[b, 0] = d, True, x_out[b, :2]
        o = 3 * s[b]
        if has_msg and not m_abs[b]:
            # ii) CCFAUV s: the message's window in the SEKF frame, a = theta_s - table_s
            a = x_out[b, o + 2] - table[b, s[b], 2]
            T[:2, :2] = rot(a)
            d = rot(a) @ m_jac[b]
            x_out[b, o:o + 2] += d
            x_out[b, o + 2] += wrap(m_theta[b] - table[b, s[b], 2])
            if fej:
                d = x_out[b, o:o + 2] - first[b, s[b]]
            Phi[o:o + 2, o + 2] = J @ d                     # Phi_s = [[I, J d], [0, 1]]
            Q[o:o + 3, o:o + 3] = T @ m_cov[b] @ T.T        # Q_s = T(a) cov T(a)'
            d_used[b, s[b]], move[b, s[b]], first_out[b, s[b]] = d, True, x_out[b, o:o + 2]
        Pb = Phi @ P[b] @ Phi.T + Q                         # iii) P = Phi P Phi' + Q (eq. 6)
        P_out[b] = 0.5 * (Pb + Pb.T)                        # (symmetrized)
        if has_msg and m_abs[b]:  # a GPS fix: the entry is the message, no cross terms
            th = x_out[b, o + 2]
            x_out[b, o:o + 3] = m_x[b], m_y[b], th + wrap(m_theta[b] - th)
            P_out[b, o:o + 3, :] = 0.0
            P_out[b, :, o:o + 3] = 0.0
            P_out[b, o:o + 3, o:o + 3] = m_cov[b]
            first_out[b, s[b]] = m_x[b], m_y[b]
    return x_out, P_out, d_used, move, first_out


@njit(cache=True)
def _sekf_accept_kernel(ok, x_new, P_new, s, own, x, P, sent, Ps):
    """x, P <- the posterior where ``ok`` (in place); gather FAUV s's part for the reply:
    its pose (heading re-attached to its own transmit-time heading) and marginal covariance."""
    n3 = x.shape[1]
    for b in range(x.shape[0]):
        if ok[b]:
            for i in range(n3):
                x[b, i] = x_new[b, i]
                for j in range(n3):
                    P[b, i, j] = P_new[b, i, j]
        o = 3 * s[b]
        sent[b, 0] = x[b, o]
        sent[b, 1] = x[b, o + 1]
        sent[b, 2] = own[b, 2] + wrap1(x[b, o + 2] - own[b, 2])
        for i in range(3):
            for j in range(3):
                Ps[b, i, j] = P[b, o + i, o + j]


@njit(cache=True)
def _restart_rekf_kernel(got, s, mean_tx, d, S, anchor, table, rekf_d, rekf_P, absolute):
    """Step v) where the reply arrived: FAUV s's REKF restarts at the received pose
    (anchor and the CAUV's table entry), holding the window since its transmission."""
    for b in range(got.shape[0]):
        if got[b]:
            v = s[b]
            for i in range(3):
                anchor[b, v, i] = mean_tx[b, i]
                table[b, v, i] = mean_tx[b, i]
                for j in range(3):
                    rekf_P[b, v, i, j] = S[b, i, j]
            table[b, v, 2] = wrap1(mean_tx[b, 2])
            rekf_d[b, v, 0] = d[b, 0]
            rekf_d[b, v, 1] = d[b, 1]
            absolute[b, v] = False


@njit(cache=True)
def _commit_cauv_kernel(ok, x, P, mean, cov, anchor, rekf_P, rekf_d):
    """Step vi) where ``ok`` (in place): the CAUV's local filter <- the SEKF's CAUV marginal
    (symmetrized), its anchor <- that pose, its REKF reset to zero."""
    for b in range(ok.shape[0]):
        if ok[b]:
            for i in range(3):
                mean[b, 0, i] = x[b, i]
                anchor[b, 0, i] = x[b, i]
                for j in range(3):
                    cov[b, 0, i, j] = 0.5 * (P[b, i, j] + P[b, j, i])
                    rekf_P[b, 0, i, j] = 0.0
            rekf_d[b, 0, 0] = 0.0
            rekf_d[b, 0, 1] = 0.0


@njit(cache=True)
def _restart_commit_kernel(got, s, mean_tx, d, S, ok, x, P, mean, cov, anchor, table, rekf_d,
                           rekf_P, absolute):
    """Steps v) (:func:`_restart_rekf_kernel`, where the reply arrived: ``got``) then vi)
    (:func:`_commit_cauv_kernel`, where the update was applied: ``ok``), in one call."""
    _restart_rekf_kernel(got, s, mean_tx, d, S, anchor, table, rekf_d, rekf_P, absolute)
    _commit_cauv_kernel(ok, x, P, mean, cov, anchor, rekf_P, rekf_d)


@njit(cache=True)
def _range_row_kernel(Ha, Hb, s, H):
    """The SEKF range Jacobian row (B, 1, 3N): Ha on the CAUV's columns, Hb on FAUV s's."""
    for b in range(H.shape[0]):
        for i in range(H.shape[2]):
            H[b, 0, i] = 0.0
        o = 3 * s[b]
        for i in range(3):
            H[b, 0, i] += Ha[b, i]
            H[b, 0, o + i] += Hb[b, i]


#: what :func:`_uplink_kernel` can put in a message column (``MessageLayout.sources``)
_UPLINK_NAMES = ("id", "time", "x", "y", "theta", ("jac", 0), ("jac", 1), "flags")


@njit(cache=True)
def _uplink_kernel(mean, cov, rekf_P, rekf_d, absolute, s, time, src, values, mcov, quantize,
                   kinds, offs, cov_off, half_pos, half, data, vals, P, sd, need):
    """Alg2's uplink of FAUV ``s[b]`` in every run, as a layout's scalar columns ``values``
    (F, B) (column c: entry ``src[c]`` of :data:`_UPLINK_NAMES`) and its ``cov`` field
    ``mcov`` (B, 3, 3): the FAUV's pose (heading wrapped), its REKF covariance and
    displacement, the flags; an absolute message (a GPS fix since its last observation)
    carries its local covariance instead. With ``quantize``, then through the layout's
    byte encoding (:func:`~estimators.messages.roundtrip_kernel`, whose value it returns;
    else 0)."""
    for b in range(s.shape[0]):
        v = s[b]
        a = absolute[b, v]
        for c in range(src.shape[0]):
            k = src[c]
            if k == 0:
                values[c, b] = v
            elif k == 1:
                values[c, b] = time
            elif k == 4:
                values[c, b] = wrap1(mean[b, v, 2])
            elif k < 4:
                values[c, b] = mean[b, v, k - 2]
            elif k < 7:
                values[c, b] = rekf_d[b, v, k - 5]
            else:
                values[c, b] = FLAG_ABSOLUTE if a else 0
        src_cov = cov if a else rekf_P
        for i in range(3):
            for j in range(3):
                mcov[b, i, j] = src_cov[b, v, i, j]
    if not quantize:
        return 0
    return roundtrip_kernel(values, kinds, offs, cov_off, half_pos, half, mcov, data, vals, P,
                            sd, need)


@batch_kernel("bbbbbbbb-bbbbbbb-bb--bbb---bbbbbbbbbbbbbbbb",
              work="x.size * x.shape[1] ** 2")
@njit(cache=True, nogil=True)
def _range_event_kernel(x, P, anchor, rekf_d, rekf_P, mean, table, s, has_msg, m_jac, m_theta,
                        m_cov, m_abs, m_x, m_y, first, fej, raw, rx_lag, k, dt, z, valid, own,
                        r_var, gate, update, lever, x_p, P_p, d_used, move, first_out, h, Ha, H,
                        x_new, P_new, applied, sent, Ps, rejected, updates):
    """Algorithm 2's range event in every run, in one call: the CAUV's ``lever`` arm from
    its reception instant (``rx_lag`` before sub-step ``k``) to now
    (:meth:`~estimators.base.Estimator.cauv_lever`, from the block's raw chain), steps i)-iii)
    (:func:`_sekf_predict_kernel`: ``x_p``, ``P_p`` and the step's ``d_used``, ``move``,
    ``first_out``), the range ``h`` and its Jacobian (``Ha`` on the CAUV, the SEKF row
    ``H``) from the predicted CAUV through its ``lever`` arm to the predicted FAUV s,
    then, with ``update``, the EKF's range update (:func:`~estimators.ekf.joseph_update` of
    the innovation ``z - h`` with noise ``r_var``, gated at ``gate``, in the runs ``valid``:
    ``x_new``, ``P_new``, ``applied``) and step iv) where applied
    (:func:`_sekf_accept_kernel`: x, P and the reply's ``sent``, ``Ps``). Without
    ``update`` (another range updater or joint update) it stops after the Jacobian; with
    it, the runs' counts of ``rejected`` and applied ``updates`` (in place)."""
    B = x.shape[0]
    heading0 = np.empty(B)
    frac = np.empty(B)
    for b in range(B):
        heading0[b] = mean[b, 0, 2]
        frac[b] = k - rx_lag[b] / dt
    displacement_kernel(raw, frac, k, heading0, np.zeros(B, np.int64), lever)
    _sekf_predict_kernel(x, P, anchor, rekf_d, rekf_P, heading0, table, s, has_msg, m_jac,
                         m_theta, m_cov, m_abs, m_x, m_y, first, fej, x_p, P_p, d_used, move,
                         first_out)
    pa = np.empty((B, 2))
    pb = np.empty((B, 2))
    for b in range(B):
        o = 3 * s[b]
        pa[b, 0], pa[b, 1] = x_p[b, 0], x_p[b, 1]
        pb[b, 0], pb[b, 1] = x_p[b, o], x_p[b, o + 1]
    Hb = np.empty((B, 3))
    # (booleans known at run time: a literal True would compile the callee once more, for
    # the literal's type, on every first run)
    yes = B >= 0
    range_kernel(pa, lever, pb, np.zeros((0, 2)), yes, not yes, h, Ha, Hb)
    _range_row_kernel(Ha, Hb, s, H)
    if not update:
        return
    y = np.empty((B, 1))
    for b in range(B):
        y[b, 0] = z[b] - h[b]
    R = np.full((1, 1, 1), r_var)
    joseph_kernel(x_p, P_p, H, y, R, valid, gate, np.zeros(1, np.bool_), yes, x_new, P_new,
                  applied, np.empty(B), np.empty((B, 1, 1)))
    for b in range(B):
        rejected[b] += valid[b] and not applied[b]
        updates[b] += applied[b]
    _sekf_accept_kernel(applied, x_new, P_new, s, own, x, P, sent, Ps)


class Alg2SlamEKF(Estimator):
    """Algorithm 2: SEKF over all poses on the CAUV + an REKF on every vehicle.

    Parameters
    ----------
    fej : bool
        First-estimates Jacobians in the SEKF (module docstring).
    window, ranges
        The REKF windows and the SEKF range update (:mod:`estimators.variants`).
    **kwargs
        As :class:`~estimators.base.Estimator`.

    Attributes
    ----------
    x, P : (B, 3N), (B, 3N, 3N)
        The CAUV's SEKF.
    first : (B, N, 2)
        The SEKF entries' first estimates (kept with ``fej`` or ``track_nullspace``).
    track_nullspace : bool
        Set before ``reset`` to keep ``null`` (B, 3N, 3), the SEKF's unobservable
        directions propagated by the Jacobians it used, and ``null_info`` (B, 3),
        the information its range updates gained along them,
        :math:`\\sum_k (H_k N_k)^2 / R`.
    """

    name = "alg2"
    uplink = ALG2_UPLINK
    downlink = POSE_COV_REPLY
    window_covs = ("cov", "rekf_P")
    choices = ("window", "fej", "ranges")
    track_nullspace = False
    _kernel_update = True  # the EKF's joint update (a subclass replacing it: False)

    # ------------------------------------------------------------------ state
    def _reset_extra(self) -> None:
        B, N = self.B, self.N
        self.x = self.mean.reshape(B, 3 * N).copy()
        self.P = block_diag(self.cov)
        self.rekf_P = np.zeros((B, N, 3, 3))
        self.rekf_d = np.zeros((B, N, 2))
        self.anchor = self.mean.copy()  # each vehicle's REKF reset pose
        self.table = self.mean.copy()  # the CAUV's table: anchor it last sent each FAUV
        self.absolute = np.zeros((B, N), bool)  # GPS fix since the last observation
        self._zero_msg = (np.zeros(B), np.zeros((B, 2)), np.zeros((B, 3, 3)))
        self.first = self.mean[..., :2].copy()  # first estimates: the priors (B, N, 2)
        if self.track_nullspace:
            self.null = team_nullspace(self.mean)
            self.null_info = np.zeros((B, 3))

    def _propagate(self, j: int, k: int, d: np.ndarray, S: np.ndarray,
                   heading: np.ndarray) -> None:
        # rekf_P = apply_phi(rekf_P, d) + S is carried with the window (window_covs)
        self.rekf_d = self.rekf_d + d

    # ------------------------------------------------------------------ messages
    def _uplink(self, tx: TxEvent, quantize: bool) -> dict[str, np.ndarray]:
        """The uplink (:func:`_uplink_kernel`), through its byte encoding if ``quantize``."""
        lay = self.uplink
        src = lay.sources(_UPLINK_NAMES, f"{self.name}'s uplink")
        values, mcov = np.empty((len(src), self.B)), np.empty((self.B, 3, 3))
        data, vals, P, sd, need = bufs = lay.roundtrip_buffers(self.B)
        pending = _uplink_kernel(self.mean, self.cov, self.rekf_P, self.rekf_d, self.absolute,
                                 np.ascontiguousarray(tx.sender, np.int64), float(tx.time), src,
                                 values, mcov, quantize, *lay.kernel_plan, *bufs)
        if not quantize or pending < 0:  # (the encoding names a value it refuses)
            msg = lay.from_columns(values, {"cov": mcov})
            return lay.roundtrip(msg) if quantize else msg
        lay.finish_cov(pending, P, sd, need)
        return lay.from_columns(vals, {"cov": P})

    def make_message(self, tx: TxEvent) -> dict[str, np.ndarray]:
        return self._uplink(tx, False)

    def uplink_message(self, tx: TxEvent) -> dict[str, np.ndarray]:
        return self._uplink(tx, self.quantize)

    # ------------------------------------------------------------------ SEKF steps
    def _message_args(self, msg: dict[str, np.ndarray] | None) -> tuple:
        """The uplink message as the predict kernel's arguments (has_msg, jac, theta, cov,
        absolute, x, y); zeros without one."""
        if msg is None:
            z1, z2, z3 = self._zero_msg
            return False, z2, z1, z3, np.zeros(self.B, bool), z1, z1
        absolute = (np.asarray(msg["flags"]).astype(np.int64) & FLAG_ABSOLUTE) > 0
        return (True, f64(msg["jac"]), f64(msg["theta"]), f64(msg["cov"]), absolute,
                f64(msg["x"]), f64(msg["y"]))

    def _step_outputs(self) -> tuple[np.ndarray, ...]:
        """Fresh x, P, d_used, move and first_out of an SEKF step."""
        B, N = self.B, self.N
        return (np.empty_like(self.x), np.empty_like(self.P), np.empty((B, N, 2)),
                np.empty((B, N), bool), np.empty((B, N, 2)))

    def _sekf_predict(self, s: np.ndarray, msg: dict[str, np.ndarray] | None):
        r"""Steps i)-iii) for every run; returns the predicted (x, P) and the step's
        ``(first estimates after it, Jacobian displacements, moved entries)``, kept by
        :meth:`_keep_first` where the step is accepted.

        i) CAUV entry: :math:`x_0 \leftarrow x_0 + (R(\alpha_0) d_{REKF,0},
        \hat\theta_0 - \theta_{anchor,0})` with :math:`\alpha_0` = SEKF heading -
        anchor heading, noise :math:`T(\alpha_0) P_{REKF,0} T(\alpha_0)^T`;
        ii) CCFAUV ``s``: the same with the message's (theta, cov, jac) and the
        table's anchor heading (absolute message: entry replaced, cross terms zeroed);
        iii) :math:`P \leftarrow \Phi P \Phi^T + Q_{SEKF}` (eq. 6), with FEJ Jacobians
        when ``fej``.
        """
        s = np.ascontiguousarray(s, np.int64)
        x_out, P_out, d_used, move, first_out = self._step_outputs()
        _sekf_predict_kernel(self.x, self.P, self.anchor, self.rekf_d, self.rekf_P,
                             f64(self.mean[:, 0, 2]), self.table, s,
                             *self._message_args(msg), self.first, self.fej,
                             x_out, P_out, d_used, move, first_out)
        return x_out, P_out, (first_out, d_used, move)

    def _keep_first(self, ok: np.ndarray, step: tuple, ev: RangeEvent | None = None,
                    lever: np.ndarray | None = None) -> None:
        """The SEKF step was kept where ``ok``: its first estimates too, and with
        ``track_nullspace`` the propagated null space (and, for a range ``ev``, the
        information gained along it)."""
        if not (self.fej or self.track_nullspace) or not ok.any():
            return
        first_out, d_used, move = step
        if self.track_nullspace:
            null = propagate_nullspace(self.null, d_used, move)
            if ev is not None:
                self._record_info(ev, lever, first_out, null, ok)
            self.null[ok] = null[ok]
        self.first[ok] = first_out[ok]

    def _record_info(self, ev: RangeEvent, lever: np.ndarray, first_out: np.ndarray,
                     null: np.ndarray, ok: np.ndarray) -> None:
        """null_info += (H N)^2 / R, H the SEKF's range row at the predicted entries."""
        b = self._b
        s = ev.sender
        q0 = first_out[:, 0] - lever
        qs = first_out[b, s]
        r = q0 - qs
        h = np.maximum(np.hypot(r[:, 0], r[:, 1]), 1e-9)
        u = r / h[:, None]
        Ha = np.stack([u[:, 0], u[:, 1], u[:, 0] * lever[:, 1] - u[:, 1] * lever[:, 0]], -1)
        Hb = np.stack([-u[:, 0], -u[:, 1], np.zeros(len(b))], -1)
        n3 = null.reshape(len(b), self.N, 3, 3)
        hn = np.einsum("bi,bir->br", Ha, n3[:, 0]) + np.einsum("bi,bir->br", Hb, n3[b, s])
        self.null_info += ok[:, None] * hn ** 2 / ev.r_var

    def _commit_cauv(self, ok: np.ndarray) -> None:
        """Step vi): CAUV local <- SEKF CAUV marginal, its REKF reset (where ``ok``)."""
        _commit_cauv_kernel(ok, self.x, self.P, self.mean, self.cov, self.anchor, self.rekf_P,
                            self.rekf_d)

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        """Algorithm 2, step 2a (i-vi) in every run with a valid range: steps i)-iv) in one
        kernel call (:func:`_range_event_kernel`) for the EKF's range update; another range
        updater or joint update takes the predicted SEKF from it and makes its own."""
        B, N = self.B, self.N
        s = np.ascontiguousarray(ev.sender, np.int64)
        x_p, P_p, d_used, move, first_out = self._step_outputs()
        lever, h, Ha, H = np.empty((B, 2)), np.empty(B), np.empty((B, 3)), np.empty((B, 1, 3 * N))
        x_new, P_new, ok = np.empty_like(self.x), np.empty_like(self.P), np.empty(B, bool)
        sent, Ps_post = np.empty((B, 3)), np.empty((B, 3, 3))
        fused = self._fused_range
        own = self._tx["mean"]
        self.odo.check_window(0, self.k)
        _range_event_kernel(self.x, self.P, self.anchor, self.rekf_d, self.rekf_P, self.mean,
                            self.table, s, *self._message_args(ev.message), self.first,
                            self.fej, self.odo.raw, as_batch(ev.rx_lag, (B,)), self.k, self.dt,
                            ev.z, valid, own, float(ev.r_var),
                            math.inf if self.gate is None else float(self.gate), fused, lever,
                            x_p, P_p, d_used, move, first_out, h, Ha, H, x_new, P_new, ok,
                            sent, Ps_post, self.rejected, self.updates)
        if not fused:
            corr, R = self.ranges.terms(ev, P_p, s, h, Ha)
            y = (ev.z - h if corr is None else ev.z - h - corr)[:, None]
            x_new, P_new, res = self._joint_update(x_p, P_p, H, y, R, valid)
            ok = res.applied
            self.rejected += valid & ~ok
            self.updates += ok
        if not ok.any():
            return
        self._keep_first(ok, (first_out, d_used, move), ev, lever)
        # iv) keep the posterior where applied; v) reply to the CCFAUV with its part
        # (pose at transmission, marginal covariance); its REKF restarts at the received pose
        if not fused:
            _sekf_accept_kernel(ok, x_new, P_new, s, own, self.x, self.P, sent, Ps_post)
        rep = self.reply_to_sender(ev, sent, Ps_post, ok)
        # and vi) the CAUV
        _restart_commit_kernel(rep["ok"], s, rep["mean_tx"], rep["d"], rep["S"], ok, self.x,
                               self.P, self.mean, self.cov, self.anchor, self.table, self.rekf_d,
                               self.rekf_P, self.absolute)

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if "_joint_update" in vars(cls):  # another joint update: the range kernel stops before
            cls._kernel_update = False

    @property
    def _fused_range(self) -> bool:
        """Whether the range event's kernel makes the update too: the EKF's range terms
        (:class:`~estimators.components.LinearRange`) and joint update."""
        return self._kernel_update and type(self.ranges) is LinearRange

    # ------------------------------------------------------------------ GPS
    def _gps_extras(self, mask: np.ndarray) -> tuple[str | None, str | None] | None:
        """FAUV fixes only: the windows feed ``rekf_d``, a fix sets ``absolute`` (a CAUV
        fix takes the per-event hooks: the SEKF step)."""
        cls = type(self)
        if cls.on_gps is Alg2SlamEKF.on_gps and cls._propagate is Alg2SlamEKF._propagate \
                and not mask[:, :, 0].any():
            return "rekf_d", "absolute"
        return None

    def on_gps(self, ev: GpsEvent) -> None:
        """FAUV fixes: local update + absolute flag (an absolute message replaces the
        entry and its first estimate at the next range). CAUV fix: SEKF i), pose update,
        vi) (the CAUV entry's first estimate <- its prediction)."""
        m0 = ev.mask[:, 0]
        # the CAUV's own fix goes to the SEKF below, not to its local filter
        fauv = ev.fauv_fixes()
        if fauv is not None:
            super().on_gps(fauv)
            self.absolute |= fauv.mask
        if not m0.any():  # FAUV fixes only (the CAUV does not surface in the paper)
            return
        m0 = m0.copy()
        x_p, P_p, step = self._sekf_predict(np.ones(self.B, int), None)
        x_new, P_new, res = pose_fix(x_p, P_p, ev.z[:, 0], ev.R, m0, 0, 3)
        ok = res.applied
        self.x = np.where(ok[:, None], x_new, self.x)
        self.P = np.where(ok[:, None, None], P_new, self.P)
        self._keep_first(ok, step)
        self._commit_cauv(ok)
        self._fix_since_tx[:, 0] |= m0


ESTIMATORS = {"alg2": Alg2SlamEKF}
