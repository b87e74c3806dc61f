"""Scheduling policies for the coopnav team: who ranges whom, who surfaces when.

* :mod:`agents.base`: the policy interface (``act(observations) -> actions``
  for belief views, PettingZoo dicts, flat and batched observations) and the surfacing
  budget shield,
* :mod:`agents.registry`: every policy by name (``make_policy``, ``register_policy``),
* :mod:`agents.schedules`: the paper's fixed schedules (Table I round robin,
  Fig. 7, Fig. 8) and periodic round-robin surfacing at a budget,
* :mod:`agents.greedy`: the greedy heuristics (``greedy``: the line-of-sight scheduler on
  v1 observations, the information-greedy one on v0),
* :mod:`agents.planner`: the look-ahead planner and the privileged reference (with the
  record of a decision in :mod:`agents.decisions`),
* :mod:`agents.budget`: the surfacing budget as users write it (seconds or a marker),
* :mod:`agents.learned`: learned schedulers, one concept per module: the training
  config declared once, the training env, PPO, behaviour cloning and DAgger
  distillation, checkpoints and checked model files, the decentralized scheduler
  (per-task configs in ``agents/train_configs/``, shipped models in
  ``agents/pretrained/``; torch is imported inside functions only),
* :mod:`agents.seeds`: the seed plan (training below ``10**9``, evaluation from it),
* :mod:`agents.evaluation`: batched evaluation (the per-episode metrics of
  :mod:`agents.results`, with 95 % confidence intervals), :mod:`agents.report`: the paired
  changes and tables,
* :mod:`agents.scores`, :mod:`agents.suite` (and :mod:`agents.suite_tables`): normalized
  scores and the task suite; :mod:`agents.bench`: the ``coopnav bench`` policy rows,
* :mod:`agents.commands`: the ``coopnav evaluate``, ``train`` and ``suite`` sub-commands.

Policies see observations only (estimator beliefs), never the truth.
"""

from __future__ import annotations

from . import learned  # registers the shipped models and model files with make_policy
from .base import Policy, PolicySpec, SurfacingEvents, shield_surfacing, spec_of
from .budget import Budget
from .evaluation import evaluate_policy
from .greedy import GeometricGreedy, InformationGreedy
from .registry import make_policy
from .results import EvalResult
from .schedules import (
    Fig7Schedule,
    Fig8Schedule,
    PeriodicSurfacing,
    RoundRobin,
    fig8_budget,
    fig8_surface_seconds,
)
from .seeds import EVAL_SEED

__all__ = ["Policy", "PolicySpec", "shield_surfacing", "spec_of", "SurfacingEvents",
           "Budget", "learned", "RoundRobin",
           "Fig7Schedule", "Fig8Schedule", "PeriodicSurfacing", "fig8_surface_seconds",
           "fig8_budget",
           "InformationGreedy", "GeometricGreedy", "evaluate_policy", "make_policy", "EvalResult",
           "EVAL_SEED"]
