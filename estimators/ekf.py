r"""Batched EKF building blocks (eq. 2), readable like filterpy, vectorized over runs.

Shapes: states ``x`` (B, n), covariances ``P`` (B, n, n), measurement
Jacobians ``H`` (B, m, n), innovations ``y`` (B, m), noise ``R`` (B, m, m) or
(m, m). Every update is masked per run (``mask`` (B,) bool): masked-out runs are
left untouched, so one call serves a batch in which only some runs observe.

The covariance update uses the Joseph form

.. math::  P^+ = (I - K H) P (I - K H)^T + K R K^T,

which stays symmetric positive semi-definite under round-off (the simple form
:math:`P - K S K^T` of eq. 2 does not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel

from .models import as_batch, f64, wrap, wrap1

__all__ = ["symmetrize", "symmetrize_run", "joseph_update", "joseph_reference", "joseph_kernel",
           "range_kernel",
           "range_measurement", "chi2_threshold", "nees", "UpdateResult", "block_diag",
           "diag_blocks", "range_row", "pose_fix", "pose_fixes", "joseph_run", "joseph_scratch"]

#: 0.99 quantiles of the chi-square distribution (dof 1..6), for innovation gating.
_CHI2_99 = {1: 6.634896601021214, 2: 9.210340371976182, 3: 11.344866730144373,
            4: 13.276704135987622, 5: 15.08627246938899, 6: 16.811893829770927}


def chi2_threshold(dof: int, prob: float = 0.99) -> float:
    """Chi-square quantile used for gating (exact values cached for p = 0.99)."""
    if prob == 0.99 and dof in _CHI2_99:
        return _CHI2_99[dof]
    from scipy.stats import chi2  # optional: only for other probabilities

    return float(chi2.ppf(prob, dof))


def symmetrize(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + np.swapaxes(P, -1, -2))


@njit(cache=True, inline="always")
def symmetrize_run(P):
    """:func:`symmetrize` of one square matrix ``P`` in place, for the kernels (the same
    operations; inlined into its callers, so no kernel of its own)."""
    n = P.shape[0]
    for r in range(n):
        for c in range(r + 1, n):
            a = 0.5 * (P[r, c] + P[c, r])
            P[r, c] = a
            P[c, r] = a


@dataclass
class UpdateResult:
    """What an update did, per run (for inspection, gating statistics, NIS)."""

    applied: np.ndarray  # (B,) bool: update applied (mask and gate passed)
    nis: np.ndarray  # (B,) normalised innovation squared y^T S^-1 y
    innovation: np.ndarray  # (B, m)
    S: np.ndarray  # (B, m, m) innovation covariance


@njit(cache=True)
def _invert_small(S, out, A):
    """out = S^-1 for a small matrix: m = 1: 1 / s; m = 3: adjugate / determinant;
    otherwise Gauss-Jordan with partial pivoting (``A``: m x m workspace)."""
    m = S.shape[0]
    if m == 1:
        out[0, 0] = 1.0 / S[0, 0]
        return
    if m == 3:
        c00 = S[1, 1] * S[2, 2] - S[1, 2] * S[2, 1]
        c01 = S[0, 2] * S[2, 1] - S[0, 1] * S[2, 2]
        c02 = S[0, 1] * S[1, 2] - S[0, 2] * S[1, 1]
        det = S[0, 0] * c00 + S[1, 0] * c01 + S[2, 0] * c02
        out[0, 0] = c00 / det
        out[0, 1] = c01 / det
        out[0, 2] = c02 / det
        out[1, 0] = (S[1, 2] * S[2, 0] - S[1, 0] * S[2, 2]) / det
        out[1, 1] = (S[0, 0] * S[2, 2] - S[0, 2] * S[2, 0]) / det
        out[1, 2] = (S[0, 2] * S[1, 0] - S[0, 0] * S[1, 2]) / det
        out[2, 0] = (S[1, 0] * S[2, 1] - S[1, 1] * S[2, 0]) / det
        out[2, 1] = (S[0, 1] * S[2, 0] - S[0, 0] * S[2, 1]) / det
        out[2, 2] = (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]) / det
        return
    for r in range(m):
        for c in range(m):
            A[r, c] = S[r, c]
            out[r, c] = 1.0 if r == c else 0.0
    for c in range(m):
        p = c
        for r in range(c + 1, m):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for q in range(m):
                A[c, q], A[p, q] = A[p, q], A[c, q]
                out[c, q], out[p, q] = out[p, q], out[c, q]
        piv = A[c, c]
        for q in range(m):
            A[c, q] /= piv
            out[c, q] /= piv
        for r in range(m):
            if r != c:
                f = A[r, c]
                if f != 0.0:
                    for q in range(m):
                        A[r, q] -= f * A[c, q]
                        out[r, q] -= f * out[c, q]


@njit(cache=True)
def joseph_scratch(n, m):
    """The work arrays of :func:`joseph_run` for a state of n rows and m measurements."""
    return (np.empty((n, m)), np.empty((m, n)), np.empty((m, m)), np.empty((m, m)),
            np.empty((n, m)), np.empty((n, n)), np.empty((n, m)), np.empty((n, m)),
            np.empty((m, m)))


@njit(cache=True)
def _times(A, B, out):
    """out = A B, each entry summed along the inner axis in order."""
    for i in range(A.shape[0]):
        for c in range(B.shape[1]):
            acc = 0.0
            for r in range(A.shape[1]):
                acc += A[i, r] * B[r, c]
            out[i, c] = acc


@njit(cache=True)
def joseph_run(x, P, H, y, R, mask, gate, x_out, P_out, S_out, scratch):
    """One filter's gain, NIS, gate and Joseph update (:func:`joseph_update`): x (n,),
    P (n, n), H (m, n), y (m,) (angles already wrapped), R (m, m); writes x_out, P_out
    (either may be x, P: updated in place) and S_out (m, m); returns (applied, NIS).
    ``scratch``: :func:`joseph_scratch` (n, m)."""
    PHt, HP, S, Sinv, K, M, MHt, KR, work = scratch
    n = x.shape[0]
    m = y.shape[0]
    # S = H P H^T + R (symmetrized), K = P H^T S^-1
    _times(P, H.T, PHt)
    for r in range(m):
        for c in range(m):
            acc = 0.0
            for j in range(n):
                acc += H[r, j] * PHt[j, c]
            S[r, c] = acc + R[r, c]
    symmetrize_run(S)
    _invert_small(S, Sinv, work)
    q = 0.0
    for r in range(m):
        for c in range(m):
            q += y[r] * Sinv[r, c] * y[c]
    for r in range(m):
        for c in range(m):
            S_out[r, c] = S[r, c]
    ok = mask and math.isfinite(q) and q <= gate
    if not ok:
        for i in range(n):
            x_out[i] = x[i]
            for j in range(n):
                P_out[i, j] = P[i, j]
        return False, q
    # K = P H^T S^-1, x+ = x + K y
    _times(PHt, Sinv, K)
    for i in range(n):
        acc = 0.0
        for r in range(m):
            acc += K[i, r] * y[r]
        x_out[i] = x[i] + acc
    # Joseph form P+ = A P A^T + K R K^T with A = I - K H, applied as two rank-m
    # corrections: M = A P = P - K (H P), then M A^T = M - (M H^T) K^T
    # (loops run along rows; zero entries of H, e.g. of vehicles not ranged, are skipped;
    # every entry of P is read before P_out is written)
    for r in range(m):
        for j in range(n):
            HP[r, j] = 0.0
        for i in range(n):
            h = H[r, i]
            if h != 0.0:
                for j in range(n):
                    HP[r, j] += h * P[i, j]
    for i in range(n):
        for j in range(n):
            M[i, j] = P[i, j]
        for r in range(m):
            k = K[i, r]
            for j in range(n):
                M[i, j] -= k * HP[r, j]
    _times(M, H.T, MHt)
    _times(K, R, KR)
    for i in range(n):
        for j in range(n):
            P_out[i, j] = M[i, j]
        for r in range(m):
            a = MHt[i, r]
            for j in range(n):
                P_out[i, j] -= a * K[j, r]
        for r in range(m):
            kr = KR[i, r]
            for j in range(n):
                P_out[i, j] += kr * K[j, r]
    symmetrize_run(P_out)
    return True, q


@batch_kernel("bbabab---bbbbb", work="P.size * (x.shape[1] + y.shape[1])", probe=True)
@njit(cache=True, nogil=True)
def _joseph_kernel(x, P, H, y, R, mask, gate, angle, all_runs, x_out, P_out, applied, nis,
                   S_out):
    """Per run b: :func:`joseph_run` (:func:`joseph_update`; the same equations in numpy:
    :func:`joseph_reference`), the ``angle`` rows of ``y`` wrapped first.

    ``all_runs`` False: masked-out runs are only copied (their NIS and S are NaN)."""
    B, n = x.shape
    m = y.shape[1]
    scratch = joseph_scratch(n, m)
    for b in range(B):
        for r in range(m):
            if angle[r]:
                y[b, r] = wrap1(y[b, r])
        if not (all_runs or mask[b]):
            applied[b] = False
            nis[b] = math.nan
            for r in range(m):
                for c in range(m):
                    S_out[b, r, c] = math.nan
            for i in range(n):
                x_out[b, i] = x[b, i]
                for j in range(n):
                    P_out[b, i, j] = P[b, i, j]
            continue
        applied[b], nis[b] = joseph_run(x[b], P[b], H[b] if H.shape[0] > 1 else H[0], y[b],
                                        R[b] if R.shape[0] > 1 else R[0], mask[b], gate,
                                        x_out[b], P_out[b], S_out[b], scratch)


#: the serial Joseph kernel, for kernels that make the update inside their own loop
joseph_kernel = _joseph_kernel.kernel


def block_diag(blocks: np.ndarray) -> np.ndarray:
    """The joint covariance (B, kN, kN) with the per-vehicle ``blocks`` (B, N, k, k) on its
    diagonal and zeros elsewhere."""
    B, N, k, _ = blocks.shape
    P = np.zeros((B, k * N, k * N))
    for n in range(N):
        P[:, k * n:k * n + k, k * n:k * n + k] = blocks[:, n]
    return P


def diag_blocks(P: np.ndarray, k: int) -> np.ndarray:
    """The per-vehicle diagonal blocks (B, N, k, k) of a joint covariance ``P`` (B, kN, kN)."""
    B, N = P.shape[0], P.shape[1] // k
    idx = np.arange(N)
    return np.ascontiguousarray(np.moveaxis(P.reshape(B, N, k, N, k)[:, idx, :, idx, :], 0, 1))


def range_row(s: np.ndarray, Ha: np.ndarray, Hb: np.ndarray, n: int, k: int) -> np.ndarray:
    """The joint range Jacobian (B, 1, n) of a state with ``k`` rows per vehicle, pose first:
    ``Ha`` on the CAUV's pose, ``Hb`` on FAUV ``s``'s."""
    B = Ha.shape[0]
    H = np.zeros((B, 1, n))
    H[:, 0, :3] = Ha
    H[np.arange(B)[:, None], 0, k * s[:, None] + np.arange(3)] += Hb
    return H


def pose_fix(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, mask: np.ndarray,
             v: int, k: int) -> tuple[np.ndarray, np.ndarray, UpdateResult]:
    """A GPS pose fix ``z`` (B, 3) of vehicle v's pose rows of a joint (x, P) with ``k`` rows
    per vehicle, pose first, in the runs ``mask``: the updated (x, P, UpdateResult)."""
    B, n = x.shape
    H = np.zeros((B, 3, n))
    H[:, :, k * v:k * v + 3] = np.eye(3)
    return joseph_update(x, P, H, z - x[:, k * v:k * v + 3], R, mask=mask, angle_rows=(2,))


_ANGLE_ROWS: dict[tuple, np.ndarray] = {}
_EYE3 = np.eye(3)[None]
_HEADING = np.array([False, False, True])


def pose_fixes(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, R: np.ndarray,
               mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GPS pose fixes (H = I, the heading row wrapped) of the filters ``mask`` (M,) among M
    local filters ``mean`` (M, 3), ``cov`` (M, 3, 3), fixes ``z`` (M, 3), noise ``R`` (3, 3):
    the updated (mean, cov), the numbers of :func:`joseph_update` without its conversions
    and diagnostics (the others are copied)."""
    x, P = f64(mean), f64(cov)
    M = x.shape[0]
    x_out, P_out = np.empty((M, 3)), np.empty((M, 3, 3))
    _joseph_kernel(x, P, _EYE3, np.ascontiguousarray(z - x), f64(R).reshape(1, 3, 3),
                   np.ascontiguousarray(mask, bool), math.inf, _HEADING, False, x_out, P_out,
                   np.empty(M, bool), np.empty(M), np.empty((M, 3, 3)))
    return x_out, P_out


