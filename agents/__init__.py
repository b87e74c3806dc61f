"""Scheduling policies for the coopnav team: who ranges whom, who surfaces when.

* :mod:`agents.base`: the policy interface (``act(observations) -> actions``
  for PettingZoo dicts, flat and batched observations) and the surfacing
  budget shield,
* :mod:`agents.schedules`: the paper's fixed schedules (Table I round robin,
  Fig. 7, Fig. 8) and periodic round-robin surfacing at a budget,
* :mod:`agents.heuristic`: the information-greedy scheduler,
* :mod:`agents.training`: SB3 PPO training (checkpoints, resume; per-task configs in
  ``agents/train_configs/``, shipped models in ``agents/pretrained/``) and loading
  a trained model as a policy (torch is imported only there, inside functions),
* :mod:`agents.decentralized`: the decentralized scheduler (a CAUV actor and one FAUV
  actor shared by every FAUV, each reading only its own observation),
* :mod:`agents.evaluation`: the policy registry and batched evaluation with 95 %
  confidence intervals,
* :mod:`agents.commands`: the ``coopnav evaluate`` and ``coopnav train`` sub-commands.

Policies see observations only (estimator beliefs), never the truth.
"""

from __future__ import annotations

from .base import Policy, PolicySpec, SurfacingEvents, shield_surfacing, spec_of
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
           "RoundRobin",
           "Fig7Schedule", "Fig8Schedule", "PeriodicSurfacing", "fig8_surface_seconds",
           "fig8_budget",
           "InformationGreedy", "evaluate_policy", "make_policy", "EvalResult", "EVAL_SEED"]
