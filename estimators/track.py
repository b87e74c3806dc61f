"""An estimator's means over one block, kept as dead-reckoning segments (:class:`Track`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel

from .models import OdometryBlock, f64

__all__ = ["Track"]

_NO_JK = np.zeros((1, 0, 2), np.int64)
_NO_K = np.zeros(0, np.int64)
_NO_OK = np.ones((1, 0), bool)


def _stack_runs(arrays: list[np.ndarray]) -> np.ndarray:
    """``np.stack(arrays, axis=1)`` of (B, ...) arrays: (B, len(arrays), ...); for one run a
    concatenation (several times cheaper than ``np.stack``, the same array)."""
    if len(arrays[0]) == 1:
        return np.concatenate(arrays)[None]
    return np.stack(arrays, axis=1)


class Track:
    """An estimator's means over one block, kept as dead-reckoning segments.

    Between events every belief is its pose at the window start carried along
    the block's raw odometry chain, so a window is stored as (j, k, start
    poses) and posteriors at event sub-steps as marks; j and k are ints, or (B,)
    arrays for windows of their own in each run (:meth:`Estimator.advance` with
    ``runs``). ``array`` materializes
    the means at sub-steps 1 .. T (B, T, N, 3) on first use.
    :meth:`position_error` computes the eq. 7 errors against given true
    positions in one pass over the segments, without materializing the means.
    """

    __slots__ = ("odo", "segments", "marks", "mark_ok", "_array", "_jk", "_per_run")

    def __init__(self, odo: OdometryBlock):
        self.odo = odo
        self.segments: list[tuple] = []
        self.marks: dict[int, np.ndarray] = {}
        #: runs each mark applies to ((B,) bool), None: every run
        self.mark_ok: dict[int, np.ndarray | None] = {}
        self._array: np.ndarray | None = None
        self._jk: list[tuple[int, int]] = []
        self._per_run = False

    def add(self, j, k, start: np.ndarray) -> None:
        self.segments.append((j, k, start))
        if isinstance(j, np.ndarray) or isinstance(k, np.ndarray):
            self._per_run = True
        self._jk.append((j, k))

    def _bounds(self) -> np.ndarray:
        """Segment bounds (1, S, 2), or (B, S, 2) when some segment has per-run bounds."""
        if not self._per_run:
            return np.array(self._jk, np.int64)[None]
        B = self.odo.B
        out = np.empty((B, len(self._jk), 2), np.int64)
        for i, (j, k) in enumerate(self._jk):
            out[:, i, 0] = j
            out[:, i, 1] = k
        return out

    def mark(self, k: int, mean: np.ndarray, ok: np.ndarray | None = None,
             copy: bool = True) -> None:
        """The posterior means at sub-step k, in the runs ``ok`` (B,) (default: all);
        ``copy=False``: keep ``mean`` itself (an array nobody changes later)."""
        if ok is not None and ok.all():
            ok = None
        prev = self.marks.get(k)
        if ok is not None and prev is not None:  # merge with an earlier mark at k
            old_ok = self.mark_ok[k]
            mean = np.where(ok[:, None, None], mean, prev)
            ok = None if old_ok is None else ok | old_ok
            if ok is not None and ok.all():
                ok = None
        self.marks[k] = mean.copy() if copy else mean
        self.mark_ok[k] = None if ok is None else ok.copy()

    @property
    def array(self) -> np.ndarray:
        if self._array is None:
            odo = self.odo
            out = np.empty((odo.B, odo.T, odo.N, 3))
            for j, k, start in self.segments:
                if isinstance(j, np.ndarray) or isinstance(k, np.ndarray):
                    jb = np.broadcast_to(j, (odo.B,))
                    kb = np.broadcast_to(k, (odo.B,))
                    for jj, kk in set(zip(jb.tolist(), kb.tolist())):
                        if kk > jj:
                            sel = (jb == jj) & (kb == kk)
                            out[sel, jj:kk] = odo.mean_traj(start, jj, kk)[sel]
                else:
                    out[:, j:k] = odo.mean_traj(start, j, k)
            for k, m in self.marks.items():
                ok = self.mark_ok[k]
                if ok is None:
                    out[:, k - 1] = m
                else:
                    out[ok, k - 1] = m[ok]
            self._array = out
        return self._array

    def position_error(self, truth_c: np.ndarray, sum_over_time: bool = False) -> np.ndarray:
        r"""Euclidean x-y errors (B, V, T) at sub-steps 1 .. T (time innermost).

        ``truth_c`` (B, V, T) complex: true positions x + i y at sub-steps 1 .. T of the
        first V of the N vehicles (metrics only; the estimator never sees them). Inside a
        segment started
        at sub-step j from ``start``, the estimate at t is
        :math:`\hat p_t = \hat p_j + R(\alpha)(P_t - P_j)` (as :meth:`OdometryBlock.mean_traj`,
        headings never materialized); marks replace the samples at their sub-steps.
        With ``sum_over_time`` the (B, N) sums over the block instead (the eq. 7
        numerator), without the (B, N, T) array.
        """
        odo = self.odo
        B, N, T = odo.B, odo.N, odo.T
        truth_c = np.ascontiguousarray(truth_c, dtype=np.complex128)
        V = truth_c.shape[1] if truth_c.ndim == 3 else 0
        if truth_c.shape != (B, V, T) or not 1 <= V <= N:
            raise ValueError(f"truth_c must have shape {(B, N, T)} (or fewer vehicles, the "
                             f"first ones), got {truth_c.shape}")
        # segment starts and marks with the batch axis first: (B, S, N, 3), (B, K, N, 3)
        if self.segments:
            jk = self._bounds()
            starts = _stack_runs([s for _, _, s in self.segments])
        else:
            jk = _NO_JK
            starts = np.zeros((B, 0, N, 3))
        if self.marks:
            mk = np.array(list(self.marks), np.int64)
            mv = _stack_runs(list(self.marks.values()))
            oks = list(self.mark_ok.values())
            if all(o is None for o in oks):
                mok = np.ones((1, len(oks)), bool)
            else:
                mok = np.stack([np.ones(B, bool) if o is None else o for o in oks], axis=1)
        else:
            mk = _NO_K
            mv = np.zeros((B, 0, N, 3))
            mok = _NO_OK
        out = np.empty((B, V, 1 if sum_over_time else T))
        _track_error_kernel(odo.raw[:, :, :V], jk, f64(starts)[:, :, :V], mk, f64(mv)[:, :, :V],
                            mok, truth_c, bool(sum_over_time), out)
        return out[:, :, 0] if sum_over_time else out


@batch_kernel("bab-bab-b", work="8 * truth_c.size")
@njit(cache=True, nogil=True)
def _track_error_kernel(raw, jk, starts, mark_k, marks, mark_ok, truth_c, sum_over_time, out):
    """|p_true - p_hat| at sub-steps 1 .. T of each (run, vehicle); see Track.position_error.

    ``jk`` (1 or B, S, 2): the segments' bounds, shared by every run or per run;
    ``mark_ok`` (1 or B, K): the runs each mark applies to."""
    B, _, N, _ = raw.shape
    T = truth_c.shape[2]
    err = np.empty(T)
    per_run = jk.shape[0] > 1
    ok_per_run = mark_ok.shape[0] > 1
    for b in range(B):
        r = b if per_run else 0
        for v in range(N):
            for s in range(jk.shape[1]):
                j, k = jk[r, s, 0], jk[r, s, 1]
                mx, my = starts[b, s, v, 0], starts[b, s, v, 1]
                a = starts[b, s, v, 2] - raw[b, j, v, 2]
                c, sn = math.cos(a), math.sin(a)
                pjx, pjy = raw[b, j, v, 0], raw[b, j, v, 1]
                for i in range(j + 1, k + 1):
                    dpx = raw[b, i, v, 0] - pjx
                    dpy = raw[b, i, v, 1] - pjy
                    tc = truth_c[b, v, i - 1]
                    ex = tc.real - (mx + (c * dpx - sn * dpy))
                    ey = tc.imag - (my + (sn * dpx + c * dpy))
                    err[i - 1] = math.sqrt(ex * ex + ey * ey)
            for q in range(mark_k.shape[0]):
                if not mark_ok[b if ok_per_run else 0, q]:
                    continue
                i = mark_k[q]
                tc = truth_c[b, v, i - 1]
                ex = tc.real - marks[b, q, v, 0]
                ey = tc.imag - marks[b, q, v, 1]
                err[i - 1] = math.sqrt(ex * ex + ey * ey)
            if sum_over_time:
                acc = 0.0
                for i in range(T):
                    acc += err[i]
                out[b, v, 0] = acc
            else:
                for i in range(T):
                    out[b, v, i] = err[i]