def joseph_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, y: np.ndarray, R: np.ndarray,
                  mask: np.ndarray | None = None, gate: float | None = None,
                  angle_rows: tuple[int, ...] = (),
                  diagnostics: bool = True) -> tuple[np.ndarray, np.ndarray, UpdateResult]:
    r"""One masked, optionally gated, Joseph-form EKF update.

    Per run: :math:`S = H P H^T + R`, :math:`K = P H^T S^{-1}`,
    NIS :math:`= y^T S^{-1} y`; where applied, :math:`x^+ = x + K y` and
    :math:`P^+ = (I - K H) P (I - K H)^T + K R K^T` (symmetrized).

    Parameters
    ----------
    x, P : (B, n), (B, n, n)
        Prior mean and covariance.
    H : (B, m, n) or (m, n)
        Measurement Jacobian at the prior (one for every run, or one per run).
    y : (B, m)
        Innovation z - h(x) (angle rows already wrapped, or listed in ``angle_rows``).
    R : (m, m) or (B, m, m)
        Measurement noise.
    mask : (B,) bool, optional
        Runs that observe; others are returned unchanged.
    gate : float, optional
        Reject the update where the NIS exceeds this chi-square threshold.
    angle_rows : tuple of int
        Innovation rows that are angles (wrapped to [-pi, pi)).
    diagnostics : bool
        False: skip the masked-out runs entirely (their ``nis`` and ``S`` in the
        result are NaN); cheaper when only a few runs observe.
    """
    x = f64(x)
    P = f64(P)
    B, n = x.shape
    y = np.array(y, dtype=np.float64, order="C", copy=True)
    m = y.shape[1]
    H = f64(H)
    if H.ndim == 2:
        H = H.reshape(1, m, n)
    R = f64(R)
    if R.ndim == 2:
        R = R.reshape(1, m, m)
    if P.shape != (B, n, n) or y.shape != (B, m) or H.shape[1:] != (m, n) \
            or R.shape[1:] != (m, m) or H.shape[0] not in (1, B) or R.shape[0] not in (1, B):
        raise ValueError(f"joseph_update: inconsistent shapes x {x.shape}, P {P.shape}, "
                         f"H {H.shape}, y {y.shape}, R {R.shape}")
    if mask is None:
        mask = np.ones(B, bool)
    elif not (type(mask) is np.ndarray and mask.dtype == np.bool_ and mask.shape == (B,)
              and mask.flags.c_contiguous):
        mask = as_batch(mask, (B,), bool, "mask")
    key = (m, tuple(angle_rows))
    angle = _ANGLE_ROWS.get(key)
    if angle is None:
        angle = np.zeros(m, bool)
        angle[list(angle_rows)] = True
        _ANGLE_ROWS[key] = angle
    x_out = np.empty((B, n))
    P_out = np.empty((B, n, n))
    applied = np.empty(B, bool)
    nis = np.empty(B)
    S = np.empty((B, m, m))
    _joseph_kernel(x, P, H, y, R, mask, math.inf if gate is None else float(gate), angle,
                   bool(diagnostics), x_out, P_out, applied, nis, S)
    return x_out, P_out, UpdateResult(applied, nis, y, S)


