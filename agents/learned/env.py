"""The training env: the batched vector env under four wrappers, one job each.

:class:`TrainingVectorEnv` is :class:`coopnav_env.vector_env.CoopNavVectorEnv` (one
batched world, no Python loop over copies) under these Gymnasium vector wrappers, bottom up:

* :class:`TrainingSeeds` draws every episode's seed from the run's **training seed
  range**: episode batch ``e`` (all copies reset together) of training seed ``s`` uses
  seeds ``s * 10**7 + e * B + b`` (b = copy), inside ``[s * 10**7, (s + 1) * 10**7)``;
  ``s`` is limited to ``[0, 99]``, so training never uses a seed ``>= 10**9``
  (:data:`agents.seeds.TRAIN_SEED_LIMIT`), and evaluation starts at ``10**9``;
* :class:`DifferenceReward` (optional) pays ``r - r_reference`` against a fixed schedule
  played on the same seeds (same sensor noise: the world's random streams do not depend
  on the actions, so most of the truth-based reward's noise cancels; the optimum is
  unchanged; the shadow copy doubles the simulation cost);
* :class:`SurfacingActions` turns the surfacing commands into whole surfacing events and
  applies the budget shield, exactly as the loaded model does at evaluation
  (:class:`agents.learned.pipeline.ActionPipeline`), so that a learned policy cannot spend
  more time away from depth than its budget;
* :class:`AdviceObservations` (optional) appends the greedy heuristic's proposal to the
  observations (:func:`agents.learned.features.advice_features`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorWrapper
from gymnasium.vector.utils import batch_space

from coopnav_env.vector_env import CoopNavVectorEnv
from coopnav_env.wrappers import check_flat_actions
from estimators.validation import integer

from ..base import spec_of
from .config import MAX_TRAIN_SEED, SEED_STRIDE
from .pipeline import ActionPipeline, delegate

__all__ = ["TrainingVectorEnv", "TrainingSeeds", "DifferenceReward", "SurfacingActions",
           "AdviceObservations"]

_FINAL = ("final_obs", "_final_obs", "final_info", "_final_info")


class TrainingSeeds(VectorWrapper):
    """Episode seeds from the training range of ``train_seed`` (module docstring).

    ``reset()`` and the automatic resets take the next episode batch of the range
    (``episode_batches`` counts them; checkpoints save it); ``reset(seed=...)`` with an
    integer or a list of integers seeds the copies as the vector env does (for tests and
    diagnostics). ``last_seeds``: the seeds of the episodes running now.
    """

    def __init__(self, env: CoopNavVectorEnv, train_seed: int = 0) -> None:
        super().__init__(env)
        self.train_seed = integer("train_seed", train_seed, 0, MAX_TRAIN_SEED)
        self.episode_batches = 0
        self.last_seeds: list[int] = []

    def seed_range(self) -> tuple[int, int]:
        """[lo, hi) of the seeds this env may use."""
        lo = self.train_seed * SEED_STRIDE
        return lo, lo + SEED_STRIDE

    def next_seeds(self) -> list[int]:
        """The next episode batch's seeds (the counter moves on)."""
        B = self.num_envs
        lo, hi = self.seed_range()
        base = lo + self.episode_batches * B
        if base + B > hi:
            raise RuntimeError(f"training seed range [{lo}, {hi}) exhausted after "
                               f"{self.episode_batches} episode batches")
        self.episode_batches += 1
        return [base + b for b in range(B)]

    def _explicit(self, seed: Any) -> list[int]:
        B = self.num_envs
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + b for b in range(B)]
        if isinstance(seed, Sequence) and not isinstance(seed, str) and len(seed) == B and all(
                isinstance(s, (int, np.integer)) and not isinstance(s, bool) for s in seed):
            return [int(s) for s in seed]
        raise ValueError(f"seed must be None (the next training episodes), a non-negative "
                         f"integer or a list of {B} of them, got {seed!r}")

    def reset(self, *, seed: Any = None, options: dict | None = None):
        if seed is None:
            seeds: Any = self.next_seeds()
        else:
            self._explicit(seed)
            seeds = seed
        obs, infos = self.env.reset(seed=seeds, options=options)
        self.last_seeds = self._explicit(seeds)
        return obs, infos

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        if "final_obs" in infos:  # every copy restarted: on the next training episodes
            seeds = self.next_seeds()
            obs, fresh = self.env.reset(seed=seeds)
            self.last_seeds = seeds
            infos = {**fresh, **{k: infos[k] for k in _FINAL}}
        return obs, rew, term, trunc, infos


