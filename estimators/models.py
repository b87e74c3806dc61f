r"""The 2-D unicycle motion model (eq. 8) and closed-form dead-reckoning windows.

Discrete model (Euler, time step ``dt``), pose x = (x, y, theta), body-frame
control u = (v_x, v_y, omega):

.. math::

    x_{k+1} = x_k + dt\,(\cos\theta_k v_x - \sin\theta_k v_y), \quad
    y_{k+1} = y_k + dt\,(\sin\theta_k v_x + \cos\theta_k v_y), \quad
    \theta_{k+1} = \theta_k + dt\,\omega.

Its Jacobians are :math:`A_k = \partial f/\partial x = [[I_2, J\,\Delta p_k],[0, 1]]`
with :math:`J = [[0,-1],[1,0]]` and :math:`\Delta p_k = p_{k+1}-p_k`, and
:math:`B_k = \partial f/\partial u = dt\,\mathrm{blkdiag}(R(\theta_k), 1)`.
Products of the :math:`A_k` keep that shape, so the accumulated Jacobian of a
window is :math:`\Phi(k,j) = [[I_2, J(p_k-p_j)],[0,1]]`: it is fully described
by the two numbers :math:`p_k - p_j` (the paper's "(A_i)^{k_i} ... can be fully
described by only 2 parameters").

:class:`OdometryBlock` integrates a block of measured controls once (the *raw
chain*, starting from the origin with heading 0) and keeps running sums, so that
any filter, from any pose at any sub-step ``j``, can be carried to sub-step
``k`` in one vectorized step with exactly the mean and covariance that ``k-j``
EKF predictions (eq. 2) would give:

.. math::

    P_k = \Phi(k,j) P_j \Phi(k,j)^T + S(j,k), \qquad
    S(j,k) = \sum_{i=j}^{k-1} \Phi(k,i+1) B_i Q B_i^T \Phi(k,i+1)^T .

``S(j,k)`` is the covariance of the dead-reckoning noise collected over the
window, i.e. exactly what Alg2's REKF accumulates after a reset (eq. 6).
A filter whose heading at ``j`` is :math:`\hat\theta_j` sees the raw chain
rotated by :math:`\alpha = \hat\theta_j - \Theta_j`; ``S`` rotates with it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel

__all__ = ["rot", "wrap", "wrap1", "integrate", "integrate_vehicle", "OdometryBlock", "apply_phi",
           "as_q", "f64", "as_batch", "first_outside", "ALL_VEHICLES"]

# The hot primitives are numba kernels (``@njit(cache=True)``, no fastmath: results
# stay IEEE-reproducible, and every run b is computed by the same scalar code
# whatever the batch, so a run never depends on the runs beside it). The public
# functions below normalise their inputs (float64, C order) and call them.


def wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True)
def wrap1(a: float) -> float:
    """Scalar :func:`wrap` for the kernels (same floating-point operations)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def rot(theta: np.ndarray) -> np.ndarray:
    """Rotation matrices R(theta), shape theta.shape + (2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def f64(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (the kernels' input)."""
    return np.ascontiguousarray(a, dtype=np.float64)


def as_batch(a, shape: tuple[int, ...], dtype=np.float64, name: str = "argument") -> np.ndarray:
    """``a`` as a C-contiguous array of ``shape`` (broadcast only when needed: cheap at B = 1)."""
    a = np.asarray(a, dtype)
    if a.shape != shape:
        if a.ndim == 0:
            return np.full(shape, a, dtype)
        try:
            a = np.broadcast_to(a, shape)
        except ValueError:
            raise ValueError(f"{name} must have shape {shape} (or broadcast to it), "
                             f"got {a.shape}") from None
    return np.ascontiguousarray(a)


@njit(cache=True)
def first_outside(v, lo, hi):
    """Index of the first entry of ``v`` outside [lo, hi], -1 if none."""
    for i in range(v.shape[0]):
        if v[i] < lo or v[i] > hi:
            return i
    return -1


@njit(cache=True)
def integrate_vehicle(u, b, n, x0, y0, th0, dt, out):
    """Euler chain of vehicle n of run b: theta_t = theta_0 + sum dt w,
    p_t = p_0 + sum dt R(theta_i) v_i, into out[b, 0 .. T, n]."""
    out[b, 0, n, 0] = x0
    out[b, 0, n, 1] = y0
    out[b, 0, n, 2] = th0
    sx = 0.0
    sy = 0.0
    sth = 0.0
    th = th0
    for t in range(u.shape[1]):
        c, s = math.cos(th), math.sin(th)
        vx, vy = u[b, t, n, 0], u[b, t, n, 1]
        sx += dt * (c * vx - s * vy)
        sy += dt * (s * vx + c * vy)
        sth += dt * u[b, t, n, 2]
        th = th0 + sth
        out[b, t + 1, n, 0] = sx + x0
        out[b, t + 1, n, 1] = sy + y0
        out[b, t + 1, n, 2] = th


@njit(cache=True)
def _integrate_kernel(pose0, u, dt, out):
    for b in range(u.shape[0]):
        for n in range(u.shape[2]):
            integrate_vehicle(u, b, n, pose0[b, n, 0], pose0[b, n, 1], pose0[b, n, 2], dt, out)


