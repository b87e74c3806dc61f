r"""Bias-augmented estimators: every vehicle also estimates its speed scale and gyro bias.

Real dead reckoning is biased: a robot that drives 8 % slower than commanded, or a
gyro that reads 0.003 rad/s too much, drifts in a way that the white noise Q of
eq. 2 cannot describe, and every filter built on that Q becomes overconfident
(MRCLAM Dataset 6: the cooperative filters' NEES is 5-55). The standard remedy in
dead-reckoning navigation is to estimate the biases as states. Here each vehicle's
state is

.. math::  z = (x, y, \theta, s, b)

with the *speed scale error* :math:`s` (the sensor reports :math:`1 + s` times the
true velocity) and the *gyro bias* :math:`b` (the sensor reports the true turn rate
plus :math:`b`), both random walks. The motion model (eq. 8 with corrected controls)
for a measured control :math:`(v_x, v_y, \omega)` over one step:

.. math::

    \Delta p = dt\,R(\theta)\,v / (1 + s), \qquad p^+ = p + \Delta p, \qquad
    \theta^+ = \theta + dt\,(\omega - b), \qquad s^+ = s + w_s, \quad b^+ = b + w_b,

with Jacobian :math:`A = I_5 + E`, :math:`E_{p\theta} = J\Delta p`,
:math:`E_{ps} = -\Delta p/(1+s)`, :math:`E_{\theta b} = -dt` (zero elsewhere), and
process noise :math:`dt^2 R(\theta)\,\mathrm{diag}(q_x, q_y) R(\theta)^T` on the position,
:math:`dt^2 q_\theta` on the heading (Q of eq. 2, per step, as in the other filters)
and :math:`\sigma_s^2 dt`, :math:`\sigma_b^2 dt` on the biases (``bias_rw``: densities).
Predictions run one step at a time (:func:`vehicle_window`), so a window split by
events gives the same numbers as an unsplit one (results never depend on the batch).

Three architectures, as for the pose-only filters:

``prediction_bias``
    Dead reckoning with the 5-state local filters (the biases are only observed
    through GPS fixes).
``cekf_bias``
    The centralized EKF over all 5N states (:class:`CentralizedBias`).
``alg2_bias``
    Algorithm 2 (:class:`Alg2Bias`): the SEKF holds all 5N states, the REKF of every
    vehicle carries the window's Jacobian with respect to its biases.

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
  with pose and biases uncorrelated; the SEKF on the CAUV keeps the correlation.

With zero bias prior and zero random walks every filter here equals its pose-only
parent (``prediction``, ``cekf``, ``alg2``) up to round-off, and with two vehicles,
exact messages and an instantaneous exchange ``alg2_bias`` equals ``cekf_bias``
(tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .base import Estimator
from .ekf import joseph_update, range_measurement, symmetrize
from .events import GpsEvent, RangeEvent, TxEvent
from .messages import MessageLayout
from .models import f64, wrap, wrap1
from .validation import number

__all__ = ["BiasAugmented", "PredictionBias", "CentralizedBias", "Alg2Bias", "ALG2_BIAS_UPLINK",
           "ALG2_BIAS_REPLY", "vehicle_window", "DEFAULT_BIAS_STD", "DEFAULT_BIAS_RW"]

#: prior standard deviations of (speed scale error, gyro bias [rad/s]) by default
DEFAULT_BIAS_STD = (0.02, 0.002)
#: random-walk densities of (speed scale error [1/s], gyro bias [rad^2/s^3]) by default
DEFAULT_BIAS_RW = (1e-7, 1e-9)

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


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _step(ux, uy, uw, dt, qx, qy, qt, m, P, o, n):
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
    # G Q G^T: body-frame velocity noise rotated by theta, turn-rate noise
    d2 = dt * dt
    cc, ss, cs = c * c, sn * sn, c * sn
    P[o, o] += d2 * (cc * qx + ss * qy)
    P[o + 1, o + 1] += d2 * (ss * qx + cc * qy)
    P[o, o + 1] += d2 * cs * (qx - qy)
    P[o + 1, o] += d2 * cs * (qx - qy)
    P[o + 2, o + 2] += d2 * qt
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
    c, sn = math.cos(th), math.sin(th)
    d2 = dt * dt
    cc, ss, cs = c * c, sn * sn, c * sn
    R[0, 0] += d2 * (cc * qx + ss * qy)
    R[1, 1] += d2 * (ss * qx + cc * qy)
    R[0, 1] += d2 * cs * (qx - qy)
    R[1, 0] += d2 * cs * (qx - qy)
    R[2, 2] += d2 * qt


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
        dpx, dpy = _step(u[b, i, v, 0], u[b, i, v, 1], u[b, i, v, 2], dt, qx, qy, qt, m, P, 0, 5)
        P[3, 3] += rw[0]
        P[4, 4] += rw[1]
        if rekf:
            _rekf_step(dpx, dpy, th, dt, qx, qy, qt, d, g, R, nsteps[0])
            nsteps[0] += 1
        if traj.shape[0] > 0:
            for c in range(3):
                traj[b, t_off + i - j, v, c] = m[c]
    for r in range(5):
        for c in range(r + 1, 5):
            a = 0.5 * (P[r, c] + P[c, r])
            P[r, c] = a
            P[c, r] = a


@njit(cache=True, nogil=True)
def _local_kernel(u, dt, js, ks, lo, q, rw, xb, Pb, rekf, rd, rg, rP, rn, traj):
    """Every vehicle's local filter (and REKF) of run b from sub-step js[b] to ks[b]
    (:func:`vehicle_window`); the poses at sub-step i go to ``traj[b, i - 1 - lo]``."""
    B, N = xb.shape[0], xb.shape[1]
    for b in range(B):
        for v in range(N):
            vehicle_window(u, b, v, js[b], ks[b], dt, q[v], rw[v], xb[b, v], Pb[b, v], rekf,
                           rd[b, v], rg[b, v], rP[b, v], rn[b, v:v + 1], traj, js[b] - lo)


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
                _step(u[b, i, v, 0], u[b, i, v, 1], u[b, i, v, 2], dt, q[v, 0], q[v, 1],
                      q[v, 2], x[b], P[b], o, n)
                P[b, o + 3, o + 3] += rw[v, 0]
                P[b, o + 4, o + 4] += rw[v, 1]
                for c in range(3):
                    traj[b, i - lo, v, c] = x[b, o + c]
        for r in range(n):
            for c in range(r + 1, n):
                a = 0.5 * (P[b, r, c] + P[b, c, r])
                P[b, r, c] = a
                P[b, c, r] = a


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
    for r in range(n):
        for c in range(r + 1, n):
            a = 0.5 * (out[r, c] + out[c, r])
            out[r, c] = a
            out[c, r] = a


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
            th = x_out[b, o + 2]
            x_out[b, o] = m_x[b]
            x_out[b, o + 1] = m_y[b]
            x_out[b, o + 2] = th + wrap1(m_theta[b] - th)
            for r in range(3):
                for q in range(n):
                    P_out[b, o + r, q] = 0.0
                    P_out[b, q, o + r] = 0.0
            for r in range(3):
                for q in range(3):
                    P_out[b, o + r, o + q] = m_cov[b, r, q]


# ----------------------------------------------------------------------------- estimators
def _pair(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    try:
        a, c = (float(number(f"{name}[{i}]", v, lo, hi)) for i, v in enumerate(value))
    except TypeError:
        raise ValueError(f"{name} must be 2 numbers, got {value!r}") from None
    return a, c


def _range_row(s: np.ndarray, Ha: np.ndarray, Hb: np.ndarray, N: int) -> np.ndarray:
    """The joint range Jacobian (B, 1, 5N): ``Ha`` on the CAUV's pose, ``Hb`` on FAUV s's."""
    B = Ha.shape[0]
    H = np.zeros((B, 1, 5 * N))
    H[:, 0, :3] = Ha
    H[np.arange(B)[:, None], 0, 5 * s[:, None] + np.arange(3)] += Hb
    return H


def _pose_fix(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, mask: np.ndarray,
              v: int):
    """A GPS pose fix ``z`` (B, 3) of vehicle v's pose rows of the joint (x, P) (5 states per
    vehicle), in the runs ``mask``: returns the updated (x, P, UpdateResult)."""
    B, n = x.shape
    H = np.zeros((B, 3, n))
    H[:, :, 5 * v:5 * v + 3] = np.eye(3)
    return joseph_update(x, P, H, z - x[:, 5 * v:5 * v + 3], R, mask=mask, angle_rows=(2,))


@dataclass(frozen=True)
class _Model:
    """A bias filter's per-vehicle settings (N rows each; not per-run state)."""

    bias_std: np.ndarray
    bias_rw: np.ndarray
    bias0: np.ndarray
    qn: np.ndarray
    rw_step: np.ndarray