def joseph_reference(x, P, H, y, R, mask=None, gate=None, angle_rows=(), diagnostics=True):
    """:func:`joseph_update` in plain numpy, filterpy's way (what its kernel is tested
    against): returns x+, P+, applied, NIS, S, each per run."""
    B, n = x.shape
    m = y.shape[1]
    H = np.broadcast_to(np.reshape(H, (-1, m, n)), (B, m, n))
    R = np.broadcast_to(np.reshape(R, (-1, m, m)), (B, m, m))
    mask = np.ones(B, bool) if mask is None else np.asarray(mask, bool)
    y = np.array(y, float)
    y[:, list(angle_rows)] = wrap(y[:, list(angle_rows)])
    Ht = H.swapaxes(1, 2)
    S = H @ P @ Ht + R                                   # S = H P H' + R
    S = 0.5 * (S + S.swapaxes(1, 2))                     # (symmetrized)
    SI = np.linalg.inv(S)
    K = P @ Ht @ SI                                      # K = P H' S^-1
    nis = np.einsum("bi,bij,bj->b", y, SI, y)            # NIS = y' S^-1 y
    ok = mask & np.isfinite(nis) & (nis <= (np.inf if gate is None else gate))
    I_KH = np.eye(n) - K @ H
    x_new = x + np.einsum("bij,bj->bi", K, y)            # x = x + K y
    P_new = I_KH @ P @ I_KH.swapaxes(1, 2) + K @ R @ K.swapaxes(1, 2)  # P = (I-KH)P(I-KH)' + KRK'
    P_new = 0.5 * (P_new + P_new.swapaxes(1, 2))         # (symmetrized)
    if not diagnostics:  # runs outside the mask are not computed at all
        nis = np.where(mask, nis, np.nan)
        S = np.where(mask[:, None, None], S, np.nan)
    return (np.where(ok[:, None], x_new, x), np.where(ok[:, None, None], P_new, P), ok, nis, S)


