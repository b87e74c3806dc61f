"""The seed plan: which episode seeds train, which evaluate, and the check that keeps them apart.

* Training (:mod:`agents.learned`) uses training seeds ``s`` in ``[0, MAX_TRAIN_SEED]``;
  training seed ``s`` plays episode seeds ``[s * SEED_STRIDE, (s + 1) * SEED_STRIDE)``,
  so every training episode's seed lies below ``TRAIN_SEED_LIMIT = 10**9``. Tuning on
  training episodes (the teacher search, the benchmarks' diagnostics) stays below it too.
* Evaluation starts at ``EVAL_SEED = 10**9`` by default.
* :func:`check_disjoint`: evaluating a policy on seeds that overlap its recorded training
  seeds (:func:`training_seed_range` of a model's ``model.json``) is refused;
  :func:`agents.evaluation.evaluate_policy` applies it to every policy
  (:meth:`agents.base.Policy.training_seeds`), the CLI before any work.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["EVAL_SEED", "TRAIN_SEED_LIMIT", "SEED_STRIDE", "MAX_TRAIN_SEED",
           "training_seed_range", "check_disjoint"]

#: first evaluation seed by default; training seeds stay below TRAIN_SEED_LIMIT
EVAL_SEED = 10**9
TRAIN_SEED_LIMIT = 10**9
#: episode seeds per training seed; training seeds stay in [0, MAX_TRAIN_SEED]
SEED_STRIDE = 10**7
MAX_TRAIN_SEED = 99
assert (MAX_TRAIN_SEED + 1) * SEED_STRIDE <= TRAIN_SEED_LIMIT <= EVAL_SEED


def training_seed_range(meta: Mapping[str, Any]) -> tuple[int, int] | None:
    """[lo, hi) of the episode seeds a model may have trained on, from its ``model.json``
    (its ``training_seed_range``, else its training ``seed``'s stride; None if unknown)."""
    r = meta.get("training_seed_range")
    if r is None and "seed" in meta:
        lo = int(meta["seed"]) * SEED_STRIDE
        return lo, lo + SEED_STRIDE
    return (int(r[0]), int(r[1])) if r is not None else None


def check_disjoint(trained: tuple[int, int] | None, seed: int, episodes: int,
                   what: str | None = None) -> None:
    """``ValueError`` when the episode seeds ``seed .. seed + episodes - 1`` overlap the
    training seeds ``trained`` ([lo, hi); None: nothing to check).

    ``what``: how to name the seeds in the message (default ``seeds A .. B``; the CLI says
    ``--seed S with --episodes E``).
    """
    if trained is None:
        return
    lo, hi = trained
    if seed < hi and lo < seed + episodes:
        what = what or f"seeds {seed} .. {seed + episodes - 1}"
        raise ValueError(f"{what} overlaps the model's training seeds [{lo}, {hi}); use "
                         f"seeds >= 10**9 (EVAL_SEED)")
