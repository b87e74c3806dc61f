"""The network of a learned scheduler: a fresh SB3 PPO model of the config's scheduler.

The central scheduler is an SB3 ``MlpPolicy``; the decentralized one
:class:`agents.learned.decentralized.FactorizedActorCritic`. The action head's bias gives a
prior of rare surfacing and rare silence (:func:`apply_action_prior`). Shared by PPO
(:mod:`agents.learned.ppo`) and the distillation (:mod:`agents.learned.distill`).
"""

from __future__ import annotations

import math
from typing import Any

from .config import TrainConfig
from .env import TrainingVectorEnv
from .features import advice_columns

__all__ = ["apply_action_prior", "new_model", "finite_weights"]


def apply_action_prior(model: Any, n: int, surface_prior: float, silence_prior: float) -> None:
    """Set the action head's bias so that the initial policy surfaces each FAUV with
    probability ``surface_prior`` per slot, keeps the CAUV silent with probability
    ``silence_prior`` and ranges the FAUVs uniformly otherwise (the head's weights
    start near zero, SB3's orthogonal init with gain 0.01)."""
    import torch

    logit = lambda p: math.log(p / (1.0 - p))  # noqa: E731
    bias = torch.zeros(n + 1 + 2 * n)
    bias[0] = math.log(silence_prior * n / (1.0 - silence_prior))
    for i in range(n):
        bias[n + 1 + 2 * i + 1] = logit(surface_prior)
    head = model.policy.action_net
    with torch.no_grad():
        if hasattr(head, "fauv"):  # the decentralized actor: a CAUV and a shared FAUV head
            head.cauv.bias.copy_(bias[:n + 1])
            head.fauv.bias.copy_(bias[n + 1:n + 3])
        else:
            head.bias.copy_(bias)


def new_model(cfg: TrainConfig, sb3env: Any, venv: TrainingVectorEnv) -> Any:
    """A fresh PPO model of ``cfg``'s scheduler (central MLP or factorized actor)."""
    from stable_baselines3 import PPO

    if cfg.scheduler == "decentralized":
        from .decentralized import FactorizedActorCritic, agent_columns

        cauv_cols, fauv_cols = agent_columns(venv.policy_spec.layout)
        if venv.advice_candidates:
            # FAUV i's actor also reads whether it may start an event now: its own std over
            # the threshold and the CAUV's grant (budget, pace, nobody else away), the
            # grant bit of the CAUV's reply (agents.learned.decentralized); the CAUV's actor
            # reads its own observation only (the greedy's gains use the FAUVs' own
            # covariances)
            first = venv.policy_spec.obs_dim + \
                advice_columns(venv.n_fauvs, True)["eligible"].start
            fauv_cols = [cols + [first + i] for i, cols in enumerate(fauv_cols)]
        policy_cls: Any = FactorizedActorCritic
        policy_kwargs = {"cauv_cols": cauv_cols, "fauv_cols": fauv_cols,
                         "hidden": list(cfg.net_arch)}
    else:
        policy_cls, policy_kwargs = "MlpPolicy", {"net_arch": list(cfg.net_arch)}
    model = PPO(policy_cls, sb3env, n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                gae_lambda=cfg.gae_lambda, ent_coef=cfg.ent_coef,
                clip_range=cfg.clip_range, device="cpu", seed=None, verbose=0,
                policy_kwargs=policy_kwargs)
    model.action_space.seed(cfg.seed)
    apply_action_prior(model, venv.n_fauvs, cfg.surface_prior, cfg.silence_prior)
    return model


def finite_weights(model: Any) -> bool:
    """Whether every parameter of ``model``'s network is finite (False: training diverged)."""
    import torch

    return all(bool(torch.isfinite(p).all()) for p in model.policy.parameters())