@njit(cache=True)
def range_kernel(pa, la, pb, lb, has_la, has_lb, h, Ha, Hb):
    """:func:`range_measurement` of validated (M, 2) points and lever arms (``has_la``,
    ``has_lb``: whether ``la``, ``lb`` are given), into h (M,), Ha and Hb (M, 3)."""
    for i in range(pa.shape[0]):
        qax, qay = pa[i, 0], pa[i, 1]
        qbx, qby = pb[i, 0], pb[i, 1]
        if has_la:
            qax -= la[i, 0]
            qay -= la[i, 1]
        if has_lb:
            qbx -= lb[i, 0]
            qby -= lb[i, 1]
        dx, dy = qax - qbx, qay - qby
        hi = math.sqrt(dx * dx + dy * dy)
        hs = hi if hi > 1e-9 else 1e-9
        ux, uy = dx / hs, dy / hs
        h[i] = hi
        Ha[i, 0], Ha[i, 1] = ux, uy
        Hb[i, 0], Hb[i, 1] = -ux, -uy
        # d q / d theta = -J l  with J = [[0, -1], [1, 0]]  =>  -J l = (l_y, -l_x)
        Ha[i, 2] = ux * la[i, 1] - uy * la[i, 0] if has_la else 0.0
        Hb[i, 2] = -(ux * lb[i, 1] - uy * lb[i, 0]) if has_lb else 0.0


