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
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

import coopnav_kernels  # noqa: F401 - sets numba's cache folder before any kernel here

__all__ = ["rot", "wrap", "wrap1", "integrate", "integrate_vehicle", "apply_phi", "phi_entry",
           "f64", "vehicle_rows", "as_batch", "first_outside"]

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


def vehicle_rows(a: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``a[b, s[b]]`` for every run b of ``a`` (B, N, ...) and vehicles ``s`` (B,) int: a copy,
    as that fancy index gives, read without one for a single run (the PettingZoo env)."""
    if s.shape == (1,) and len(a) == 1:
        return a[:, s.item()].copy()
    return a[np.arange(len(s)), s]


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
def phi_entry(P, dx, dy, S, add_s, out):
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
    out[0, 0] = o00
    out[0, 1] = o01
    out[1, 0] = o10
    out[1, 1] = o11
    out[0, 2] = n0
    out[1, 2] = n1
    out[2, 0] = n0
    out[2, 1] = n1
    out[2, 2] = ptt
    if add_s:  # S is never out, whose entries are all read above
        for r in range(3):
            for c in range(3):
                out[r, c] += S[r, c]


@njit(cache=True)
def _apply_phi_kernel(P, d, S, out):
    """out_i = Phi_i P_i Phi_i^T (+ S_i) for P (M, 3, 3)."""
    add_s = S.shape[0] > 0
    for i in range(P.shape[0]):
        phi_entry(P[i], d[i, 0], d[i, 1], S[i] if add_s else P[i], add_s, out[i])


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
