"""Shared pieces of the MARL examples: a TorchRL policy as a coopnav ``Policy`` and its
evaluation on held-out seeds beside greedy (paired on the same seeds)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from agents.base import Policy
from agents.evaluation import EVAL_SEED, EvalResult, evaluate_policy, make_policy, paired_change

__all__ = ["TorchRLPolicy", "evaluate_module", "greedy_result", "episode_json", "paired"]


class TorchRLPolicy(Policy):
    """A TorchRL/BenchMARL policy module over the groups ``cauv`` and ``fauv`` (the layout of
    :mod:`coopnav_env.torchrl_env`), acting on the flat (B, D) observations of the vector env.

    The masks are rebuilt from the observation (a FAUV in transit cannot be ranged; no
    surfacing once the budget is spent), as the env computes them.
    """

    name = "torchrl"

    def __init__(self, env: Any, module: Any, deterministic: bool = True) -> None:
        super().__init__(env)
        self.module = module
        self.deterministic = deterministic

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        lay = self.layout
        B, n = obs.shape[0], self.spec.n_fauvs
        cslice, f1 = lay.agent_slice("cauv"), lay.agent_slice("fauv_1")
        Df = f1.stop - f1.start
        cmask = np.ones((B, 1, n + 1), bool)
        cmask[:, 0, 1:] = ~lay.in_transit(obs)
        fmask = np.ones((B, n, 2), bool)
        fmask[:, :, 1] = (lay.budget_fraction(obs) > 0)[:, None]
        o = torch.from_numpy(np.ascontiguousarray(obs, np.float32))
        td = TensorDict({
            "cauv": TensorDict({"observation": o[:, None, cslice],
                                "action_mask": torch.from_numpy(cmask)}, batch_size=(B, 1)),
            "fauv": TensorDict({"observation": o[:, f1.start:].reshape(B, n, Df),
                                "action_mask": torch.from_numpy(fmask)}, batch_size=(B, n)),
            "state": o}, batch_size=(B,))
        kind = ExplorationType.DETERMINISTIC if self.deterministic else ExplorationType.RANDOM
        with torch.no_grad(), set_exploration_type(kind):
            td = self.module(td)
        a = np.zeros((B, 1 + n), np.int64)
        a[:, 0] = td.get(("cauv", "action")).reshape(B).numpy()
        a[:, 1:] = td.get(("fauv", "action")).reshape(B, n).numpy()
        return a


def evaluate_module(module: Any, task: str, episodes: int = 100, seed: int = EVAL_SEED,
                    name: str = "marl") -> EvalResult:
    """The module on ``episodes`` seeds from ``seed`` (deterministic actions)."""
    pol = TorchRLPolicy({"task": task}, module)
    return evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs={"task": task},
                           n_envs=min(episodes, 100), name=name)


def greedy_result(task: str, episodes: int = 100, seed: int = EVAL_SEED) -> EvalResult:
    """Greedy (the ladder's heuristic rung) on the same seeds."""
    pol = make_policy("greedy", {"task": task}, seed=0)
    return evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs={"task": task},
                           n_envs=min(episodes, 100), name="greedy")


def episode_json(r: EvalResult) -> dict[str, Any]:
    """Summary plus every per-episode metric (lists), seeds included, for pairing."""
    out = r.summary()
    out["per_episode"] = {k: np.asarray(v).tolist() for k, v in r.per_episode.items()}
    out["episode_seeds"] = [r.seed + j for j in range(r.episodes)]
    return out


def paired(r: EvalResult, base: EvalResult) -> dict[str, float]:
    """CAUV error change of ``r`` against ``base`` in % (paired over seeds), with its CI."""
    pct, ci = paired_change(r, base)
    return {"pct": pct, "ci95_pct": ci}


class TimeBudget:
    """A BenchMARL callback that ends training once ``seconds`` of wall time are spent:
    when an iteration's evaluation ends past the budget, or would end past it at the
    pace of the last one, the next collection raises :class:`BudgetSpent`. Defined here, in
    an importable module, because BenchMARL pickles its callbacks with the experiment."""

    def __init__(self, seconds: float) -> None:
        self.experiment = None  # set by BenchMARL
        self.seconds = float(seconds)
        self.t0 = time.perf_counter()
        self.last = self.t0
        self.spent = False

    def on_setup(self) -> None:
        self.t0 = self.last = time.perf_counter()

    def __getstate__(self) -> dict:  # pickled with the experiment: not the experiment itself
        return {k: v for k, v in vars(self).items() if k != "experiment"}

    def on_evaluation_end(self, rollouts) -> None:
        now = time.perf_counter()
        pace = now - self.last
        self.last = now
        self.spent = now - self.t0 + pace > self.seconds

    def on_batch_collected(self, batch) -> None:
        if self.spent:
            raise BudgetSpent

    # BenchMARL's other hooks (its Callback's interface; this module does not import it)
    def on_load_state_dict(self, state_dict) -> None:
        pass

    def on_train_step(self, batch, group):
        return None

    def on_train_end(self, training_td, group) -> None:
        pass

    def on_state_dict(self, state_dict) -> None:
        pass


class BudgetSpent(Exception):
    """Raised by :class:`TimeBudget` to end the collection loop."""