class DifferenceReward(VectorWrapper):
    """Reward ``r - r_reference``: a shadow copy of every episode (same seeds) is played by
    the schedule ``reference`` (:func:`agents.learned.teacher.reference_policy`)."""

    def __init__(self, env: VectorWrapper, seeds: TrainingSeeds, reference: str) -> None:
        from coopnav_env.env import Core

        from .teacher import reference_policy

        super().__init__(env)
        self.seeds = seeds
        self.policy = reference_policy(reference, env.unwrapped.config)
        self.shadow = Core(env.unwrapped.config, env.num_envs)

    def _restart(self) -> None:
        self.shadow.reset([np.random.SeedSequence(s) for s in self.seeds.last_seeds])

    def reset(self, *, seed: Any = None, options: dict | None = None):
        out = self.env.reset(seed=seed, options=options)
        self._restart()
        return out

    def step(self, actions):
        ref = self.shadow
        ra = self.policy.act(ref.obs)
        obs, rew, term, trunc, infos = self.env.step(actions)
        ref.step(ra[:, 0], ra[:, 1:] == 1)
        rew = rew - ref.reward
        if trunc.any():
            self._restart()
        return obs, rew, term, trunc, infos


class SurfacingActions(VectorWrapper):
    """The actions through :meth:`ActionPipeline.apply` (surfacing events, budget shield;
    unchanged without either) in the observations they answer (``obs``: the latest)."""

    def __init__(self, env: VectorWrapper, pipeline: ActionPipeline) -> None:
        super().__init__(env)
        self.pipeline = pipeline
        self.obs: np.ndarray | None = None

    def reset(self, *, seed: Any = None, options: dict | None = None):
        self.obs, infos = self.env.reset(seed=seed, options=options)
        return self.obs, infos

    def step(self, actions):
        a = check_flat_actions(actions, self.num_envs, self.unwrapped.n_fauvs, batched=True)
        out = self.env.step(self.pipeline.apply(self.obs, a))
        self.obs = out[0]
        return out


