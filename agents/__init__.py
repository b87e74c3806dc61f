"""Scheduling policies for the coopnav team: who ranges whom, who surfaces when.

* :mod:`agents.base`: the policy interface (``act(observations) -> actions``
  for PettingZoo dicts, flat and batched observations) and the surfacing
  budget shield,
* :mod:`agents.schedules`: the paper's fixed schedules (Table I round robin,
  Fig. 7, Fig. 8) and periodic round-robin surfacing at a budget,
* :mod:`agents.heuristic`: the information-greedy scheduler,
* :mod:`agents.budget`: the surfacing budget as users write it (seconds or a marker),
* :mod:`agents.learned`: learned schedulers, one concept per module: the training
  config declared once, the training env, PPO, behaviour cloning and DAgger
  distillation, checkpoints and checked model files, the decentralized scheduler
  (per-task configs in ``agents/train_configs/``, shipped models in
  ``agents/pretrained/``; torch is imported inside functions only),
* :mod:`agents.evaluation`: the policy registry and batched evaluation with 95 %
  confidence intervals,
* :mod:`agents.commands`: the ``coopnav evaluate`` and ``coopnav train`` sub-commands.

Policies see observations only (estimator beliefs), never the truth.
"""

from __future__ import annotations

from . import learned  # registers the shipped models and model files with make_policy
from .base import Policy, PolicySpec, SurfacingEvents, shield_surfacing, spec_of
from .budget import Budget
from .evaluation import EVAL_SEED, EvalResult, evaluate_policy, make_policy
from .heuristic import InformationGreedy
from .schedules import (
    Fig7Schedule,
    Fig8Schedule,
    PeriodicSurfacing,
    RoundRobin,
    fig8_budget,
    fig8_surface_seconds,
)

__all__ = ["Policy", "PolicySpec", "shield_surfacing", "spec_of", "SurfacingEvents",
           "Budget", "learned", "RoundRobin",
           "Fig7Schedule", "Fig8Schedule", "PeriodicSurfacing", "fig8_surface_seconds",
           "fig8_budget",
           "InformationGreedy", "evaluate_policy", "make_policy", "EvalResult", "EVAL_SEED"]