def integrate(pose0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    r"""Euler-integrate controls ``u`` (B, T, N, 3) from ``pose0`` (B, N, 3).

    Returns poses (B, T+1, N, 3), index 0 being ``pose0``: the heading is the
    running sum :math:`\theta_t = \theta_0 + \sum_{i<t} dt\,\omega_i`, the
    position :math:`p_t = p_0 + \sum_{i<t} dt\,R(\theta_i) v_i` (eq. 8).
    """
    u = f64(u)
    pose0 = f64(pose0)
    if u.ndim != 4 or u.shape[3] != 3 or pose0.shape != (u.shape[0], u.shape[2], 3):
        raise ValueError(f"integrate: u must have shape (B, T, N, 3) and pose0 (B, N, 3), "
                         f"got {u.shape} and {pose0.shape}")
    out = np.empty((u.shape[0], u.shape[1] + 1) + u.shape[2:])
    _integrate_kernel(pose0, u, float(dt), out)
    return out


@njit(cache=True)
def _phi_entry(P, dx, dy, S, add_s, out):
    """out = Phi P Phi^T (+ S) for one 3x3 P, Phi = [[I, J d],[0, 1]] (out may be P)."""
    jx, jy = -dy, dx  # J d
    p00, p01, p10, p11 = P[0, 0], P[0, 1], P[1, 0], P[1, 1]
    c0, c1, ptt = P[0, 2], P[1, 2], P[2, 2]
    # P_pp + jd col^T + col jd^T + ptt jd jd^T ;  P_pt + ptt jd ;  P_tt
    o00 = p00 + (jx * c0 + c0 * jx + ptt * jx * jx)
    o01 = p01 + (jx * c1 + c0 * jy + ptt * jx * jy)
    o10 = p10 + (jy * c0 + c1 * jx + ptt * jy * jx)
    o11 = p11 + (jy * c1 + c1 * jy + ptt * jy * jy)
    n0 = c0 + ptt * jx
    n1 = c1 + ptt * jy
    if add_s:
        out[0, 0] = o00 + S[0, 0]
        out[0, 1] = o01 + S[0, 1]
        out[1, 0] = o10 + S[1, 0]
        out[1, 1] = o11 + S[1, 1]
        out[0, 2] = n0 + S[0, 2]
        out[1, 2] = n1 + S[1, 2]
        out[2, 0] = n0 + S[2, 0]
        out[2, 1] = n1 + S[2, 1]
        out[2, 2] = ptt + S[2, 2]
    else:
        out[0, 0] = o00
        out[0, 1] = o01
        out[1, 0] = o10
        out[1, 1] = o11
        out[0, 2] = n0
        out[1, 2] = n1
        out[2, 0] = n0
        out[2, 1] = n1
        out[2, 2] = ptt


@njit(cache=True)
def _apply_phi_kernel(P, d, S, out):
    """out_i = Phi_i P_i Phi_i^T (+ S_i) for P (M, 3, 3)."""
    add_s = S.shape[0] > 0
    for i in range(P.shape[0]):
        _phi_entry(P[i], d[i, 0], d[i, 1], S[i] if add_s else P[i], add_s, out[i])


_NO_S = np.zeros((0, 3, 3))


def apply_phi(P: np.ndarray, d: np.ndarray, S: np.ndarray | None = None) -> np.ndarray:
    r"""Return :math:`\Phi P \Phi^T` (:math:`+ S`) for per-vehicle covariances P (..., 3, 3).

    :math:`\Phi = [[I_2, J d],[0, 1]]` with :math:`J = [[0,-1],[1,0]]`: with
    ``c = P_{p\theta}`` and :math:`j = J d`, the result is
    :math:`P_{pp} + j c^T + c j^T + P_{\theta\theta} j j^T`,
    :math:`P_{p\theta} + P_{\theta\theta} j`, :math:`P_{\theta\theta}`. With ``S``
    (same shape as P) the window's process noise is added in the same pass:
    the covariance prediction :math:`P_k = \Phi(k,j) P_j \Phi(k,j)^T + S(j,k)`.
    """
    P = np.asarray(P)
    shape = P.shape
    if shape[-2:] != (3, 3):
        raise ValueError(f"P must have shape (..., 3, 3), got {shape}")
    Pm = f64(P).reshape(-1, 3, 3)
    dm = as_batch(d, shape[:-2] + (2,), name="d").reshape(-1, 2)
    Sm = _NO_S if S is None else as_batch(S, shape, name="S").reshape(-1, 3, 3)
    out = np.empty(Pm.shape)
    _apply_phi_kernel(Pm, dm, Sm, out)
    return out.reshape(shape)


@njit(cache=True, nogil=True)
def _window_sums_run(raw, b, j, k, c1, c2):
    """The window sums of run b over sub-steps j .. k-1, every vehicle (see below)."""
    for n in range(raw.shape[2]):
        sx = 0.0
        sy = 0.0
        sxx = 0.0
        sxy = 0.0
        syy = 0.0
        for i in range(j + 1, k + 1):
            x, y = raw[b, i, n, 0], raw[b, i, n, 1]
            sx += x
            sy += y
            sxx += x * x
            sxy += x * y
            syy += y * y
        c1[b, n, 0] = sx
        c1[b, n, 1] = sy
        c2[b, n, 0] = sxx
        c2[b, n, 1] = sxy
        c2[b, n, 2] = syy


@batch_kernel("b--bb", work="4 * c1.size * (k - j)")
@njit(cache=True, nogil=True)
def _window_sums_kernel(raw, j, k, c1, c2):
    """c1 = sum_{i=j}^{k-1} P_{i+1}, c2 = (xx, xy, yy) sums of P_{i+1} P_{i+1}^T."""
    for b in range(raw.shape[0]):
        _window_sums_run(raw, b, j, k, c1, c2)


@njit(cache=True)
def _aniso_run(raw, b, j, k, out):
    """The anisotropy sums of run b over sub-steps j .. k-1, every vehicle (see below)."""
    for n in range(raw.shape[2]):
        sc = 0.0
        ss = 0.0
        for i in range(j, k):
            sc += math.cos(2.0 * raw[b, i, n, 2])
            ss += math.sin(2.0 * raw[b, i, n, 2])
        out[b, n, 0] = sc
        out[b, n, 1] = ss


@njit(cache=True)
def _aniso_kernel(raw, j, k, out):
    """Sums over i = j..k-1 of cos(2 Theta_i) and sin(2 Theta_i), (B, N, 2)."""
    for b in range(raw.shape[0]):
        _aniso_run(raw, b, j, k, out)


@njit(cache=True)
def _noise_entry(c1x, c1y, c2xx, c2xy, c2yy, pkx, pky, a, c, s, n, qa, qb, qt, acs, asn, out):
    """S(j, k) of one vehicle (see :meth:`OdometryBlock.noise`) into ``out`` (3, 3);
    ``c, s`` = cos, sin of the frame rotation ``a``."""
    # X = sum (P_k - P_{i+1})(P_k - P_{i+1})^T in the raw frame
    xx = n * pkx ** 2 - 2 * pkx * c1x + c2xx
    xy = n * pkx * pky - pkx * c1y - c1x * pky + c2xy
    yy = n * pky ** 2 - 2 * pky * c1y + c2yy
    # Y = R X R^T
    cc, ss, cs = c * c, s * s, c * s
    yxx = cc * xx - 2 * cs * xy + ss * yy
    yyy = ss * xx + 2 * cs * xy + cc * yy
    yxy = cs * (xx - yy) + (cc - ss) * xy
    # J Y J^T = [[Y_yy, -Y_xy], [-Y_xy, Y_xx]]
    s00 = qt * yyy + qa * n
    s11 = qt * yxx + qa * n
    s01 = -qt * yxy
    s10 = s01
    if qb != 0.0:
        # anisotropic control noise: qb sum R(alpha + Theta_i) diag(1, -1) R^T
        c2a, s2a = math.cos(2 * a), math.sin(2 * a)
        rc = c2a * acs - s2a * asn
        rs = s2a * acs + c2a * asn
        s00 += qb * rc
        s11 -= qb * rc
        s01 += qb * rs
        s10 += qb * rs
    out[0, 0] = s00
    out[1, 1] = s11
    out[0, 1] = s01
    out[1, 0] = s10
    # S_pt = qt J R (n P_k - c1)
    vx = n * pkx - c1x
    vy = n * pky - c1y
    wx = c * vx - s * vy
    wy = s * vx + c * vy
    out[0, 2] = -qt * wy
    out[2, 0] = -qt * wy
    out[1, 2] = qt * wx
    out[2, 1] = qt * wx
    out[2, 2] = qt * n


@njit(cache=True)
def _noise_kernel(raw, c1, c2, an, heading, vehicle, j, k, qterms, out):
    """S(j, k) into ``out`` (B, M, 3, 3) for filters with ``heading`` (B, M) at j.

    M = N (every vehicle), or M = 1 with ``vehicle`` (B,): that vehicle of each run.
    ``qterms`` (1 or N, 3): (q_a, q_b, q_theta) dt^2 of every vehicle, or one row for all.
    """
    B, _, N, _ = raw.shape
    n = k - j
    one = vehicle.shape[0] > 0
    per_vehicle = qterms.shape[0] > 1
    for b in range(B):
        for m in range(heading.shape[1]):
            v = vehicle[b] if one else m
            row = v if per_vehicle else 0
            qa, qb, qt = qterms[row, 0], qterms[row, 1], qterms[row, 2]
            a = heading[b, m] - raw[b, j, v, 2]
            acs = an[b, v, 0] if qb != 0.0 else 0.0
            asn = an[b, v, 1] if qb != 0.0 else 0.0
            _noise_entry(c1[b, v, 0], c1[b, v, 1], c2[b, v, 0], c2[b, v, 1], c2[b, v, 2],
                         raw[b, k, v, 0], raw[b, k, v, 1], a, math.cos(a), math.sin(a), n,
                         qa, qb, qt, acs, asn, out[b, m])


@njit(cache=True)
def _advance_entry(raw, b, v, j, k, mx, my, mt, c, s, out, d):
    """Carry one pose (mx, my, mt) of vehicle v of run b from sub-step j to k;
    ``c, s`` = cos, sin of alpha = mt - Theta_j."""
    dpx = raw[b, k, v, 0] - raw[b, j, v, 0]
    dpy = raw[b, k, v, 1] - raw[b, j, v, 1]
    dx = c * dpx - s * dpy
    dy = s * dpx + c * dpy
    d[0] = dx
    d[1] = dy
    out[0] = mx + dx
    out[1] = my + dy
    out[2] = mt + (raw[b, k, v, 2] - raw[b, j, v, 2])


@njit(cache=True)
def _advance_kernel(raw, mean, vehicle, j, k, out, d):
    """Carry poses ``mean`` (B, M, 3) from sub-step j to k along the raw chain.

    M = N (every vehicle), or M = 1 with ``vehicle`` (B,): that vehicle of each run.
    """
    one = vehicle.shape[0] > 0
    for b in range(raw.shape[0]):
        for m in range(mean.shape[1]):
            v = vehicle[b] if one else m
            a = mean[b, m, 2] - raw[b, j, v, 2]
            _advance_entry(raw, b, v, j, k, mean[b, m, 0], mean[b, m, 1], mean[b, m, 2],
                           math.cos(a), math.sin(a), out[b, m], d[b, m])


@batch_kernel("bbbbba----tbbbt", work="64 * (1 + ncov) * mean.size // 3", probe=True)
@njit(cache=True, nogil=True)
def _window_kernel(raw, c1, c2, an, mean, vehicle, j, k, qterms, ncov, covs, out, d, S,
                   covs_out):
    """advance_mean, noise and apply_phi(P, d, S) for the first ``ncov`` P in ``covs``.

    Filters (B, M): M = N (every vehicle), or M = 1 with ``vehicle`` (B,). ``qterms``
    (1 or N, 3): (q_a, q_b, q_theta) dt^2 of every vehicle, or one row for all.
    """
    n = k - j
    one = vehicle.shape[0] > 0
    per_vehicle = qterms.shape[0] > 1
    for b in range(raw.shape[0]):
        for m in range(mean.shape[1]):
            v = vehicle[b] if one else m
            row = v if per_vehicle else 0
            qa, qb, qt = qterms[row, 0], qterms[row, 1], qterms[row, 2]
            a = mean[b, m, 2] - raw[b, j, v, 2]
            c, s = math.cos(a), math.sin(a)
            _advance_entry(raw, b, v, j, k, mean[b, m, 0], mean[b, m, 1], mean[b, m, 2], c, s,
                           out[b, m], d[b, m])
            acs = an[b, v, 0] if qb != 0.0 else 0.0
            asn = an[b, v, 1] if qb != 0.0 else 0.0
            _noise_entry(c1[b, v, 0], c1[b, v, 1], c2[b, v, 0], c2[b, v, 1], c2[b, v, 2],
                         raw[b, k, v, 0], raw[b, k, v, 1], a, c, s, n, qa, qb, qt, acs, asn,
                         S[b, m])
            for i in range(ncov):
                _phi_entry(covs[i][b, m], d[b, m, 0], d[b, m, 1], S[b, m], True,
                           covs_out[i][b, m])


@batch_kernel("bbbbbbb--tbbbt", work="64 * (1 + ncov) * mean.size // 3")
@njit(cache=True, nogil=True)
def _window_runs_kernel(raw, c1, c2, an, mean, js, ks, qterms, ncov, covs, out, d, S,
                        covs_out):
    """:func:`_window_kernel` for every vehicle with a window of its own in each run,
    sub-steps ``js[b]`` to ``ks[b]``; an empty window (ks = js) copies the state exactly
    (d = 0, S = 0)."""
    # the body of _window_kernel, inlined (a helper function taking the tuple of
    # covariances is not inlined by numba and costs 2-3x)
    N = mean.shape[1]
    per_vehicle = qterms.shape[0] > 1
    for b in range(raw.shape[0]):
        j, k = js[b], ks[b]
        n = k - j
        for m in range(N):
            if k > j:
                row = m if per_vehicle else 0
                qa, qb, qt = qterms[row, 0], qterms[row, 1], qterms[row, 2]
                a = mean[b, m, 2] - raw[b, j, m, 2]
                c, s = math.cos(a), math.sin(a)
                _advance_entry(raw, b, m, j, k, mean[b, m, 0], mean[b, m, 1], mean[b, m, 2],
                               c, s, out[b, m], d[b, m])
                acs = an[b, m, 0] if qb != 0.0 else 0.0
                asn = an[b, m, 1] if qb != 0.0 else 0.0
                _noise_entry(c1[b, m, 0], c1[b, m, 1], c2[b, m, 0], c2[b, m, 1], c2[b, m, 2],
                             raw[b, k, m, 0], raw[b, k, m, 1], a, c, s, n, qa, qb, qt, acs,
                             asn, S[b, m])
                for i in range(ncov):
                    _phi_entry(covs[i][b, m], d[b, m, 0], d[b, m, 1], S[b, m], True,
                               covs_out[i][b, m])
                continue
            for i in range(3):
                out[b, m, i] = mean[b, m, i]
                for q in range(3):
                    S[b, m, i, q] = 0.0
            d[b, m, 0] = 0.0
            d[b, m, 1] = 0.0
            for c in range(ncov):
                for i in range(3):
                    for q in range(3):
                        covs_out[c][b, m, i, q] = covs[c][b, m, i, q]


@njit(cache=True)
def _shared_window(js, ks):
    """(j, k) when every run with a non-empty window (ks > js) has the same one (or none
    has: (0, 0)), else (-1, -1)."""
    j0, k0 = -1, -1
    for b in range(js.shape[0]):
        if ks[b] > js[b]:
            if j0 < 0:
                j0, k0 = js[b], ks[b]
            elif js[b] != j0 or ks[b] != k0:
                return -1, -1
    return (0, 0) if j0 < 0 else (j0, k0)


@batch_kernel("bbbbb", work="4 * c1.size * int((ks - js).max())")
@njit(cache=True, nogil=True)
def _window_sums_runs_kernel(raw, js, ks, c1, c2):
    """:func:`_window_sums_kernel` with a window (js[b], ks[b]) of its own in each run
    (the same sums, in the same order, as the shared window gives)."""
    for b in range(raw.shape[0]):
        _window_sums_run(raw, b, js[b], ks[b], c1, c2)


@njit(cache=True)
def _aniso_runs_kernel(raw, js, ks, out):
    """:func:`_aniso_kernel` with a window (js[b], ks[b]) of its own in each run."""
    for b in range(raw.shape[0]):
        _aniso_run(raw, b, js[b], ks[b], out)


@njit(cache=True)
def _mean_traj_kernel(raw, mean, j, k, out):
    """Poses at sub-steps j+1 .. k (same operations as :func:`_advance_kernel` at k)."""
    B, _, N, _ = raw.shape
    for b in range(B):
        for v in range(N):
            a = mean[b, v, 2] - raw[b, j, v, 2]
            c, s = math.cos(a), math.sin(a)
            for t in range(k - j):
                i = j + 1 + t
                dpx = raw[b, i, v, 0] - raw[b, j, v, 0]
                dpy = raw[b, i, v, 1] - raw[b, j, v, 1]
                out[b, t, v, 0] = mean[b, v, 0] + (c * dpx - s * dpy)
                out[b, t, v, 1] = mean[b, v, 1] + (s * dpx + c * dpy)
                out[b, t, v, 2] = mean[b, v, 2] + (raw[b, i, v, 2] - raw[b, j, v, 2])


@njit(cache=True)
def _displacement_kernel(raw, frac, k, heading, vehicle, out):
    """Lever arm of ``vehicle[b]`` from fractional sub-step ``frac[b]`` to k, filter frame."""
    T = raw.shape[1] - 1
    for b in range(raw.shape[0]):
        v = vehicle[b]
        f = min(max(frac[b], 0.0), float(k))
        i0 = min(int(math.floor(f)), max(k - 1, 0))
        i1 = min(i0 + 1, T)
        w = f - i0
        px = raw[b, i0, v, 0] + w * (raw[b, i1, v, 0] - raw[b, i0, v, 0])
        py = raw[b, i0, v, 1] + w * (raw[b, i1, v, 1] - raw[b, i0, v, 1])
        dpx = raw[b, k, v, 0] - px
        dpy = raw[b, k, v, 1] - py
        a = heading[b] - raw[b, k, v, 2]
        c, s = math.cos(a), math.sin(a)
        out[b, 0] = c * dpx - s * dpy
        out[b, 1] = s * dpx + c * dpy


#: the ``vehicle`` argument of the window kernels meaning "every vehicle" (no index)
ALL_VEHICLES = np.zeros(0, np.int64)
#: (q_a, q_b, q_theta) dt^2 rows (1 or N, 3) and "any q_b != 0" of each (q, dt) seen
_QTERMS: dict = {}


def as_q(q, n_vehicles: int):
    """A filter's control-noise variances: a tuple of 3 floats (every vehicle), or a
    read-only (n_vehicles, 3) float array (vehicle v's diagonal of Q in row v).

    Raises ValueError for any other shape or for negative or non-finite entries.
    """
    if isinstance(q, np.ndarray) and q.ndim == 2 or (
            not isinstance(q, np.ndarray) and len(q) > 0
            and isinstance(q[0], (list, tuple, np.ndarray))):
        a = np.array(q, dtype=np.float64)
        if a.shape != (n_vehicles, 3):
            raise ValueError(f"q must be 3 variances or an array of shape ({n_vehicles}, 3) "
                             f"(one row per vehicle), got shape {a.shape}")
        if not (np.all(np.isfinite(a)) and np.all(a >= 0)):
            raise ValueError(f"q must be finite and non-negative, got {a.tolist()}")
        a.setflags(write=False)
        return a
    t = tuple(float(v) for v in q)
    if len(t) != 3:
        raise ValueError(f"q must be 3 variances or an array of shape ({n_vehicles}, 3) "
                         f"(one row per vehicle), got {len(t)} values")
    return t


def _window_outputs(B: int, M: int, ncov: int) -> tuple:
    """Fresh outputs of a window over (B, M) filters: means, displacements, noise and
    ``ncov`` carried covariances."""
    return (np.empty((B, M, 3)), np.empty((B, M, 2)), np.empty((B, M, 3, 3)),
            tuple([np.empty((B, M, 3, 3)) for _ in range(ncov)]))


class OdometryBlock:
    """Measured controls of one block, integrated once for every filter.

    Parameters
    ----------
    u : array (B, T, N, 3)
        Measured controls at sub-steps 0 .. T-1 (what the dead-reckoning sensor
        reports; never the truth).
    dt : float
        Time step.
    q : (3,) sequence or (N, 3) array, optional
        Default diagonal of the control-noise covariance Q (one for every vehicle, or
        vehicle v's in row v); each filter may pass its own to :meth:`noise`.
    raw : array (B, T+1, N, 3), optional
        The chain ``integrate(0, u, dt)`` when the caller already computed it
        (the World integrates the measured controls while it draws them).

    Attributes
    ----------
    raw : (B, T+1, N, 3)
        The raw chain: poses integrated from the origin with heading 0;
        ``pos`` (B, T+1, N, 2) and ``theta`` (B, T+1, N) are views of it.
    """

    def __init__(self, u: np.ndarray, dt: float, q=(0.0, 0.0, 0.0),
                 raw: np.ndarray | None = None) -> None:
        self.u = u
        self.dt = float(dt)
        self.B, self.T, self.N = u.shape[:3]
        self.q = q if type(q) is tuple and all(type(v) is float for v in q) else \
            as_q(q, self.N)
        if raw is None:
            raw = integrate(np.zeros((self.B, self.N, 3)), u, dt)
        elif raw.shape != (self.B, self.T + 1, self.N, 3) or raw.dtype != np.float64 \
                or not raw.flags.c_contiguous:
            raise ValueError(f"raw must be a C-contiguous float64 array of shape "
                             f"{(self.B, self.T + 1, self.N, 3)}, got {raw.dtype} {raw.shape}")
        self.raw = raw
        self.theta = raw[..., 2]  # (B, T+1, N)
        self.pos = raw[..., :2]  # (B, T+1, N, 2)
        self._wsums: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._asums: dict[tuple[int, int], np.ndarray] = {}

    def _window_sums(self, j: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Sums over i = j..k-1 of P_{i+1} (B, N, 2) and of P_{i+1} P_{i+1}^T as (xx, xy, yy).

        Computed on demand for the windows filters actually ask for (the same few
        per block for every estimator) and cached; cheaper than running sums.
        """
        key = (j, k)
        hit = self._wsums.get(key)
        if hit is None:
            c1 = np.empty((self.B, self.N, 2))
            c2 = np.empty((self.B, self.N, 3))
            _window_sums_kernel(self.raw, j, k, c1, c2)
            hit = self._wsums[key] = (c1, c2)
        return hit

    def _aniso_sums(self, j: int, k: int) -> np.ndarray:
        """Sums over i = j..k-1 of cos/sin(2 Theta_i) (B, N, 2): only needed when q_vx != q_vy."""
        key = (j, k)
        hit = self._asums.get(key)
        if hit is None:
            hit = self._asums[key] = np.empty((self.B, self.N, 2))
            _aniso_kernel(self.raw, j, k, hit)
        return hit

    def check_window(self, j: int, k: int) -> None:
        """``ValueError`` unless 0 <= j <= k <= T (a window of this block)."""
        if not 0 <= j <= k <= self.T:
            raise ValueError(f"window must satisfy 0 <= j <= k <= T={self.T}, got j={j}, k={k}")

    # ------------------------------------------------------------------
    def alpha(self, heading: np.ndarray, j: int) -> np.ndarray:
        """Rotation between a filter's frame and the raw chain at sub-step j."""
        return heading - self.theta[:, j]

    def advance_mean(self, mean: np.ndarray, j: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        r"""Carry poses ``mean`` (B, N, 3) at sub-step j to sub-step k.

        With :math:`\alpha = \hat\theta_j - \Theta_j` the rotation between the
        filter's frame and the raw chain, :math:`d = R(\alpha)(P_k - P_j)` and
        :math:`\hat x_k = \hat x_j + (d, \Theta_k - \Theta_j)`.
        Returns the new poses and the world-frame displacement d = p_k - p_j
        (B, N, 2), the two parameters of the window's Jacobian Phi(k, j).
        """
        self.check_window(j, k)
        mean = f64(mean)
        if mean.shape != (self.B, self.N, 3):
            raise ValueError(f"mean must have shape {(self.B, self.N, 3)}, got {mean.shape}")
        out = np.empty_like(mean)
        d = np.empty((self.B, self.N, 2))
        _advance_kernel(self.raw, mean, ALL_VEHICLES, j, k, out, d)
        return out, d

    def window(self, mean: np.ndarray, j: int, k: int, q=None,
               covs: tuple[np.ndarray, ...] = (),
               vehicle: np.ndarray | None = None) -> tuple:
        r"""One dead-reckoning window (eq. 2 applied k - j times) for every filter.

        Returns ``(mean_k, d, S, covs_k)``: :meth:`advance_mean`, :meth:`noise`
        (for the headings of ``mean`` at j) and, for each covariance
        P (B, N, 3, 3) in ``covs``, :math:`\Phi(k,j) P \Phi(k,j)^T + S(j,k)`
        (:func:`apply_phi`), computed in one pass. With ``vehicle`` (B,) only that
        vehicle of each run: ``mean`` (B, 3), ``covs`` (B, 3, 3) and results
        without the vehicle axis (:meth:`advance_one`).
        """
        if not 0 <= j <= k <= self.T:
            self.check_window(j, k)
        B = self.B
        M = self.N if vehicle is None else 1
        mean = f64(mean).reshape(B, M, 3)
        covs = tuple([f64(P).reshape(B, M, 3, 3) for P in covs])
        veh = ALL_VEHICLES if vehicle is None else self.vehicles(vehicle)
        out, d, S, new = self.window_unchecked(mean, j, k, q, covs, veh)
        if vehicle is not None:
            return out[:, 0], d[:, 0], S[:, 0], tuple([P[:, 0] for P in new])
        return out, d, S, new

    def window_unchecked(self, mean: np.ndarray, j: int, k: int, q, covs: tuple,
                         veh: np.ndarray) -> tuple:
        """:meth:`window` on validated inputs: mean (B, M, 3), covs (B, M, 3, 3) float64,
        ``veh`` (B,) vehicle indices for M = 1 or empty for M = N; 0 <= j <= k <= T."""
        B, M = mean.shape[0], mean.shape[1]
        qterms, aniso = self.q_terms(q)
        out, d, S, new = _window_outputs(B, M, len(covs))
        c1, c2 = self._window_sums(j, k)
        an = self._aniso_sums(j, k) if aniso else c1
        # (a placeholder tuple when there are no covariances: typed, never touched)
        _window_kernel(self.raw, c1, c2, an, mean, veh, j, k, qterms, len(covs), covs or (S,), out,
                       d, S, new or (S,))
        return out, d, S, new

    def window_runs(self, mean: np.ndarray, js: np.ndarray, ks: np.ndarray, q=None,
                    covs: tuple[np.ndarray, ...] = ()) -> tuple:
        r""":meth:`window` for every vehicle, with a window of its own in each run: run b
        goes from sub-step ``js[b]`` to ``ks[b]`` (``ks[b] = js[b]``: its state is copied
        unchanged, d = 0, S = 0). Run b's results are bit-identical to those of
        ``window(mean, js[b], ks[b])``. Returns ``(mean_k, d, S, covs_k)``."""
        B = self.B
        js = as_batch(js, (B,), np.int64, "js")
        ks = as_batch(ks, (B,), np.int64, "ks")
        if np.any(js < 0) or np.any(ks < js) or np.any(ks > self.T):
            raise ValueError(f"windows must satisfy 0 <= js <= ks <= T={self.T}")
        mean = f64(mean).reshape(B, self.N, 3)
        covs = tuple([f64(P).reshape(B, self.N, 3, 3) for P in covs])
        return self.window_runs_unchecked(mean, js, ks, q, covs)

    def window_runs_unchecked(self, mean: np.ndarray, js: np.ndarray, ks: np.ndarray, q,
                              covs: tuple, shared: tuple[int, int] | None = None) -> tuple:
        """:meth:`window_runs` on validated inputs (int64 js, ks (B,)); ``shared``: the
        window (j, k) every moving run has, when the caller knows it."""
        B, M = mean.shape[0], mean.shape[1]
        qterms, aniso = self.q_terms(q)
        out, d, S, new = _window_outputs(B, M, len(covs))
        j0, k0 = shared if shared is not None else _shared_window(js, ks)
        if j0 >= 0:
            # the runs that move share one window (the usual case): its cached sums
            c1, c2 = self._window_sums(j0, k0)
            an = self._aniso_sums(j0, k0) if aniso else c1
        else:
            c1 = np.empty((B, self.N, 2))
            c2 = np.empty((B, self.N, 3))
            _window_sums_runs_kernel(self.raw, js, ks, c1, c2)
            if aniso:
                an = np.empty((B, self.N, 2))
                _aniso_runs_kernel(self.raw, js, ks, an)
            else:
                an = c1
        _window_runs_kernel(self.raw, c1, c2, an, mean, js, ks, qterms, len(covs), covs or (S,),
                            out, d, S, new or (S,))
        return out, d, S, new

    def q_terms(self, q) -> tuple[np.ndarray, bool]:
        """(q_a, q_b, q_theta) dt^2 of the control-noise diagonal ``q`` (default the block's)
        as rows (1, 3) for one Q of every vehicle or (N, 3) per vehicle, and whether any
        q_b = (q_x - q_y) / 2 is non-zero (the anisotropic sums are then needed)."""
        q = self.q if q is None else q
        if isinstance(q, tuple):
            key = (q, self.dt)
        else:
            q = np.asarray(q, dtype=np.float64)
            if q.shape == (3,):
                q = tuple(float(v) for v in q)
                key = (q, self.dt)
            elif q.shape == (self.N, 3):
                key = (q.tobytes(), self.N, self.dt)
            else:
                raise ValueError(f"q must be 3 variances or an array of shape ({self.N}, 3), "
                                 f"got shape {q.shape}")
        hit = _QTERMS.get(key)
        if hit is None:
            rows = [q] if isinstance(q, tuple) else [tuple(float(v) for v in r) for r in q]
            dt2 = self.dt * self.dt
            terms = np.empty((len(rows), 3))
            for i, (qx, qy, qt) in enumerate(rows):
                terms[i] = 0.5 * (qx + qy) * dt2, 0.5 * (qx - qy) * dt2, qt * dt2
            terms.setflags(write=False)
            hit = (terms, bool(np.any(terms[:, 1] != 0.0)))
            if len(_QTERMS) < 256:
                _QTERMS[key] = hit
        return hit

    def mean_traj(self, mean: np.ndarray, j: int, k: int) -> np.ndarray:
        """Poses at sub-steps j+1 .. k from ``mean`` at j: array (B, k-j, N, 3).

        The same operations as :meth:`advance_mean` (``mean + d``): bit-identical at k.
        """
        self.check_window(j, k)
        mean = f64(mean)
        if mean.shape != (self.B, self.N, 3):
            raise ValueError(f"mean must have shape {(self.B, self.N, 3)}, got {mean.shape}")
        out = np.empty((self.B, k - j, self.N, 3))
        _mean_traj_kernel(self.raw, mean, j, k, out)
        return out

    def noise(self, heading: np.ndarray, j: int, k: int, q=None,
              vehicle: np.ndarray | None = None) -> np.ndarray:
        r"""S(j, k) (B, N, 3, 3) in the frame of a filter whose heading at j is ``heading``.

        With n = k - j, :math:`\alpha` as in :meth:`advance_mean`,
        :math:`X = \sum_{i=j}^{k-1} (P_k - P_{i+1})(P_k - P_{i+1})^T` (from the
        window sums :math:`\sum P_{i+1}`, :math:`\sum P_{i+1}P_{i+1}^T`) and
        :math:`Y = R(\alpha) X R(\alpha)^T`, for :math:`Q = diag(q_x, q_y, q_\theta)`:

        .. math::

            S_{pp} = dt^2 q_\theta\, J Y J^T + dt^2 \sum_{i=j}^{k-1} \left(q_a I_2 + q_b
                     \begin{bmatrix}\cos 2\phi_i & \sin 2\phi_i\\ \sin 2\phi_i & -\cos 2\phi_i
                     \end{bmatrix}\right),

            S_{p\theta} = dt^2 q_\theta\, J R(\alpha) (n P_k - \textstyle\sum P_{i+1}), \qquad
            S_{\theta\theta} = dt^2 q_\theta\, n,

        with :math:`q_a = (q_x+q_y)/2`, :math:`q_b = (q_x-q_y)/2` and the filter's
        heading :math:`\phi_i = \alpha + \Theta_i` at step i.

        ``q`` is the filter's assumed control-noise diagonal (default: the block's): 3
        variances for every vehicle, or an (N, 3) array, vehicle v's in row v.
        With ``vehicle`` (B,) only that vehicle of each run: ``heading`` (B,) and the
        result (B, 3, 3).
        """
        self.check_window(j, k)
        qterms, aniso = self.q_terms(q)
        B, N = self.B, self.N
        if vehicle is None:
            head = f64(heading)
            veh = ALL_VEHICLES
            if head.shape != (B, N):
                raise ValueError(f"heading must have shape {(B, N)}, got {head.shape}")
        else:
            head = f64(heading).reshape(B, 1)
            veh = self.vehicles(vehicle)
        S = np.zeros((B, head.shape[1], 3, 3))
        if k > j:
            c1, c2 = self._window_sums(j, k)
            an = self._aniso_sums(j, k) if aniso else c1
            _noise_kernel(self.raw, c1, c2, an, head, veh, j, k, qterms, S)
        return S if vehicle is None else S[:, 0]

    def vehicles(self, vehicle) -> np.ndarray:
        """``vehicle`` (an index, or (B,) indices) as checked (B,) int64 vehicle indices."""
        v = as_batch(vehicle, (self.B,), np.int64, "vehicle")
        if first_outside(v, 0, self.N - 1) >= 0:
            raise ValueError(f"vehicle indices must be in [0, {self.N - 1}], got {v}")
        return v

    def advance_one(self, pose: np.ndarray, j: int, k: int,
                    vehicle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`advance_mean` for one vehicle per run: ``pose`` (B, 3) of ``vehicle`` (B,)."""
        self.check_window(j, k)
        pose = f64(pose)
        if pose.shape != (self.B, 3):
            raise ValueError(f"pose must have shape {(self.B, 3)}, got {pose.shape}")
        out = np.empty((self.B, 1, 3))
        d = np.empty((self.B, 1, 2))
        _advance_kernel(self.raw, pose.reshape(self.B, 1, 3), self.vehicles(vehicle), j, k,
                        out, d)
        return out[:, 0], d[:, 0]

    def displacement_since(self, frac_index: np.ndarray, k: int, heading_k: np.ndarray,
                           vehicle: np.ndarray | int) -> np.ndarray:
        """World-frame displacement of ``vehicle`` from fractional sub-step to ``k``.

        ``frac_index`` (B,) may lie between sub-steps (linear interpolation of
        the raw chain). The result (B, 2) is expressed in the frame of a filter
        whose heading at ``k`` is ``heading_k`` (B,): it is the lever arm that
        carries a pose at ``k`` back to the earlier time.
        """
        self.check_window(0, k)
        B = self.B
        out = np.empty((B, 2))
        _displacement_kernel(self.raw, as_batch(frac_index, (B,), name="frac_index"), k,
                             as_batch(heading_k, (B,), name="heading_k"),
                             self.vehicles(vehicle), out)
        return out