class AdviceObservations(VectorWrapper):
    """Observations followed by :meth:`ActionPipeline.augment`'s advice features (the
    finished episode's last observation in ``infos["final_obs"]`` too)."""

    def __init__(self, env: VectorWrapper, pipeline: ActionPipeline) -> None:
        super().__init__(env)
        self.pipeline = pipeline
        k = pipeline.extra
        box = env.single_observation_space
        self.single_observation_space = spaces.Box(
            np.concatenate([box.low, np.zeros(k, np.float32)]),
            np.concatenate([box.high, np.ones(k, np.float32)]), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def reset(self, *, seed: Any = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self.pipeline.augment(obs), infos

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        if "final_obs" in infos:  # the finished episode's last observation first
            aug = self.pipeline.augment(np.stack(infos["final_obs"]))
            infos["final_obs"] = np.empty(len(aug), object)
            for b in range(len(aug)):
                infos["final_obs"][b] = aug[b]
        return self.pipeline.augment(obs), rew, term, trunc, infos


class TrainingVectorEnv(VectorWrapper):
    """The training env: the vector env under the wrappers of the module docstring.

    Parameters
    ----------
    num_envs : int
    train_seed : int in [0, 99]
    shield : bool
        Apply the budget shield to the actions.
    events : bool
        Surfacing commands start whole events (implies the shield).
    reference : None or a policy name (``"round_robin"``, ``"periodic"``, ``"greedy"``)
        The difference reward's schedule (:class:`DifferenceReward`).
    advice : bool
        Append the greedy heuristic's proposal to the observations; ``raw_obs`` keeps the
        env's own observations.
    advice_kwargs : dict, optional
        The heuristic's parameters (:class:`agents.planner.GeometricGreedy`).
    advice_candidates : bool
        With ``advice``: the planner's candidates too.
    surface_stride : int
        Events start only every ``surface_stride`` slots (:class:`ActionPipeline`).
    **config
        Env arguments (:func:`coopnav_env.env.parallel_env`).

    ``env_seconds`` accumulates the time spent in :meth:`step` (simulation, events,
    shield, reference and advice: the env's share of a training run).
    """

    def __init__(self, num_envs: int = 1, train_seed: int = 0, shield: bool = True,
                 events: bool = True, reference: str | None = None, advice: bool = False,
                 advice_kwargs: dict[str, Any] | None = None, advice_candidates: bool = False,
                 surface_stride: int = 0, **config: Any) -> None:
        #: the constructor's arguments (another env like this one: a distillation's branches)
        self.arguments = dict(num_envs=num_envs, train_seed=train_seed, shield=shield,
                              events=events, reference=reference, advice=advice,
                              advice_kwargs=advice_kwargs,
                              advice_candidates=advice_candidates,
                              surface_stride=surface_stride, **config)
        base = CoopNavVectorEnv(num_envs=num_envs, **config)
        spec = spec_of(base.config)
        self.pipeline = ActionPipeline(spec, shield=shield, events=events, advice=advice,
                                       advice_kwargs=advice_kwargs,
                                       advice_candidates=advice_candidates,
                                       surface_stride=surface_stride)
        self.seeds = env = TrainingSeeds(base, train_seed)
        if reference is not None:
            env = DifferenceReward(env, self.seeds, reference)
        self.raw = env = SurfacingActions(env, self.pipeline)
        if advice:
            env = AdviceObservations(env, self.pipeline)
        super().__init__(env)
        self.policy_spec = spec
        self.reference = reference
        self.env_seconds = 0.0

    # ------------------------------------------------------------------ views
    config = delegate("unwrapped.config", "The env config (:class:`coopnav_env.env.EnvConfig`).")
    core = delegate("unwrapped.core", "The batched env core (beliefs and schedule state for "
                    "the planner).")
    n_fauvs = delegate("unwrapped.n_fauvs")
    train_seed = delegate("seeds.train_seed")
    raw_obs = delegate("raw.obs", "The env's own observations now (without any advice "
                       "features).")
    advisor = delegate("pipeline.advisor")
    advice_candidates = delegate("pipeline.advice_candidates")
    events = delegate("pipeline.events", "The surfacing-event adapter (None without events).")

    @property
    def episode_batches(self) -> int:
        """Episode batches drawn from the training range so far."""
        return self.seeds.episode_batches

    @episode_batches.setter
    def episode_batches(self, value: int) -> None:
        self.seeds.episode_batches = integer("episode_batches", value, 0)

    def seed_range(self) -> tuple[int, int]:
        return self.seeds.seed_range()

    def action_masks(self) -> np.ndarray:
        return self.unwrapped.action_masks()

    def belief_view(self) -> Any:
        """The vector env's truth-free view of every copy (the env's own observations,
        without advice features): what a planner teaching the student decides from."""
        return self.unwrapped.belief_view()

    def privileged_view(self) -> Any:
        """The vector env's privileged view (the privileged reference only)."""
        return self.unwrapped.privileged_view()

    # ------------------------------------------------------------------ API
    def step(self, actions):
        t0 = time.perf_counter()
        try:
            return self.env.step(actions)
        finally:
            self.env_seconds += time.perf_counter() - t0

