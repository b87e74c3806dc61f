"""``train``: a training run from start to finish (every check first, then PPO or the
distillation; the outputs are listed in :mod:`agents.learned.plan`)."""

from __future__ import annotations

from collections.abc import Mapping

from .config import TrainConfig
from .distill import train_distill
from .plan import Plan, TrainResult, prepare
from .ppo import train_ppo

__all__ = ["train", "execute"]


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True,
          origins: Mapping[str, str] | None = None) -> TrainResult:
    """Train (or resume) a scheduler (:func:`prepare` checks everything before any output
    exists); see :mod:`agents.learned.plan` for the outputs."""
    return execute(prepare(cfg, resume, origins), progress)


def execute(plan: Plan, progress: bool = True) -> TrainResult:
    """Carry out a :class:`Plan` of :func:`prepare` (a finished run: its result)."""
    if plan.finished is not None:
        return plan.finished
    if plan.cfg.method == "distill":
        return train_distill(plan, progress)
    return train_ppo(plan, progress)