def range_measurement(pa: np.ndarray, tha: np.ndarray, la: np.ndarray | None,
                      pb: np.ndarray, thb: np.ndarray, lb: np.ndarray | None):
    r"""Range between two vehicles a and b, each possibly with a lever arm.

    The points ranged are :math:`q_a = p_a - \ell_a` and :math:`q_b = p_b - \ell_b`,
    where the world-frame lever arm :math:`\ell = R(\theta)\,b` carries a pose at
    the processing time back to the transmit/receive instant (propagation delay).
    :math:`h = \|q_a - q_b\|`, :math:`\partial h/\partial p_a = u^T` with
    :math:`u = (q_a - q_b)/h`, and :math:`\partial h/\partial\theta_a = u^T (-J \ell_a)`.

    Returns ``h`` (B,), ``Ha`` (B, 3) = dh/d(x_a, y_a, theta_a) and ``Hb`` (B, 3).
    With zero lever arms this is the paper's :math:`h(x) = \sqrt{(x_V-x_i)^2+(y_V-y_i)^2}`.
    """
    pa = f64(pa)
    if pa.ndim < 1 or pa.shape[-1] != 2:
        raise ValueError(f"pa must have shape (..., 2), got {pa.shape}")
    lead = pa.shape[:-1]
    pa = pa.reshape(-1, 2)
    M = pa.shape[0]
    pb = as_batch(pb, lead + (2,), name="pb").reshape(M, 2)
    za = _ZERO2 if la is None else as_batch(la, lead + (2,), name="la").reshape(M, 2)
    zb = _ZERO2 if lb is None else as_batch(lb, lead + (2,), name="lb").reshape(M, 2)
    h = np.empty(M)
    Ha = np.empty((M, 3))
    Hb = np.empty((M, 3))
    range_kernel(pa, za, pb, zb, la is not None, lb is not None, h, Ha, Hb)
    return h.reshape(lead), Ha.reshape(lead + (3,)), Hb.reshape(lead + (3,))


