"""The look-ahead planners' candidates, flat over the copies of a batch: the record of a
decision (:class:`PlannerDecision`) and the ragged per-copy choices over it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PlannerDecision", "first_min", "ranked_targets"]


@dataclass(frozen=True, eq=False)
class PlannerDecision:
    """The candidates of the planner's last decision and their scores (flat over copies).

    Candidate ``c`` belongs to copy ``copy[c]`` (ascending) and is a first decision:
    range ``target[c]`` and surfacing ``start[c]`` (0: no event, i: FAUV i's). ``stage[c]``
    is the comparison it was part of: 0, the range targets (no event; ``range_horizon``
    slots), 1, the (target, start) pairs of a copy that may start an event (``horizon``
    slots; with ``search="staged"`` the starts, with the targets stage 0 ranked first).
    ``horizon[c]`` is the slots simulated (0: a copy's only
    candidate, nothing to decide) and ``score[c]`` its mean cost over the samples (lower
    is better; NaN where not simulated). Per copy: ``chosen`` (B,) the index of its choice
    in the flat arrays and ``weighs_surfacing`` (B,) whether this slot was one where it
    may weigh starting an event (every ``surface_stride`` slots of its own episode).
    """

    copy: np.ndarray
    target: np.ndarray
    start: np.ndarray
    stage: np.ndarray
    horizon: np.ndarray
    score: np.ndarray
    chosen: np.ndarray
    weighs_surfacing: np.ndarray

    def final(self) -> np.ndarray:
        """(C,) bool: the candidates of the comparison each copy's choice came from."""
        return self.stage == self.stage[self.chosen][self.copy]

    def padded(self, fill: float = np.inf) -> dict[str, np.ndarray]:
        """``target``, ``start`` and ``score`` of the :meth:`final` comparisons as (B, K)
        arrays, K the largest candidate count of one; the missing entries are -1, -1 and
        ``fill``."""
        B = len(self.chosen)
        keep = self.final()
        copy = self.copy[keep]
        counts = np.bincount(copy, minlength=B)
        pos = np.arange(len(copy)) - np.repeat(np.cumsum(counts) - counts, counts)
        K = int(counts.max()) if B else 0
        out = {"target": np.full((B, K), -1, np.int64), "start": np.full((B, K), -1, np.int64),
               "score": np.full((B, K), fill)}
        for name in out:
            out[name][copy, pos] = getattr(self, name)[keep]
        return out

    def start_values(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(B, n) how much lower the best score of starting FAUV i's event is than the best
        score of starting none in the :meth:`final` comparison (positive: the start is
        better), and (B, n) whether that start was a candidate at all (else the value is
        0); ``n`` the team's FAUVs."""
        ls = self.padded(np.inf)
        sc, st = ls["score"], ls["start"]
        B = sc.shape[0]
        best = lambda m: np.where(m, sc, np.inf).min(axis=1)  # noqa: E731
        none = best(st == 0)
        value = np.zeros((B, n))
        cand = np.zeros((B, n), bool)
        for i in range(1, n + 1):
            m = st == i
            has = m.any(axis=1)
            cand[:, i - 1] = has
            value[has, i - 1] = (none - best(m))[has]
        return value, cand


def first_min(copy: np.ndarray, score: np.ndarray, B: int) -> np.ndarray:
    """(B,) index of the lowest score of each copy (``copy`` ascending, every copy present;
    ties: the first; a NaN only where it is the copy's only candidate)."""
    order = np.lexsort((np.arange(len(copy)), score, copy))
    return order[np.searchsorted(copy[order], np.arange(B))]


def ranked_targets(stage: dict[str, np.ndarray], B: int) -> np.ndarray:
    """(B, K) each copy's range targets of a comparison by score, best first (ties: the
    greedy's order; -1 pads)."""
    copy = stage["copy"]
    order = np.lexsort((np.arange(len(copy)), stage["score"], copy))
    counts = np.bincount(copy, minlength=B)
    pos = np.arange(len(copy)) - np.repeat(np.cumsum(counts) - counts, counts)
    out = np.full((B, int(counts.max()) if len(copy) else 1), -1, np.int64)
    out[copy[order], pos] = stage["target"][order]
    return out
