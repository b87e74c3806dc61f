"""The numba kernels of :class:`~estimators.odometry.OdometryBlock`'s dead-reckoning windows
(that module's docstring gives the sums they compute)."""

from __future__ import annotations

import math

from numba import njit

from coopnav_kernels import batch_kernel

from .motion import phi_entry

__all__ = ["window_sums_kernel", "aniso_kernel", "noise_kernel", "advance_kernel", "window_kernel",
           "window_runs_kernel", "shared_window", "window_sums_runs_kernel", "aniso_runs_kernel",
           "mean_traj_kernel", "displacement_kernel", "window_sums_run", "aniso_run"]


@njit(cache=True, nogil=True)
def window_sums_run(raw, b, j, k, c1, c2):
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
def window_sums_kernel(raw, j, k, c1, c2):
    """c1 = sum_{i=j}^{k-1} P_{i+1}, c2 = (xx, xy, yy) sums of P_{i+1} P_{i+1}^T."""
    for b in range(raw.shape[0]):
        window_sums_run(raw, b, j, k, c1, c2)


@njit(cache=True)
def aniso_run(raw, b, j, k, out):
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
def aniso_kernel(raw, j, k, out):
    """Sums over i = j..k-1 of cos(2 Theta_i) and sin(2 Theta_i), (B, N, 2)."""
    for b in range(raw.shape[0]):
        aniso_run(raw, b, j, k, out)


@njit(cache=True)
def _noise_entry(c1x, c1y, c2xx, c2xy, c2yy, pkx, pky, a, c, s, n, qa, qb, qt, acs, asn, out):
    """S(j, k) of one vehicle (:meth:`~estimators.odometry.OdometryBlock.noise`) into ``out``
    (3, 3); ``c, s`` = cos, sin of the frame rotation ``a``."""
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
def noise_kernel(raw, c1, c2, an, heading, vehicle, j, k, qterms, out):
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
def advance_kernel(raw, mean, vehicle, j, k, out, d):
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
def window_kernel(raw, c1, c2, an, mean, vehicle, j, k, qterms, ncov, covs, out, d, S,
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
                # (ncov > 0: True, but typed at run time: apply_phi's specialization of
                # phi_entry, not a second one for a literal True)
                phi_entry(covs[i][b, m], d[b, m, 0], d[b, m, 1], S[b, m], ncov > 0,
                          covs_out[i][b, m])


@batch_kernel("bbbbbbb--tbbbt", work="64 * (1 + ncov) * mean.size // 3")
@njit(cache=True, nogil=True)
def window_runs_kernel(raw, c1, c2, an, mean, js, ks, qterms, ncov, covs, out, d, S,
                        covs_out):
    """:func:`window_kernel` for every vehicle with a window of its own in each run,
    sub-steps ``js[b]`` to ``ks[b]``; an empty window (ks = js) copies the state exactly
    (d = 0, S = 0)."""
    # the body of window_kernel, inlined (a helper function taking the tuple of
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
                    phi_entry(covs[i][b, m], d[b, m, 0], d[b, m, 1], S[b, m], ncov > 0,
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
def shared_window(js, ks):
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
def window_sums_runs_kernel(raw, js, ks, c1, c2):
    """:func:`window_sums_kernel` with a window (js[b], ks[b]) of its own in each run
    (the same sums, in the same order, as the shared window gives)."""
    for b in range(raw.shape[0]):
        window_sums_run(raw, b, js[b], ks[b], c1, c2)


@njit(cache=True)
def aniso_runs_kernel(raw, js, ks, out):
    """:func:`aniso_kernel` with a window (js[b], ks[b]) of its own in each run."""
    for b in range(raw.shape[0]):
        aniso_run(raw, b, js[b], ks[b], out)


@njit(cache=True)
def mean_traj_kernel(raw, mean, j, k, out):
    """Poses at sub-steps j+1 .. k (same operations as :func:`advance_kernel` at k)."""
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
def displacement_kernel(raw, frac, k, heading, vehicle, out):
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

