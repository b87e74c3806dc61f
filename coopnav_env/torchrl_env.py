"""A native batched TorchRL env: B copies of the team in one world, at the core's speed.

:class:`CoopNavTorchRLEnv` is a :class:`torchrl.envs.EnvBase` over
:class:`coopnav_env.vector_env.CoopNavVectorEnv`: every step is one batched
``world.step_slot`` and one ``drive_block`` for all ``B`` copies, turned into
one TensorDict without any Python loop over copies or agents (as VMAS's own
TorchRL env does). TorchRL's generic ``PettingZooWrapper`` steps one copy at a
time and converts agent by agent; this env is what BenchMARL and TorchRL
collectors should use.

TensorDict layout (``batch_size = (B,)``; ``n`` FAUVs; ``Dc``, ``Df`` the CAUV's and a
FAUV's observation sizes, ``D = Dc + n Df``):

=================================  ===============  =========================================
key                                shape            meaning
=================================  ===============  =========================================
``("cauv", "observation")``        (B, 1, Dc)       the CAUV's observation (float32)
``("cauv", "action_mask")``        (B, 1, n + 1)    bool, True = allowed (0 = silence)
``("cauv", "action")``             (B, 1)           int64 in [0, n]: range target
``("cauv", "reward")``             (B, 1, 1)        the team reward
``("fauv", "observation")``        (B, n, Df)       FAUV i's observation in row i - 1
``("fauv", "action_mask")``        (B, n, 2)        bool
``("fauv", "action")``             (B, n)           int64 in {0, 1}: stay / surface
``("fauv", "reward")``             (B, n, 1)        the team reward (the same value)
``"state"``                        (B, D)           every observation (for central critics)
``"done"``, ``"terminated"``,      (B, 1)           bool; no termination: ``truncated`` =
``"truncated"``                                     ``done`` at the mission end
=================================  ===============  =========================================

The groups follow TorchRL's MARL convention (``env.group_map`` =
``{"cauv": ["cauv"], "fauv": ["fauv_1", .., "fauv_n"]}``). The team reward is copied to
every agent, as PettingZoo's env does; count it once when reporting a team return
(``("cauv", "reward")`` is exactly the team reward). Masked actions are the env's
documented no-ops (silence, stay at depth); an action out of range raises ``ValueError``.

**No truth in the TensorDict** by default: the truth-based evaluation metrics
(``cauv_error_m``, ``team_error_m``) are added under the root key ``"truth"`` only with
``truth_metrics=True``, outside every agent group, so that a learner reading its
group's entries cannot take them as inputs.

**Seeding.** ``set_seed(s)`` (or ``seed=s`` at construction) seeds copy ``b`` with
``s + b`` at the next reset, ``set_copy_seeds([s_0, .., s_{B-1}])`` with ``s_b``: copy
``b`` then equals ``parallel_env(...)`` reset with ``seed=s_b``, for that episode and the
automatically reset ones after it (copies draw their next seeds from their own
generators). Every copy has the same episode length, so every copy is done on the same
step; a partial reset (``"_reset"`` true for some copies only) raises ``ValueError``.

Example::

    from coopnav_env.torchrl_env import CoopNavTorchRLEnv
    env = CoopNavTorchRLEnv(task="coopnav/Spread-v1", num_envs=1024, seed=0)
    td = env.rollout(180, break_when_any_done=False)   # random masked-free actions
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from estimators.validation import integer

from .vector_env import CoopNavVectorEnv

__all__ = ["CoopNavTorchRLEnv", "GROUPS"]

#: the agent groups, in the order of the flat observation
GROUPS = ("cauv", "fauv")


class CoopNavTorchRLEnv(EnvBase):
    """B copies of a coopnav task as one batched TorchRL env (see the module docstring).

    Parameters
    ----------
    task : str, optional
        A task id (``"coopnav/Spread-v1"``); None: the v0 env of ``**config``.
    num_envs : int
        Number of copies B (``batch_size = (B,)``).
    seed : int, optional
        Copy ``b`` is seeded ``seed + b`` at the first reset.
    truth_metrics : bool
        Add the truth-based evaluation metrics under ``"truth"`` (default False).
    device : str or torch.device
        Where the tensors live (the simulation runs in numpy on the CPU).
    **config
        Further arguments of :func:`coopnav_env.env.parallel_env` (``estimator``, scenario
        overrides, ...).
    """

    metadata = {"render_modes": [], "render_fps": 4}
    batch_locked = True

    def __init__(self, task: str | None = None, num_envs: int = 1, seed: int | None = None,
                 truth_metrics: bool = False, device: str | torch.device = "cpu",
                 **config: Any) -> None:
        integer("num_envs", num_envs, 1)
        if not isinstance(truth_metrics, bool):
            raise ValueError(f"truth_metrics must be True or False, got {truth_metrics!r}")
        if task is not None:
            config["task"] = task
        self.venv = CoopNavVectorEnv(num_envs=num_envs, **config)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = int(num_envs)
        self.n_fauvs = n = self.venv.n_fauvs
        self.truth_metrics = truth_metrics
        self.task = self.venv.config.task
        name = "coopnav_v0" if self.task is None else self.task.pettingzoo_id.split("/")[1]
        self.metadata = dict(self.metadata, name=name)
        self.agent_names = ["cauv"] + [f"fauv_{i}" for i in range(1, n + 1)]
        self.group_map = {"cauv": ["cauv"], "fauv": self.agent_names[1:]}
        spec = self.venv.core.spec
        self._cauv_dim = spec.agent_slice("cauv").stop
        self._fauv_dim = spec.agent_slice("fauv_1").stop - spec.agent_slice("fauv_1").start
        self._make_specs(spec.low, spec.high)
        self._pending: list[int | None] | None = None
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self, low: np.ndarray, high: np.ndarray) -> None:
        B, n, dev = self.num_envs, self.n_fauvs, self.device
        lo, hi = torch.as_tensor(low), torch.as_tensor(high)
        Dc, Df = self._cauv_dim, self._fauv_dim

        def box(a: torch.Tensor, b: torch.Tensor, shape: tuple[int, ...]) -> Bounded:
            return Bounded(a.expand(shape).clone(), b.expand(shape).clone(), shape=shape,
                           dtype=torch.float32, device=dev)

        mask = lambda k, m: Categorical(n=2, shape=(B, m, k), dtype=torch.bool, device=dev)
        self.observation_spec = Composite(
            cauv=Composite(observation=box(lo[:Dc], hi[:Dc], (B, 1, Dc)),
                           action_mask=mask(n + 1, 1), shape=(B, 1), device=dev),
            fauv=Composite(observation=box(lo[Dc:].view(n, Df), hi[Dc:].view(n, Df),
                                           (B, n, Df)),
                           action_mask=mask(2, n), shape=(B, n), device=dev),
            state=box(lo, hi, (B, lo.numel())), shape=(B,), device=dev)
        if self.truth_metrics:
            self.observation_spec["truth"] = Composite(
                cauv_error_m=Unbounded(shape=(B, 1), dtype=torch.float32, device=dev),
                team_error_m=Unbounded(shape=(B, 1), dtype=torch.float32, device=dev),
                shape=(B,), device=dev)
        self.action_spec = Composite(
            cauv=Composite(action=Categorical(n + 1, shape=(B, 1), dtype=torch.int64,
                                              device=dev), shape=(B, 1), device=dev),
            fauv=Composite(action=Categorical(2, shape=(B, n), dtype=torch.int64, device=dev),
                           shape=(B, n), device=dev), shape=(B,), device=dev)
        self.reward_spec = Composite(
            cauv=Composite(reward=Unbounded(shape=(B, 1, 1), device=dev), shape=(B, 1),
                           device=dev),
            fauv=Composite(reward=Unbounded(shape=(B, n, 1), device=dev), shape=(B, n),
                           device=dev), shape=(B,), device=dev)
        flag = lambda: Categorical(n=2, shape=(B, 1), dtype=torch.bool, device=dev)
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(),
                                   shape=(B,), device=dev)

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """Copy ``b`` is seeded ``seed + b`` at the next reset (None: drawn)."""
        if seed is None:
            self._pending = None
            return
        s = integer("seed", seed, 0)
        self._pending = [s + b for b in range(self.num_envs)]

    def set_copy_seeds(self, seeds: Sequence[int]) -> None:
        """Seed copy ``b`` with ``seeds[b]`` at the next reset (copy b then equals a single
        env reset with ``seed=seeds[b]``)."""
        if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence) or \
                len(seeds) != self.num_envs:
            raise ValueError(f"seeds must be a list of {self.num_envs} non-negative integers, "
                             f"got {seeds!r}")
        self._pending = [integer(f"seeds[{b}]", s, 0) for b, s in enumerate(seeds)]

    # ------------------------------------------------------------------ API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            r = tensordict.get("_reset")
            if r.any() and not r.all():
                raise ValueError("every copy of CoopNavTorchRLEnv shares one mission clock: "
                                 "'_reset' must be true for all copies or none")
            if not r.any() and self.venv.core.world is not None:
                return self._output(False, reward=False)
        seeds, self._pending = self._pending, None
        self.venv.reset(seed=seeds)
        return self._output(False, reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = self.n_fauvs
        target = tensordict.get(("cauv", "action")).reshape(self.num_envs)
        surface = tensordict.get(("fauv", "action")).reshape(self.num_envs, n)
        if target.dtype.is_floating_point or surface.dtype.is_floating_point:
            raise ValueError(f"actions must be integers: cauv in 0..{n} (0 = silence, "
                             f"i = range fauv_i), fauv 0 or 1, got {target.dtype}")
        t = target.cpu().numpy().astype(np.int64, copy=False)
        s = surface.cpu().numpy()
        if ((t < 0) | (t > n)).any():
            raise ValueError(f"('cauv', 'action') must be in 0..{n} (0 = silence, i = range "
                             f"fauv_i), got {t[(t < 0) | (t > n)][0]}")
        if ((s < 0) | (s > 1)).any():
            raise ValueError(f"('fauv', 'action') must be 0 (stay at depth) or 1 (surface), "
                             f"got {s[(s < 0) | (s > 1)][0]}")
        core = self.venv.core
        core.step(t, s == 1)
        return self._output(core.truncated, reward=True)

    def _output(self, done: bool, reward: bool) -> TensorDict:
        core = self.venv.core
        B, n, dev = self.num_envs, self.n_fauvs, self.device
        obs = torch.from_numpy(core.obs)
        Dc = self._cauv_dim
        cauv = {"observation": obs[:, None, :Dc],
                "action_mask": torch.from_numpy(core.cauv_mask.view(np.bool_))[:, None]}
        fauv = {"observation": obs[:, Dc:].reshape(B, n, self._fauv_dim),
                "action_mask": torch.from_numpy(core.fauv_mask.view(np.bool_))}
        if reward:
            r = torch.from_numpy(core.reward.astype(np.float32)).view(B, 1, 1)
            cauv["reward"] = r
            fauv["reward"] = r.expand(B, n, 1).clone()
        flag = torch.full((B, 1), bool(done))
        src: dict[str, Any] = {"cauv": TensorDict(cauv, batch_size=(B, 1)),
                               "fauv": TensorDict(fauv, batch_size=(B, n)),
                               "state": obs, "done": flag, "terminated": torch.zeros_like(flag),
                               "truncated": flag.clone()}
        if self.truth_metrics:
            err = core.err
            src["truth"] = TensorDict(
                {"cauv_error_m": torch.from_numpy(err[:, :1].astype(np.float32)),
                 "team_error_m": torch.from_numpy(err.mean(axis=1, keepdims=True)
                                                  .astype(np.float32))}, batch_size=(B,))
        td = TensorDict(src, batch_size=(B,))
        return td if dev == torch.device("cpu") else td.to(dev)

    # ------------------------------------------------------------------ helpers
    def action_masks(self) -> dict[str, torch.Tensor]:
        """The current masks of every group: ``{"cauv": (B, 1, n + 1), "fauv": (B, n, 2)}``."""
        core = self.venv.core
        return {"cauv": torch.from_numpy(core.cauv_mask.astype(bool))[:, None],
                "fauv": torch.from_numpy(core.fauv_mask.astype(bool))}

    def __repr__(self) -> str:
        return f"CoopNavTorchRLEnv({self.metadata['name']}, num_envs={self.num_envs})"

    def close(self, *args: Any, **kwargs: Any) -> None:
        self.venv.close()
        super().close(*args, **kwargs)