_ZERO2 = np.zeros((0, 2))


@njit(cache=True)
def _nees_kernel(err, P, eps, out):
    """out_i = e^T (P + eps I)^-1 e by Gaussian elimination with partial pivoting."""
    d = err.shape[1]
    A = np.empty((d, d))
    v = np.empty(d)
    for i in range(err.shape[0]):
        for r in range(d):
            v[r] = err[i, r]
            for c in range(d):
                A[r, c] = P[i, r, c] + (eps if r == c else 0.0)
        for c in range(d):
            p = c
            for r in range(c + 1, d):
                if abs(A[r, c]) > abs(A[p, c]):
                    p = r
            if p != c:
                for q in range(d):
                    A[c, q], A[p, q] = A[p, q], A[c, q]
                v[c], v[p] = v[p], v[c]
            for r in range(c + 1, d):
                f = A[r, c] / A[c, c]
                for q in range(c, d):
                    A[r, q] -= f * A[c, q]
                v[r] -= f * v[c]
        # back substitution: v <- A^-1 v, then e . v
        for r in range(d - 1, -1, -1):
            acc = v[r]
            for q in range(r + 1, d):
                acc -= A[r, q] * v[q]
            v[r] = acc / A[r, r]
        acc = 0.0
        for r in range(d):
            acc += err[i, r] * v[r]
        out[i] = acc


def nees(err: np.ndarray, P: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Normalised estimation error squared e^T P^-1 e over the last axis (P + eps I: safe)."""
    err = f64(err)
    d = err.shape[-1]
    lead = err.shape[:-1]
    P = as_batch(P, lead + (d, d), name="P")
    out = np.empty(int(np.prod(lead, dtype=np.int64)))
    _nees_kernel(err.reshape(-1, d), P.reshape(-1, d, d), float(eps), out)
    return out.reshape(lead)
