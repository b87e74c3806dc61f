"""A block's consecutive GPS fixes in one compiled call.

:meth:`~estimators.base.Estimator.gps_fixes` hands a run of GPS events here when the
filter's fix is the local pose fix (plus what :meth:`~estimators.base.Estimator._gps_extras`
names) and its windows are first-order: :func:`compiled_fixes` carries each run with a fix
to the event's sub-step, makes the Joseph pose fix and records the windows and marks in the
track, with the floating-point operations of the per-event hooks in the same order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel

from .ekf import joseph_run, joseph_scratch
from .events import GpsEvent
from .models import OdometryBlock, f64, wrap1
from .track import Track
from .window_kernels import aniso_run, window_runs_kernel, window_sums_run

__all__ = ["by_run", "compiled_fixes", "gps_fixes_kernel", "gps_track_plan"]

#: the serial window kernel, called run by run inside ``gps_fixes_kernel``
_window_runs = window_runs_kernel.kernel
#: no (B, N, 2) accumulator / (B, N) flags for ``gps_fixes_kernel``
_NO_ACC = np.zeros((0, 1, 2))
_NO_FLAGS = np.zeros((0, 1), bool)


@batch_kernel("b---bbbb-tabbbb", work="200 * mask.size")
@njit(cache=True, nogil=True)
def gps_fixes_kernel(raw, qterms, index, R, mask, z, pos, states, ncov, covs, acc_d, flags,
                     fix_since, js, ks):
    """E consecutive GPS events (:meth:`~estimators.base.Estimator.gps_fixes`), run by
    run: event e at sub-step ``index[e]`` (noise ``R[e]``, or ``R[0]`` for all) carries a
    run with a fix (``mask`` (B, E, N)) from its sub-step (``pos``) there, as
    :meth:`~estimators.base.Estimator.advance` with ``runs`` does (the window kernel of
    :meth:`~estimators.models.OdometryBlock.window_runs`; the displacements added to
    ``acc_d`` when it has runs), then updates the fixed vehicles' local filters (the pose
    fix of :func:`~estimators.ekf.pose_fixes`: ``states`` means, ``covs[0]`` covariances)
    and sets ``fix_since`` and ``flags`` (when it has runs) there.

    ``states`` (B, E + 1, N, 3): the means at the start, in ``[:, 0]``; writes the means
    after event e in ``[:, e + 1]``, the windows' sub-steps in ``js``, ``ks`` (B, E) and
    carries the first ``ncov`` of ``covs`` (B, N, 3, 3) in place."""
    B, E, N = mask.shape
    aniso = False
    for r in range(qterms.shape[0]):
        if qterms[r, 1] != 0.0:
            aniso = True
    c1 = np.zeros((1, N, 2))
    c2 = np.zeros((1, N, 3))
    an = np.zeros((1, N, 2)) if aniso else c1
    d = np.empty((1, N, 2))
    S = np.empty((1, N, 3, 3))
    eye = np.eye(3)
    y = np.empty(3)
    S_fix = np.empty((3, 3))
    scratch = joseph_scratch(3, 3)
    has_acc = acc_d.shape[0] > 0
    has_flags = flags.shape[0] > 0
    P = covs[0]
    for b in range(B):
        p = pos[b]
        raw_b = raw[b:b + 1]
        covs_b = (covs[0][b:b + 1], covs[1][b:b + 1])
        for e in range(E):
            k = index[e]
            fix = False
            for v in range(N):
                fix = fix or mask[b, e, v]
            js[b, e] = p
            if not (fix and p < k):  # an empty window: the state stays as it is
                ks[b, e] = p
                for v in range(N):
                    for i in range(3):
                        states[b, e + 1, v, i] = states[b, e, v, i]
                if not fix:
                    continue
            else:
                window_sums_run(raw_b, 0, p, k, c1, c2)
                if aniso:
                    aniso_run(raw_b, 0, p, k, an)
                ks[b, e] = p = k
                _window_runs(raw_b, c1, c2, an, states[b, e:e + 1], js[b, e:e + 1],
                             ks[b, e:e + 1], qterms, ncov, covs_b, states[b, e + 1:e + 2], d, S,
                             covs_b)
                if has_acc:
                    for v in range(N):
                        acc_d[b, v, 0] = acc_d[b, v, 0] + d[0, v, 0]
                        acc_d[b, v, 1] = acc_d[b, v, 1] + d[0, v, 1]
            for v in range(N):
                if mask[b, e, v]:
                    x = states[b, e + 1, v]
                    for i in range(3):
                        y[i] = z[b, e, v, i] - x[i]
                    y[2] = wrap1(y[2])
                    joseph_run(x, P[b, v], eye, y, R[e if R.shape[0] > 1 else 0], True,
                               math.inf, x, P[b, v], S_fix, scratch)
                    fix_since[b, v] = True
                    if has_flags:
                        flags[b, v] = True


@njit(cache=True)
def gps_track_plan(js, ks, index, plan):
    """How the track records event e of ``gps_fixes_kernel`` (its windows ``js`` to
    ``ks`` (B, E)): ``plan[e]`` = 0 (no run moved), 1 (every run moved from one sub-step:
    int bounds) or 2 (per-run bounds), plus 4 when every run is at ``index[e]`` (the mark
    applies to all)."""
    B, E = js.shape
    for e in range(E):
        some, every, same, at = False, True, True, True
        for b in range(B):
            moved = ks[b, e] > js[b, e]
            some = some or moved
            every = every and moved
            same = same and js[b, e] == js[0, e]
            at = at and ks[b, e] == index[e]
        plan[e] = (0 if not some else 1 if every and same else 2) + (4 if at else 0)


def by_run(arrays: list[np.ndarray], dtype) -> np.ndarray:
    """(B, ...) arrays of E events as one C-contiguous (B, E, ...) array."""
    a = np.array(arrays, dtype)
    if a.shape[1] == 1:
        return a.reshape((1,) + a.shape[:1] + a.shape[2:])
    return np.ascontiguousarray(a.swapaxes(0, 1))


def compiled_fixes(odo: OdometryBlock, q, events: list[GpsEvent], mask: np.ndarray,
                   mean: np.ndarray, covs: list[np.ndarray], acc: np.ndarray | None,
                   flags: np.ndarray | None, fix_since: np.ndarray, pos: np.ndarray,
                   track: Track) -> tuple[np.ndarray, np.ndarray | None]:
    """The E ``events`` (sub-steps in order, inside ``odo``; ``mask`` their (B, E, N) fixes)
    from the runs' sub-steps ``pos`` (B,): the covariances ``covs`` (the local ``cov``
    first, at most one more carried by the windows), the displacement accumulator ``acc``
    (B, N, 2) and the fix ``flags`` (B, N) (None: none) and ``fix_since`` updated in place,
    the windows and marks added to ``track``. Returns the means after the last event and
    the runs' sub-steps where they are not all at it (None: they are)."""
    B, E, N = mask.shape
    index = [ev.index for ev in events]
    ks_at = np.array(index, np.int64)
    R = events[0].R
    R = f64(R).reshape(1, 3, 3) if all(ev.R is R for ev in events) else \
        np.array([ev.R for ev in events], np.float64)
    states = np.empty((B, E + 1, N, 3))
    states[:, 0] = mean
    js = np.empty((B, E), np.int64)
    ks = np.empty((B, E), np.int64)
    gps_fixes_kernel(odo.raw, odo.q_terms(q)[0], ks_at, R, mask,
                     by_run([ev.z for ev in events], np.float64), pos, states, len(covs),
                     (covs[0], covs[-1]), _NO_ACC if acc is None else acc,
                     _NO_FLAGS if flags is None else flags, fix_since, js, ks)
    # the windows and marks in the track, as the per-event hooks record them
    plan = np.empty(E, np.int64)
    gps_track_plan(js, ks, ks_at, plan)
    plan = plan.tolist()
    for e, (k, how) in enumerate(zip(index, plan)):
        if how & 3 == 1:
            track.add(int(js[0, e]), k, states[:, e])
        elif how & 3:
            track.add(js[:, e], ks[:, e], states[:, e])
        if k > 0:
            track.mark(k, states[:, e + 1], None if how & 4 else ks[:, e] == k, copy=False)
    return np.ascontiguousarray(states[:, E]), None if plan[-1] & 4 else ks[:, -1].copy()
