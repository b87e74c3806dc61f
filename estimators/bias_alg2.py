r"""Algorithm 2 with speed scale and gyro bias states (``alg2_bias``, :class:`Alg2Bias`; the
bias model: :mod:`estimators.bias_augmented`).

Alg2's window with biases
-------------------------
Within one REKF window (from the anchor, the pose and biases last received from the
CAUV, to now: n steps) the vehicle dead-reckons with the anchor's biases
:math:`(s_a, b_a)`. The window's Jacobian is

.. math::

    \Phi = \begin{bmatrix} I_2 & J d & -d/(1+s_a) & g \\ 0 & 1 & 0 & -n\,dt \\
           0 & 0 & 1 & 0 \\ 0 & 0 & 0 & 1 \end{bmatrix}, \qquad
    d = \sum_i \Delta p_i, \qquad g = \frac{\partial p}{\partial b} = -dt \sum_i i\,J\Delta p_i

(i: steps since the anchor): 4 free numbers, the paper's 2 plus :math:`g`. The CAUV
knows :math:`(s_a, b_a)` (it sent them) and n (the times of its own exchanges), so the
uplink adds only :math:`g`, as two float16 (4 bytes). The SEKF applies the window to
its own estimate of the vehicle, to first order in the difference between its bias
estimates and the anchor's: :math:`p \leftarrow p + d - d\,\delta s/(1+s_a) + g\,\delta b`,
:math:`\theta \leftarrow \theta + \Delta\theta - n\,dt\,\delta b`; the process noise is the
REKF's pose covariance (odometry noise, as in Alg2) plus the biases' random walk over
the window, :math:`\mathrm{diag}(\sigma_s^2, \sigma_b^2)\,n\,dt` (added after the window:
the bias is taken as constant within a window and stepping between windows, whose
effect on the pose within one window is negligible against the odometry noise).

Bytes (32-byte frame)
---------------------

* uplink :data:`ALG2_BIAS_UPLINK`, **31 bytes**: Alg2's 27 (id, time, pose, REKF
  covariance, the 2 Jacobian parameters, flags) + :math:`g` (2 x float16).
* reply :data:`ALG2_BIAS_REPLY`, **27 bytes**: Alg2's 18 (id, pose, pose covariance) +
  the bias estimates (2 x float16) + their 2x2 covariance (``cov2``, 5 bytes). The
  cross-covariance between pose and biases (6 more int8 correlations) would make it
  33 bytes, one more than the frame: it is not sent. The CCFAUV's own filter restarts
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .alg2_slam_ekf import set_absolute_entry
from .bias_filter import BiasAugmented, local_kernel, vehicle_window
from .ekf import pose_fix, symmetrize, symmetrize_run
from .events import GpsEvent, RangeEvent, TxEvent
from .messages import MessageLayout
from .models import f64, wrap, wrap1

__all__ = ["Alg2Bias", "ALG2_BIAS_UPLINK", "ALG2_BIAS_REPLY", "joint_phi_run"]

#: flags bit 0: the FAUV had a GPS fix since its last observation (absolute message)
FLAG_ABSOLUTE = 1

#: A FAUV's uplink (31 bytes): Alg2's and the window's Jacobian w.r.t. the gyro bias.
ALG2_BIAS_UPLINK = MessageLayout("alg2_bias_uplink", (
    ("id", "id"), ("time", "time"), ("x", "pos"), ("y", "pos"), ("theta", "angle"),
    ("cov", "cov3"), ("jac", "vec2"), ("jac_bx", "f16"), ("jac_by", "f16"), ("flags", "flags"),
))
#: The CAUV's reply (27 bytes): pose, pose covariance, bias estimates and their covariance.
ALG2_BIAS_REPLY = MessageLayout("alg2_bias_reply", (
    ("id", "id"), ("x", "pos"), ("y", "pos"), ("theta", "angle"), ("cov", "cov3"),
    ("s", "f16"), ("b", "f16"), ("bias_cov", "cov2"),
))


@njit(cache=True)
def joint_phi_run(P, Phi, Q, move, out):
    """out = Phi P Phi^T + blkdiag(Q) for one run: ``Phi`` (N, 5, 5) and ``Q`` (N, 5, 5) the
    blocks of the moved entries (``move`` (N,)), identity and zero elsewhere (eq. 6)."""
    n = P.shape[0]
    N = n // 5
    tmp = np.empty((5, n))
    for r in range(n):
        for c in range(n):
            out[r, c] = P[r, c]
    for v in range(N):
        if move[v]:
            o = 5 * v
            for r in range(5):
                for c in range(n):
                    acc = 0.0
                    for q in range(5):
                        acc += Phi[v, r, q] * out[o + q, c]
                    tmp[r, c] = acc
            for r in range(5):
                for c in range(n):
                    out[o + r, c] = tmp[r, c]
    for v in range(N):
        if move[v]:
            o = 5 * v
            for r in range(5):
                for c in range(n):
                    acc = 0.0
                    for q in range(5):
                        acc += out[c, o + q] * Phi[v, r, q]
                    tmp[r, c] = acc
            for r in range(5):
                for c in range(n):
                    out[c, o + r] = tmp[r, c]
            for r in range(5):
                for c in range(5):
                    out[o + r, o + c] += Q[v, r, c]
    symmetrize_run(out)


@njit(cache=True)
def _window_move(x, o, a, d0, d1, g0, g1, s_a, b_a, dth, nT, pose_cov, rw, Phi, Q):
    """Apply a REKF window to the SEKF entry at ``o`` of ``x`` (in place): displacement d and
    bias Jacobian g (anchor frame; rotated by ``a`` into the SEKF frame), anchor biases
    (s_a, b_a), heading change ``dth``, window length ``nT`` seconds; writes the entry's
    Jacobian ``Phi`` (5, 5) and noise ``Q`` (5, 5)."""
    c, sn = math.cos(a), math.sin(a)
    dx, dy = c * d0 - sn * d1, sn * d0 + c * d1
    gx, gy = c * g0 - sn * g1, sn * g0 + c * g1
    f = 1.0 / (1.0 + s_a)
    ds = x[o + 3] - s_a
    db = x[o + 4] - b_a
    ex = dx - dx * f * ds + gx * db
    ey = dy - dy * f * ds + gy * db
    x[o] += ex
    x[o + 1] += ey
    x[o + 2] += dth - nT * db
    for r in range(5):
        for q in range(5):
            Phi[r, q] = 1.0 if r == q else 0.0
            Q[r, q] = 0.0
    Phi[0, 2] = -ey
    Phi[1, 2] = ex
    Phi[0, 3] = -dx * f
    Phi[1, 3] = -dy * f
    Phi[0, 4] = gx
    Phi[1, 4] = gy
    Phi[2, 4] = -nT
    # the REKF's pose noise rotated into the SEKF frame: T P T^T, T = blkdiag(R(a), 1)
    T = np.array(((c, -sn, 0.0), (sn, c, 0.0), (0.0, 0.0, 1.0)))
    for r in range(3):
        for q in range(3):
            acc = 0.0
            for i in range(3):
                for c2 in range(3):
                    acc += T[r, i] * pose_cov[i, c2] * T[q, c2]
            Q[r, q] = acc
    Q[3, 3] = rw[0] * nT
    Q[4, 4] = rw[1] * nT


@njit(cache=True, nogil=True)
def _sekf_predict_kernel(x, P, anchor, abias, rd, rg, rP, heading0, nT0, table, tbias, s, nTs,
                         has_msg, m_jac, m_jb, m_theta, m_cov, m_abs, m_x, m_y, rw, x_out, P_out):
    """Algorithm 2 steps i)-iii) with bias states for every run (see :class:`Alg2Bias`)."""
    B, n = x.shape
    N = n // 5
    Phi = np.zeros((N, 5, 5))
    Q = np.zeros((N, 5, 5))
    move = np.zeros(N, np.bool_)
    for b in range(B):
        move[:] = False
        for i in range(n):
            x_out[b, i] = x[b, i]
        # i) the CAUV: its REKF window since the last SEKF step
        a = x[b, 2] - anchor[b, 0, 2]
        _window_move(x_out[b], 0, a, rd[b, 0, 0], rd[b, 0, 1], rg[b, 0, 0], rg[b, 0, 1],
                     abias[b, 0, 0], abias[b, 0, 1], heading0[b] - anchor[b, 0, 2], nT0[b],
                     rP[b, 0], rw[0], Phi[0], Q[0])
        move[0] = True
        v = s[b]
        o = 5 * v
        # ii) the CCFAUV: the message's window applied to the SEKF's own estimate of it
        if has_msg and not m_abs[b]:
            a = x_out[b, o + 2] - table[b, v, 2]
            _window_move(x_out[b], o, a, m_jac[b, 0], m_jac[b, 1], m_jb[b, 0], m_jb[b, 1],
                         tbias[b, v, 0], tbias[b, v, 1], wrap1(m_theta[b] - table[b, v, 2]),
                         nTs[b], m_cov[b], rw[v], Phi[v], Q[v])
            move[v] = True
        elif has_msg:  # absolute: only the biases' random walk; the pose is replaced below
            for r in range(5):
                for q in range(5):
                    Phi[v, r, q] = 1.0 if r == q else 0.0
                    Q[v, r, q] = 0.0
            Q[v, 3, 3] = rw[v, 0] * nTs[b]
            Q[v, 4, 4] = rw[v, 1] * nTs[b]
            move[v] = True
        # iii) P <- Phi P Phi^T + Q_SEKF (eq. 6)
        joint_phi_run(P[b], Phi, Q, move, P_out[b])
        if has_msg and m_abs[b]:
            set_absolute_entry(x_out[b], P_out[b], o, m_x[b], m_y[b], m_theta[b], m_cov[b])


class Alg2Bias(BiasAugmented):
    """Algorithm 2 with speed scale and gyro bias states in the SEKF and every REKF.

    The SEKF on the CAUV holds all 5N states; every vehicle's REKF accumulates, besides
    Alg2's displacement and pose noise, the window's Jacobian with respect to its gyro
    bias (module docstring, "Alg2's window with biases"). Steps i)-vi) of Algorithm 2 as
    in :class:`~estimators.alg2_slam_ekf.Alg2SlamEKF`.
    """

    name = "alg2_bias"
    variant_of = "alg2"
    uplink = ALG2_BIAS_UPLINK
    downlink = ALG2_BIAS_REPLY
    uses_tx_state = True
    joint = True

    def _reset_extra(self) -> None:
        super()._reset_extra()
        B, N = self.B, self.N
        self.rekf_d = np.zeros((B, N, 2))
        self.rekf_g = np.zeros((B, N, 2))
        self.rekf_P = np.zeros((B, N, 3, 3))
        self.rekf_n = np.zeros((B, N), np.int64)
        self.anchor = self.mean.copy()  # each vehicle's REKF anchor pose
        self.anchor_bias = self.xb[..., 3:].copy()  # the biases its REKF uses
        self.table = self.mean.copy()  # the CAUV's table: the anchor it last sent each FAUV
        self.table_bias = self.xb[..., 3:].copy()
        self.table_step = np.zeros((B, N), np.int64)  # the anchors' global sub-steps
        self.absolute = np.zeros((B, N), bool)
        self._step0 = 0  # global sub-step of the current block's sub-step 0
        self._last_T = 0  # length of the previous block

    def begin_block(self, odo) -> None:
        super().begin_block(odo)
        self._step0 += self._last_T
        self._last_T = odo.T

    def _step_window(self, js: np.ndarray, ks: np.ndarray, lo: int, traj: np.ndarray) -> None:
        m = self._model
        local_kernel(f64(self.odo.u), self.dt, js, ks, lo, m.qn, m.rw_step, self.xb,
                     self.Pb, True, self.rekf_d, self.rekf_g, self.rekf_P, self.rekf_n, traj)

    # ------------------------------------------------------------------ messages
    def make_message(self, tx: TxEvent) -> dict[str, np.ndarray]:
        b = self._b
        s = tx.sender
        m = self.mean[b, s]
        absolute = self.absolute[b, s]
        cov = np.where(absolute[:, None, None], self.cov[b, s], self.rekf_P[b, s])
        g = self.rekf_g[b, s]
        return {"id": s, "time": np.full(self.B, tx.time), "x": m[:, 0], "y": m[:, 1],
                "theta": wrap(m[:, 2]), "cov": cov, "jac": self.rekf_d[b, s],
                "jac_bx": g[:, 0], "jac_by": g[:, 1],
                "flags": np.where(absolute, FLAG_ABSOLUTE, 0)}

    # ------------------------------------------------------------------ SEKF
    def _sekf_predict(self, s: np.ndarray, msg: dict | None, tx_step: np.ndarray):
        """Steps i)-iii) for every run; returns the predicted (x, P)."""
        B = self.B
        s = np.ascontiguousarray(s, np.int64)
        x_out = np.empty_like(self.x)
        P_out = np.empty_like(self.P)
        now = self._step0 + self.k
        nT0 = (now - self.table_step[:, 0]) * self.dt
        nTs = (tx_step - self.table_step[self._b, s]) * self.dt
        if msg is None:
            z1, z2, z3 = np.zeros(B), np.zeros((B, 2)), np.zeros((B, 3, 3))
            m = (False, z2, z2, z1, z3, np.zeros(B, bool), z1, z1)
        else:
            absolute = (np.asarray(msg["flags"]).astype(np.int64) & FLAG_ABSOLUTE) > 0
            jb = np.stack([msg["jac_bx"], msg["jac_by"]], -1)
            m = (True, f64(msg["jac"]), f64(jb), f64(msg["theta"]), f64(msg["cov"]), absolute,
                 f64(msg["x"]), f64(msg["y"]))
        _sekf_predict_kernel(self.x, self.P, self.anchor, self.anchor_bias, self.rekf_d,
                             self.rekf_g, self.rekf_P, f64(self.mean[:, 0, 2]), f64(nT0),
                             self.table, self.table_bias, s, f64(nTs), *m, self._model.rw_step
                             / self.dt, x_out, P_out)
        return x_out, P_out

    def _commit_cauv(self, ok: np.ndarray) -> None:
        """Step vi) where ``ok``: the CAUV's local filter <- the SEKF's CAUV marginal (5x5),
        its REKF restarts there."""
        if not ok.any():
            return
        self.xb[ok, 0] = self.x[ok, :5]
        self.Pb[ok, 0] = symmetrize(self.P[ok, :5, :5])
        self.anchor[ok, 0] = self.x[ok, :3]
        self.anchor_bias[ok, 0] = self.x[ok, 3:5]
        self.rekf_d[ok, 0] = 0.0
        self.rekf_g[ok, 0] = 0.0
        self.rekf_P[ok, 0] = 0.0
        self.rekf_n[ok, 0] = 0
        self.table_step[ok, 0] = self._step0 + self.k
        self._sync()

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        """Algorithm 2, step 2a (i-vi), with bias states, in every run with a valid range."""
        B, b, s = self.B, self._b, ev.sender
        tx_step = self._step0 + ev.tx_index
        lever = self.cauv_lever(ev) * self.lever_scale(0)[:, None]
        x_p, P_p = self._sekf_predict(s, ev.message, np.full(B, tx_step, np.int64))
        x_new, P_new, ok = self._joint_range(x_p, P_p, x_p.reshape(B, self.N, 5), ev, lever,
                                             None, valid)
        if not ok.any():
            return
        self.x = np.where(ok[:, None], x_new, self.x)
        self.P = np.where(ok[:, None, None], P_new, self.P)
        # v) the reply: FAUV s's part of the posterior, heading re-attached to its own
        idx = 5 * s[:, None] + np.arange(5)
        post = self.x[b[:, None], idx]
        Ps = self.P[b[:, None, None], idx[:, :, None], idx[:, None, :]]
        own = self._tx["mean"]
        sent = post[:, :3].copy()
        sent[:, 2] = own[:, 2] + wrap(post[:, 2] - own[:, 2])
        self._reply(ev, sent, Ps, post[:, 3:], ok, tx_step)
        # vi) the CAUV
        self._commit_cauv(ok)

    def _reply(self, ev: RangeEvent, pose: np.ndarray, P5: np.ndarray, bias: np.ndarray,
               ok: np.ndarray, tx_step: int) -> None:
        """Deliver the CCFAUV's posterior at transmission (pose, pose covariance, biases and
        their covariance: :data:`ALG2_BIAS_REPLY`); its filter and REKF restart there and are
        carried to now with its own odometry. Runs where it had a GPS fix since keep theirs."""
        s = ev.sender
        ok = ok & ~self._fix_since_tx[self._b, s]
        if not ok.any():
            return
        self.bytes_sent += ok * self.downlink.size
        msg = {"id": s, "x": pose[:, 0], "y": pose[:, 1], "theta": wrap(pose[:, 2]),
               "cov": P5[:, :3, :3], "s": bias[:, 0], "b": bias[:, 1], "bias_cov": P5[:, 3:, 3:]}
        rec = self.downlink.roundtrip(msg, self.quantize)
        m = np.zeros((self.B, 5))
        m[:, 0], m[:, 1] = rec["x"], rec["y"]
        m[:, 2] = pose[:, 2] + wrap(rec["theta"] - pose[:, 2])
        m[:, 3], m[:, 4] = rec["s"], rec["b"]
        P = np.zeros((self.B, 5, 5))
        P[:, :3, :3] = rec["cov"]
        P[:, 3:, 3:] = rec["bias_cov"]
        _reply_kernel(f64(self.odo.u), self.dt, ev.tx_index, self.k, self._model.qn,
                      self._model.rw_step, ok, np.ascontiguousarray(s, np.int64), m, P,
                      self.xb, self.Pb,
                      self.rekf_d, self.rekf_g, self.rekf_P, self.rekf_n, self.anchor,
                      self.anchor_bias, self.table, self.table_bias, self.table_step, tx_step,
                      self.absolute)
        self._sync()

    # ------------------------------------------------------------------ GPS
    def on_gps(self, ev: GpsEvent) -> None:
        """FAUV fixes: local update + absolute flag. CAUV fix: SEKF step i), pose update, vi)."""
        m0 = ev.mask[:, 0].copy()
        fauv = ev.fauv_fixes()
        if fauv is not None:
            super().on_gps(fauv)
            self.absolute |= fauv.mask
        if m0.any():
            B = self.B
            x_p, P_p = self._sekf_predict(np.ones(B, np.int64), None,
                                          np.full(B, self._step0 + self.k, np.int64))
            x_new, P_new, res = pose_fix(x_p, P_p, ev.z[:, 0], ev.R, m0, 0, 5)
            ok = res.applied
            self.x = np.where(ok[:, None], x_new, self.x)
            self.P = np.where(ok[:, None, None], P_new, self.P)
            self._commit_cauv(ok)
            self._fix_since_tx[:, 0] |= m0


@njit(cache=True)
def _reply_kernel(u, dt, j, k, q, rw, ok, s, m, P, xb, Pb, rd, rg, rP, rn, anchor, abias, table,
                  tbias, tstep, tx_step, absolute):
    """Step v) where ``ok``: FAUV s's filter <- the received (m, P) at sub-step j, its REKF
    restarted there (anchor, the CAUV's table), both carried to k (:func:`vehicle_window`)."""
    empty = np.zeros((0, 0, 0, 3))
    for b in range(ok.shape[0]):
        if not ok[b]:
            continue
        v = s[b]
        for i in range(5):
            xb[b, v, i] = m[b, i]
            for c in range(5):
                Pb[b, v, i, c] = P[b, i, c]
        for i in range(3):
            anchor[b, v, i] = m[b, i]
            table[b, v, i] = m[b, i]
            for c in range(3):
                rP[b, v, i, c] = 0.0
        table[b, v, 2] = wrap1(m[b, 2])
        for i in range(2):
            abias[b, v, i] = m[b, 3 + i]
            tbias[b, v, i] = m[b, 3 + i]
            rd[b, v, i] = 0.0
            rg[b, v, i] = 0.0
        rn[b, v] = 0
        tstep[b, v] = tx_step
        absolute[b, v] = False
        vehicle_window(u, b, v, j, k, dt, q[v], rw[v], xb[b, v], Pb[b, v], True, rd[b, v],
                       rg[b, v], rP[b, v], rn[b, v:v + 1], empty, 0)
