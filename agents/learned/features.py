"""The advice features: the greedy heuristic's proposal (and the planner's candidates) as
inputs of a learned policy.

With ``advice`` a learned policy's input is the env's observation followed by
:func:`advice_features` of the greedy heuristic for that observation. The heuristic decides
from the same observation (never the truth), so the policy still decides from observations
only; it learns when to deviate from the proposal. :func:`advice_columns` is the one map of
where each part lies (the features, their size and the decentralized actor's eligibility
column are all read from it).
"""

from __future__ import annotations

import numpy as np

from ..base import Policy

__all__ = ["advice_features", "advice_columns", "advice_size"]


def advice_features(advisor: Policy, obs: np.ndarray, candidates: bool = False) -> np.ndarray:
    """(B, 2 n + 1) the greedy heuristic's proposal for ``obs`` (B, D) as features: its range
    target one-hot over ``0..n`` (0 = silence), then its surfacing command per FAUV.

    With ``candidates`` (B, 4 n + 1): then also what the look-ahead planner chooses among,
    per FAUV: its line-of-sight gain over the largest one (:meth:`GeometricGreedy.gains`,
    0 for a FAUV in transit; the planner weighs the best ``targets`` of them), and whether
    it may start a surfacing event now (:meth:`GeometricGreedy.eligible`, from the
    observation's away flags: the threshold, the pace and the budget).

    Call once per slot and copy (the heuristic keeps per-copy state).
    """
    a = advisor.act(obs)
    n = a.shape[1] - 1
    cols = advice_columns(n, candidates)
    out = np.zeros((a.shape[0], advice_size(n, candidates)), np.float32)
    out[:, cols["target"]][np.arange(a.shape[0]), a[:, 0]] = 1.0
    out[:, cols["surface"]] = a[:, 1:]
    if candidates:
        g = advisor.gains(obs, update=False)
        g = np.where(np.isfinite(g), np.maximum(g, 0.0), 0.0)
        out[:, cols["gain"]] = g / np.maximum(g.max(axis=1, keepdims=True), 1e-12)
        cand, _ = advisor.eligible(obs, np.zeros((obs.shape[0], n), np.int64))
        out[:, cols["eligible"]] = cand
    return out


def advice_columns(n: int, candidates: bool = False) -> dict[str, slice]:
    """Where each part of :func:`advice_features` lies among them, for ``n`` FAUVs: the
    range target one-hot (``n + 1``), the surfacing commands, and with ``candidates`` the
    gains and the eligibility flags (``n`` each)."""
    cols = {"target": slice(0, n + 1), "surface": slice(n + 1, 2 * n + 1)}
    if candidates:
        cols |= {"gain": slice(2 * n + 1, 3 * n + 1), "eligible": slice(3 * n + 1, 4 * n + 1)}
    return cols


def advice_size(n: int, candidates: bool = False) -> int:
    """Number of :func:`advice_features` for ``n`` FAUVs."""
    return max(c.stop for c in advice_columns(n, candidates).values())
