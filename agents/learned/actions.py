"""Mode or sampled actions: does a model's evaluation depend on how it turns its distribution
into actions?

A PPO policy is trained by sampling its actions. Evaluated by each component's mode, a
surfacing command the policy gives with probability 0.2 never happens, and the figure
reported is not the policy that was trained. :func:`compare_actions` evaluates one model
both ways on the same seeds and says whether the two differ by more than their paired
95 % CI; a model's ``model.json`` records which way it is meant to act
(:func:`agents.learned.artifacts.intended_actions`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopnav_env.metrics import ci95

from ..evaluation import evaluate_policy
from ..results import EvalResult
from ..seeds import EVAL_SEED
from .artifacts import intended_actions, load_policy, model_meta

__all__ = ["ActionsCheck", "compare_actions"]


@dataclass(frozen=True)
class ActionsCheck:
    """Mode against sampled evaluation of one model on the same seeds.

    Attributes
    ----------
    mode, sample : EvalResult
        The two evaluations.
    difference_m, ci95_m : float
        Mean per-episode CAUV error of ``sample`` minus ``mode`` (m) and the half-width
        of its paired 95 % CI.
    intended : str
        How the model is meant to act (its ``model.json``).
    """

    mode: EvalResult
    sample: EvalResult
    difference_m: float
    ci95_m: float
    intended: str

    @property
    def agree(self) -> bool:
        """True when the paired CI of the difference contains zero."""
        return abs(self.difference_m) <= self.ci95_m

    def message(self, where: str = "the model") -> str:
        """One line: the two CAUV errors, their difference and the verdict."""
        m, s = self.mode.mean("cauv_error_m"), self.sample.mean("cauv_error_m")
        head = (f"{where}: mode {m:.3f} m ({self.mode.mean('surfacing_seconds'):.0f} veh-s "
                f"surfacing), sample {s:.3f} m ({self.sample.mean('surfacing_seconds'):.0f} "
                f"veh-s) on {self.mode.episodes} seeds from {self.mode.seed}: sample - mode = "
                f"{self.difference_m:+.3f} ± {self.ci95_m:.3f} m")
        if self.agree:
            return head + f"; the two agree (meant for {self.intended})"
        better = "sample" if self.difference_m < 0 else "mode"
        return (head + f"; they differ by more than their CI: evaluate it with --actions "
                f"{self.intended} (what it is meant for) and say so; {better} is better here")


def compare_actions(path: str | Path, env_kwargs: dict[str, Any] | None = None,
                    episodes: int = 100, seed: int = EVAL_SEED, policy_seed: int = 0,
                    n_envs: int = 100) -> ActionsCheck:
    """Evaluate the model ``path`` with mode and with sampled actions on the same
    ``episodes`` seeds from ``seed`` (default: the evaluation seeds) in the env of
    ``env_kwargs`` (default: the model's own task).

    Raises
    ------
    ValueError
        As :func:`agents.learned.artifacts.load_policy`.
    """
    meta = model_meta(path)
    kw = dict(env_kwargs) if env_kwargs is not None else (
        {"task": meta["task"]} if meta.get("task") else dict(meta.get("env_arguments", {})))
    res = {}
    for actions in ("mode", "sample"):
        pol = load_policy(path, env=kw, actions=actions, seed=policy_seed)
        res[actions] = evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs=kw,
                                       n_envs=min(n_envs, episodes), name=actions)
    d = res["sample"].per_episode["cauv_error_m"] - res["mode"].per_episode["cauv_error_m"]
    h = ci95(d) if d.size > 1 else math.inf
    return ActionsCheck(res["mode"], res["sample"], float(np.mean(d)),
                        float(h) if math.isfinite(h) else math.inf, intended_actions(meta))
