"""Decentralized schedulers: one CAUV actor and one FAUV actor shared by every FAUV.

:class:`FactorizedActorCritic` is a Stable-Baselines3 actor-critic policy over
the flat team observation whose **actor is factorized by agent**: the CAUV's
range target comes from a network that reads only the CAUV's own PettingZoo
observation (its own block and its contact table), and each FAUV's surfacing
command from one shared network (parameter sharing) that reads only that
FAUV's own observation. At execution every vehicle therefore decides from
what it has on board, exactly as in the PettingZoo env; the critic reads the
whole team observation (centralized training, decentralized execution, as in
MAPPO), and it is used in training only.

What reaches a FAUV in acoustic messages is already in its own observation:
the CAUV's reply to a range corrects the FAUV's estimate (its covariance
shrinks, ``time_since_range`` restarts). The team budget state
(``budget_remaining``) and the surfacing *grant* are the CAUV's: a FAUV's
command to surface is a wish, and the surfacing-event adapter
(:class:`agents.base.SurfacingEvents`: at most one FAUV away, the whole event
inside the budget) plays the CAUV's arbitration. In a real team the grant
travels in the CAUV's reply as one ``flags`` byte (bit i: FAUV i may start an
event), which makes the reply 19 of the 32 bytes of a Micro-Modem frame
(``estimators.base.POSE_COV_REPLY`` is 18 bytes), and the wish as one spare
bit of the flags byte the Alg2 uplink already carries. The simulation
delivers the grant every slot (an idealization: a real grant reaches a FAUV
only with a delivered reply). With ``advice_candidates`` (the distilled models)
each FAUV's actor also reads that grant combined with its own condition: whether
it may start an event now (its own position std above the greedy's threshold,
the whole event inside the budget and its pace, nobody else away;
:func:`agents.learned.features.advice_features`); the CAUV's actor still reads only its
own observation.

Training is :func:`agents.learned.run.train` with ``scheduler="decentralized"``
(same vector env, reward, warm start and checkpoints as the central
scheduler); loading and evaluation go through :func:`agents.learned.artifacts.load_policy`.
Importing this module imports torch (``import agents`` does not import it).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

__all__ = ["FactorizedActorCritic", "agent_columns"]


def agent_columns(layout: Any) -> tuple[list[int], list[list[int]]]:
    """The flat-observation columns of the CAUV's observation and of each FAUV's.

    Parameters
    ----------
    layout : coopnav_env.observation.ObservationSpec

    Returns
    -------
    cauv : list of int
    fauvs : list of n lists of int (equal lengths)
    """
    def cols(agent: str) -> list[int]:
        s = layout.agent_slice(agent)
        return list(range(s.start, s.stop))

    return cols("cauv"), [cols(f"fauv_{i}") for i in range(1, layout.n + 1)]


def mlp(d_in: int, hidden: tuple[int, ...], act: type) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(d_in, h), act()]
        d_in = h
    return nn.Sequential(*layers)


class _Extractor(nn.Module):
    """Latents: the CAUV's and each FAUV's actor features side by side; the critic's."""

    def __init__(self, dim: int, cauv: list[int], fauvs: list[list[int]],
                 hidden: tuple[int, ...], act: type) -> None:
        super().__init__()
        self.register_buffer("cauv_cols", torch.tensor(cauv, dtype=torch.long))
        self.register_buffer("fauv_cols", torch.tensor(fauvs, dtype=torch.long))
        self.cauv = mlp(len(cauv), hidden, act)
        self.fauv = mlp(len(fauvs[0]), hidden, act)
        self.critic = mlp(dim, hidden, act)
        self.n = len(fauvs)
        self.latent_dim_pi = hidden[-1] * (1 + self.n)
        self.latent_dim_vf = hidden[-1]

    def forward_actor(self, x: torch.Tensor) -> torch.Tensor:
        c = self.cauv(x[:, self.cauv_cols])
        f = self.fauv(x[:, self.fauv_cols])  # (B, n, h): one shared network
        return torch.cat([c, f.flatten(1)], dim=1)

    def forward_critic(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(x), self.forward_critic(x)


class _Head(nn.Module):
    """Logits ``[CAUV (n + 1), FAUV 1 (2), .., FAUV n (2)]`` (the MultiDiscrete order)."""

    def __init__(self, h: int, n: int) -> None:
        super().__init__()
        self.h, self.n = h, n
        self.cauv = nn.Linear(h, n + 1)
        self.fauv = nn.Linear(h, 2)  # shared by every FAUV

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        c = self.cauv(z[:, :self.h])
        f = self.fauv(z[:, self.h:].reshape(z.shape[0], self.n, self.h))
        return torch.cat([c, f.flatten(1)], dim=1)


class FactorizedActorCritic(ActorCriticPolicy):
    """SB3 policy: per-agent actors (shared FAUV actor), central critic (module doc).

    Parameters
    ----------
    cauv_cols, fauv_cols : column lists of :func:`agent_columns`
    hidden : hidden layer sizes of every network (actor and critic)
    **kwargs : the :class:`stable_baselines3.common.policies.ActorCriticPolicy` ones
    """

    def __init__(self, observation_space, action_space, lr_schedule, *,
                 cauv_cols: list[int], fauv_cols: list[list[int]],
                 hidden: tuple[int, ...] = (64, 64), **kwargs: Any) -> None:
        n = len(fauv_cols)
        want = [n + 1] + [2] * n
        if list(getattr(action_space, "nvec", [])) != want:
            raise ValueError(f"action_space must be MultiDiscrete({want}) for "
                             f"{n} FAUVs, got {action_space}")
        if not fauv_cols or len({len(c) for c in fauv_cols}) != 1:
            raise ValueError("fauv_cols must be n >= 1 column lists of one length")
        self.cauv_cols = [int(c) for c in cauv_cols]
        self.fauv_cols = [[int(c) for c in f] for f in fauv_cols]
        self.hidden = tuple(int(h) for h in hidden)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = _Extractor(self.features_dim, self.cauv_cols, self.fauv_cols,
                                        self.hidden, self.activation_fn)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.action_net = _Head(self.hidden[-1], len(self.fauv_cols))
        if self.ortho_init:
            self.action_net.apply(partial(self.init_weights, gain=0.01))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),
                                              **self.optimizer_kwargs)