class BiasAugmented(Estimator):
    """Base of the bias-augmented filters: per-vehicle 5-state local filters (module docstring).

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

    uplink = None
    downlink = None
    uses_tx_state = False
    window_covs = ()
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
        _local_kernel(f64(self.odo.u), self.dt, js, ks, lo, m.qn, m.rw_step, self.xb,
                      self.Pb, False, z, z, np.zeros((self.B, self.N, 3, 3)),
                      np.zeros((self.B, self.N), np.int64), traj)

    def lever_scale(self, v) -> np.ndarray:
        """1 / (1 + s) of vehicle ``v`` (an int or (B,) ints) in every run: the speed
        correction of a lever arm from the raw odometry chain."""
        return 1.0 / (1.0 + self.xb[self._b, v, 3])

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


class CentralizedBias(BiasAugmented):
    """The centralized EKF over every vehicle's pose and odometry biases (5N states).

    As :class:`~estimators.centralized_ekf.CentralizedEKF`: fed every vehicle's odometry
    at every step (the bandwidth it would need is the same), ranges update the joint
    state with both lever arms (scaled by each vehicle's speed correction), GPS fixes
    update the pose rows.
    """

    name = "cekf_bias"
    variant_of = "cekf"

    def _reset_extra(self) -> None:
        super()._reset_extra()
        B, N = self.B, self.N
        self.x = self.xb.reshape(B, 5 * N).copy()
        self.P = np.zeros((B, 5 * N, 5 * N))
        for n in range(N):
            self.P[:, 5 * n:5 * n + 5, 5 * n:5 * n + 5] = self.Pb[:, n]

    def _sync(self) -> None:
        B, N = self.B, self.N
        self.xb = self.x.reshape(B, N, 5)
        idx = np.arange(N)
        blocks = self.P.reshape(B, N, 5, N, 5)
        self.Pb = np.ascontiguousarray(np.moveaxis(blocks[:, idx, :, idx, :], 0, 1))
        super()._sync()

    def _step_window(self, js: np.ndarray, ks: np.ndarray, lo: int, traj: np.ndarray) -> None:
        m = self._model
        _joint_kernel(f64(self.odo.u), self.dt, js, ks, lo, m.qn, m.rw_step, self.x, self.P,
                      traj)
        self.bytes_sent += 6 * (self.N - 1) * (ks - js)

    def on_range(self, ev: RangeEvent) -> None:
        """Joint range update, CAUV and FAUV ``s`` held at the current time (lever arms)."""
        valid = np.asarray(ev.valid, bool)
        if not valid.any():
            return
        B, N = self.B, self.N
        b = self._b
        s = ev.sender
        lever0 = self.cauv_lever(ev) * self.lever_scale(0)[:, None]
        ms = self.mean[b, s]
        lever_s = self.odo.displacement_since(np.full(B, float(ev.tx_index)), self.k, ms[:, 2],
                                              s) * self.lever_scale(s)[:, None]
        m0 = self.mean[:, 0]
        h, Ha, Hb = range_measurement(m0[:, :2], m0[:, 2], lever0, ms[:, :2], ms[:, 2], lever_s)
        x_new, P_new, res = self._update(self.x, self.P, _range_row(s, Ha, Hb, N),
                                         (ev.z - h)[:, None], np.array([[ev.r_var]]), valid)
        self.rejected += valid & ~res.applied
        self.updates += res.applied
        self.x, self.P = x_new, P_new
        self._sync()

    def _update(self, x, P, H, y, R, mask):
        """The joint update (a hook: the invariant variant replaces it)."""
        return joseph_update(x, P, H, y, R, mask=mask, gate=self.gate)

    def on_gps(self, ev: GpsEvent) -> None:
        """Pose fixes update the joint state (one 3-row update per surfaced vehicle)."""
        for n in range(self.N):
            if ev.mask[:, n].any():
                self.x, self.P, _ = _pose_fix(self.x, self.P, ev.z[:, n], ev.R, ev.mask[:, n], n)
        self._sync()
        self._fix_since_tx |= ev.mask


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

    def _reset_extra(self) -> None:
        super()._reset_extra()
        B, N = self.B, self.N
        self.x = self.xb.reshape(B, 5 * N).copy()
        self.P = np.zeros((B, 5 * N, 5 * N))
        for n in range(N):
            self.P[:, 5 * n:5 * n + 5, 5 * n:5 * n + 5] = self.Pb[:, n]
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
        _local_kernel(f64(self.odo.u), self.dt, js, ks, lo, m.qn, m.rw_step, self.xb,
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

    def _update(self, x, P, H, y, R, mask):
        """The SEKF update (a hook: the invariant variant replaces it)."""
        return joseph_update(x, P, H, y, R, mask=mask, gate=self.gate)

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

    def on_range(self, ev: RangeEvent) -> None:
        """Algorithm 2, step 2a (i-vi), with bias states, in every run with a valid range."""
        valid = np.asarray(ev.valid, bool)
        if not valid.any():
            return
        B, N = self.B, self.N
        b = self._b
        s = ev.sender
        tx_step = self._step0 + ev.tx_index
        lever = self.cauv_lever(ev) * self.lever_scale(0)[:, None]
        x_p, P_p = self._sekf_predict(s, ev.message, np.full(B, tx_step, np.int64))
        xr = x_p.reshape(B, N, 5)
        x0, xs = xr[:, 0], xr[b, s]
        h, Ha, Hb = range_measurement(x0[:, :2], x0[:, 2], lever, xs[:, :2], xs[:, 2], None)
        x_new, P_new, res = self._update(x_p, P_p, _range_row(s, Ha, Hb, N),
                                         (ev.z - h)[:, None], np.array([[ev.r_var]]), valid)
        ok = res.applied
        self.rejected += valid & ~ok
        self.updates += ok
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
        fauv = ev.mask.copy()
        fauv[:, 0] = False
        if fauv.any():
            super().on_gps(GpsEvent(ev.index, ev.time, fauv, ev.z, ev.R))
            self.absolute |= fauv
        if m0.any():
            B = self.B
            x_p, P_p = self._sekf_predict(np.ones(B, np.int64), None,
                                          np.full(B, self._step0 + self.k, np.int64))
            x_new, P_new, res = _pose_fix(x_p, P_p, ev.z[:, 0], ev.R, m0, 0)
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


ESTIMATORS = {"prediction_bias": PredictionBias, "cekf_bias": CentralizedBias,
              "alg2_bias": Alg2Bias}
