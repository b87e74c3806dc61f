"""SB3 PPO training of the team scheduler on the batched vector env; checkpoints and resume.

The policy is one central scheduler (``MultiDiscrete([n + 1] + [2] * n)``:
the CAUV's range target and each FAUV's surfacing command) trained with
Stable-Baselines3 PPO on :class:`TrainingVectorEnv`, a
:class:`coopnav_env.vector_env.CoopNavVectorEnv` (one batched world, no
Python loop over copies) that

* turns the surfacing commands into whole surfacing *events*
  (:class:`agents.base.SurfacingEvents`: ascent + one slot at the surface,
  then the dive) and applies the budget shield
  (:func:`agents.base.shield_surfacing`), exactly as :class:`ModelPolicy`
  does at evaluation, so that a learned policy cannot spend more time away
  from depth than its budget (the goal compares at equal surfacing time),
* optionally pays a **difference reward** ``r - r_reference`` against a fixed
  schedule played on the same seeds (``reference``; same sensor noise, so
  most of the truth-based reward's noise cancels; the optimum is unchanged),
* draws its episode seeds from a **training seed range**: episode batch
  ``e`` (all copies reset together) of training seed ``s`` uses seeds
  ``s * 10**7 + e * B + b`` (b = copy), inside ``[s * 10**7, (s + 1) * 10**7)``;
  ``s`` is limited to ``[0, 99]``, so training never uses a seed
  ``>= 10**9`` (:data:`agents.evaluation.TRAIN_SEED_LIMIT`), and evaluation
  starts at ``10**9``.

Initialisation: the action head's bias gives a prior of rare surfacing and
rare silence (``surface_prior``, ``silence_prior``); with
``warm_start="greedy"`` the actor is first cloned from the greedy heuristic
(GeometricGreedy on v1 observations, the information-greedy one on v0) on
``warm_start_episodes`` training episode batches (:func:`warm_start`; ``"planner"``
clones the look-ahead planner), and PPO improves from there.

Distillation (``method="distill"``, :func:`distill`): instead of PPO, the
look-ahead planner (:class:`agents.planner.LookaheadPlanner`, which decides
from the env's beliefs, never the truth) is imitated DAgger-style: the planner
plays the first episode batches, then the student plays more and more of the
slots while the planner labels every slot visited, and the SB3 policy network
maximizes the log-likelihood of the planner's actions on the aggregated data
(the CAUV's logits masked as at execution). The result is the same SB3 PPO zip
(``--policy pretrained``) at a forward pass per decision; the wall time counts
the planner's labelling.

Tasks (``task``): the task gives the scenario, budget, reward and v1
observations; ``agents/train_configs/<Task>.toml`` holds each task's
configuration (:func:`task_train_config`), ``agents/pretrained/<Task>/`` the
shipped models (:func:`pretrained_path`). ``teacher_search`` first picks the
greedy teacher's parameters on the run's first training episodes
(:func:`search_teacher`); ``advice`` appends that greedy's proposal to the policy's
input (:func:`advice_features`); ``scheduler="decentralized"`` trains
:class:`agents.decentralized.FactorizedActorCritic`.

Outputs in ``--out DIR`` (each file written atomically):

``train_config.json``       the training configuration (written first; resume checks it)
``checkpoints/step_*.zip``  periodic checkpoints (+ ``step_*.json``: timesteps,
                            episode batches, wall time)
``logs/segment_NN/``        SB3's ``progress.csv`` and TensorBoard events (one
                            segment per run/resume; TensorBoard when installed)
``model.zip``, ``model.json``  the final model and its config (env arguments,
                            policy spec, training seed range, hyperparameters,
                            timesteps, wall time)

Resume (``resume=True``): the latest checkpoint is loaded and training
continues to the *same* total timesteps, with the seed counter restored (no
training episode is reused). The optimizer state is restored with the model;
the torch random state is not, so a resumed run is not bit-identical to an
uninterrupted one. Ctrl-C saves a checkpoint before exiting.

SB3 and torch are imported inside functions: ``import agents`` does not
import torch.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopnav_env.io import atomic_write_json
from coopnav_env.vector_env import CoopNavVectorEnv
from estimators.validation import integer, number

from .base import Policy, SurfacingEvents, shield_surfacing, spec_of

__all__ = ["TrainConfig", "TrainingVectorEnv", "train", "distill", "load_policy", "ModelPolicy",
           "latest_checkpoint", "model_meta", "SEED_STRIDE", "resolve_budget", "task_train_config",
           "pretrained_path", "search_teacher", "advice_features", "teacher_data",
           "reference_policy", "teacher_policy"]

#: seeds per training seed (episode copies); training seeds stay below 100 * SEED_STRIDE
SEED_STRIDE = 10**7
MAX_TRAIN_SEED = 99


def resolve_budget(value: Any, env_kwargs: dict[str, Any]) -> float:
    """A surfacing budget: a number of vehicle-seconds, ``inf``, or ``"fig8"`` (the
    Fig. 8 schedule's bound in this env, :func:`agents.schedules.fig8_budget`)."""
    if isinstance(value, str):
        if value == "fig8":
            from .schedules import fig8_budget

            kw = {k: v for k, v in env_kwargs.items() if k != "surfacing_budget"}
            return fig8_budget(kw)
    try:
        return number("surfacing_budget", float(value) if isinstance(value, str) else value,
                      0.0, lo_open=True, allow_inf=True)
    except ValueError:
        raise ValueError(f"surfacing_budget must be a positive number of vehicle-seconds, "
                         f"'inf' or 'fig8', got {value!r}") from None


#: reference schedules of the difference reward (``TrainConfig.reference``)
REFERENCES = ("round_robin", "periodic", "greedy")
#: teachers of the behaviour-cloning warm start (``TrainConfig.warm_start``)
TEACHERS = ("greedy", "planner")
#: scheduler structures (``TrainConfig.scheduler``)
SCHEDULERS = ("central", "decentralized")
#: training methods (``TrainConfig.method``): PPO, or DAgger distillation of a teacher
METHODS = ("ppo", "distill")


def reference_policy(name: str, config: Any) -> Policy:
    """The reference schedule ``name`` of the difference reward in the env ``config``.

    ``periodic`` is round-robin surfacing every 20 slots on a v0 env (as before
    tasks existed) and at the budget's rate on a task; ``greedy`` is the
    env's greedy heuristic (:class:`agents.planner.GeometricGreedy` on v1
    observations).
    """
    from .evaluation import make_policy
    from .schedules import PeriodicSurfacing

    if name not in REFERENCES:
        raise ValueError(f"reference must be None or one of {', '.join(REFERENCES)}, got "
                         f"{name!r}")
    if name == "periodic":
        if getattr(config, "task", None) is None:
            return PeriodicSurfacing(config, every=20)
        return make_policy("periodic", config, surfacing_seconds_per_hour="budget")
    return make_policy(name, config)


def advice_features(advisor: Policy, obs: np.ndarray, candidates: bool = False) -> np.ndarray:
    """(B, 2 n + 1) the greedy heuristic's proposal for ``obs`` (B, D) as features: its range
    target one-hot over ``0..n`` (0 = silence), then its surfacing command per FAUV.

    With ``candidates`` (B, 4 n + 1): then also what the look-ahead planner chooses among,
    per FAUV: its line-of-sight gain over the largest one (:meth:`GeometricGreedy.gains`,
    0 for a FAUV in transit; the planner weighs the best ``targets`` of them), and whether
    it may start a surfacing event now (:meth:`GeometricGreedy.eligible`, from the
    observation's away flags: the threshold, the pace and the budget).

    The learned policy's input with ``advice=True`` is the observation followed by these
    features: the heuristic decides from the same observation (never the truth), so the
    policy still decides from observations only; it learns when to deviate from the
    proposal. Call once per slot and copy (the heuristic keeps per-copy state).
    """
    a = advisor.act(obs)
    n = a.shape[1] - 1
    cols = advice_columns(n, candidates)
    out = np.zeros((a.shape[0], advice_size(n, candidates)), np.float32)
    out[:, cols["target"]][np.arange(a.shape[0]), a[:, 0]] = 1.0
    out[:, cols["surface"]] = a[:, 1:]
    if candidates:
        g = advisor.gains(obs, update=False)
        g = np.where(np.isfinite(g), np.maximum(g, 0.0), 0.0)
        out[:, cols["gain"]] = g / np.maximum(g.max(axis=1, keepdims=True), 1e-12)
        cand, _ = advisor.eligible(obs, np.zeros((obs.shape[0], n), np.int64))
        out[:, cols["eligible"]] = cand
    return out


def advice_columns(n: int, candidates: bool = False) -> dict[str, slice]:
    """Where each part of :func:`advice_features` lies among them, for ``n`` FAUVs: the
    range target one-hot (``n + 1``), the surfacing commands, and with ``candidates`` the
    gains and the eligibility flags (``n`` each)."""
    cols = {"target": slice(0, n + 1), "surface": slice(n + 1, 2 * n + 1)}
    if candidates:
        cols |= {"gain": slice(2 * n + 1, 3 * n + 1), "eligible": slice(3 * n + 1, 4 * n + 1)}
    return cols


def advice_size(n: int, candidates: bool = False) -> int:
    """Number of :func:`advice_features` for ``n`` FAUVs."""
    return max(c.stop for c in advice_columns(n, candidates).values())


def search_teacher(config: Any, grid: dict[str, list], seed: int, episodes: int,
                   base: dict[str, Any] | None = None, progress: bool = False,
                   top: int = 0, refine: int = 0) -> dict[str, Any]:
    """Grid search of the greedy heuristic's parameters on training episodes.

    Every combination of ``grid`` (GeometricGreedy keyword arguments, on top of
    ``base``) plays the same ``episodes`` episodes (seeds ``seed ..``, inside the run's
    training range); with ``top`` and ``refine`` the ``top`` best then play ``refine``
    more episodes (the next seeds) and are ranked on all of them (a paired difference
    of 5 % between two schedules needs hundreds of episodes to resolve). The lowest mean
    CAUV error wins (the budget shield keeps every candidate within the budget). Returns
    ``{"best": kwargs, "seeds": [first, end), "results": [...]}``.

    Raises
    ------
    ValueError
        For a grid that is not a dict of non-empty lists.
    """
    import itertools

    from .evaluation import evaluate_policy, make_policy

    if not isinstance(grid, dict) or not grid or not all(
            isinstance(v, list) and v for v in grid.values()):
        raise ValueError(f"teacher_search must be a dict of non-empty lists of GeometricGreedy "
                         f"parameters, got {grid!r}")
    kw = {"task": config.task.id} if getattr(config, "task", None) is not None else None
    if kw is None:
        raise ValueError("teacher_search needs a task (GeometricGreedy runs on v1 observations)")
    names = sorted(grid)
    results = []
    combos = list(itertools.product(*(grid[k] for k in names)))
    from coopnav_env.runner import progress_bar

    bar = progress_bar(len(combos), "teacher search", progress)
    for values in combos:
        cand = {**(base or {}), **dict(zip(names, values))}
        r = evaluate_policy(make_policy("greedy", kw, **cand), episodes=episodes, seed=seed,
                            env_kwargs=kw, n_envs=min(episodes, 100))
        results.append({"kwargs": cand, "cauv_error_m": r.mean("cauv_error_m"),
                        "surfacing_seconds": r.mean("surfacing_seconds")})
        bar.update(1)
    bar.close()
    end = seed + episodes
    if top > 0 and refine > 0:
        finalists = sorted(results, key=lambda x: x["cauv_error_m"])[:top]
        for f in finalists:
            r = evaluate_policy(make_policy("greedy", kw, **f["kwargs"]), episodes=refine,
                                seed=end, env_kwargs=kw, n_envs=min(refine, 100))
            f["refined_cauv_error_m"] = (f["cauv_error_m"] * episodes
                                         + r.mean("cauv_error_m") * refine) / (episodes + refine)
        best = min(finalists, key=lambda x: x["refined_cauv_error_m"])
        end += refine
    else:
        best = min(results, key=lambda x: x["cauv_error_m"])
    return {"best": best["kwargs"], "seeds": [seed, end], "results": results}


def teacher_policy(name: str, config: Any, **kwargs: Any) -> Policy:
    """The warm-start teacher ``name``: ``greedy`` (GeometricGreedy on v1, else the v0
    information-greedy heuristic) or ``planner`` (:class:`agents.planner.LookaheadPlanner`,
    the belief-space rollout planner: it reads the env's beliefs, never the truth; the
    student learns to imitate it from the observations, at a fraction of its cost)."""
    from .evaluation import make_policy

    if name not in TEACHERS:
        raise ValueError(f"warm_start must be None or one of {', '.join(TEACHERS)}, got "
                         f"{name!r}")
    return make_policy(name, config, **kwargs)


# --------------------------------------------------------------------------
# the training env
# --------------------------------------------------------------------------
class TrainingVectorEnv(CoopNavVectorEnv):
    """The vector env with the budget shield and the training seed range (module docstring).

    Parameters
    ----------
    num_envs : int
    train_seed : int in [0, 99]
    shield : bool
        Apply :func:`agents.base.shield_surfacing` to the actions.
    events : bool
        Surfacing commands start whole events (:class:`agents.base.SurfacingEvents`;
        implies the shield).
    advice : bool
        Append the greedy heuristic's proposal to the observations
        (:func:`advice_features`); ``raw_obs`` keeps the env's own observations.
    advice_kwargs : dict, optional
        The heuristic's parameters (:class:`agents.planner.GeometricGreedy`).
    advice_candidates : bool
        With ``advice``: the planner's candidates too (:func:`advice_features`).
    reference : None or a policy name (:data:`REFERENCES`: ``"round_robin"``,
        ``"periodic"``, ``"greedy"``)
        Difference reward: a shadow copy of every episode (same seeds, hence
        the same sensor noise, the world's random streams do not depend on the
        actions) is played by this policy, and the reward becomes
        ``r - r_reference``. The reference term does not depend on the agent's
        actions, so the optimal policy is unchanged, but most of the noise of
        the truth-based reward cancels (training only; the shadow doubles the
        simulation cost).
    **config
        Env arguments (:func:`coopnav_env.env.parallel_env`).

    ``reset(seed=...)`` with explicit seeds behaves as in the parent class
    (for tests); ``reset()`` and the automatic resets use the next episode
    batch of the training range. ``episode_batches`` counts them (saved in
    checkpoints). ``env_seconds`` accumulates the time spent in :meth:`step`
    (simulation, shield and reference: the env's share of a training run).
    """

    def __init__(self, num_envs: int = 1, train_seed: int = 0, shield: bool = True,
                 events: bool = True, reference: str | None = None, advice: bool = False,
                 advice_kwargs: dict[str, Any] | None = None, advice_candidates: bool = False,
                 **config: Any) -> None:
        super().__init__(num_envs=num_envs, **config)
        self.advisor = None
        if advice_candidates and not advice:
            raise ValueError("advice_candidates needs advice=True (the candidates follow the "
                             "greedy's proposal in the policy's input)")
        self.advice_candidates = bool(advice_candidates)
        self.raw_obs = None
        if advice:
            from gymnasium import spaces
            from gymnasium.vector.utils import batch_space

            from .evaluation import make_policy

            self.advisor = make_policy("greedy", self.config, **(advice_kwargs or {}))
            k = advice_size(self.n_fauvs, self.advice_candidates)
            box = self.single_observation_space
            self.single_observation_space = spaces.Box(
                np.concatenate([box.low, np.zeros(k, np.float32)]),
                np.concatenate([box.high, np.ones(k, np.float32)]), dtype=np.float32)
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._last_seeds: list[int] = []
        self.reference = reference
        self._ref_core = None
        self._ref_policy = None
        self.env_seconds = 0.0
        if reference is not None:
            from coopnav_env.env import Core

            self._ref_policy = reference_policy(reference, self.config)
            self._ref_core = Core(self.config, self.num_envs)
        self.train_seed = integer("train_seed", train_seed, 0, MAX_TRAIN_SEED)
        self.shield = bool(shield)
        self.spec = spec_of(self.config)
        self.events = SurfacingEvents(self.spec) if events else None
        self.episode_batches = 0

    def seed_range(self) -> tuple[int, int]:
        """[lo, hi) of the seeds this env may use."""
        lo = self.train_seed * SEED_STRIDE
        return lo, lo + SEED_STRIDE

    def _seeds(self, seed) -> list[np.random.SeedSequence]:
        seqs = self._draw_seeds(seed)
        self._last_seeds = [int(q.entropy) for q in seqs]
        return seqs

    def _draw_seeds(self, seed) -> list[np.random.SeedSequence]:
        if seed is not None:
            return super()._seeds(seed)
        B = self.num_envs
        lo, hi = self.seed_range()
        base = lo + self.episode_batches * B
        if base + B > hi:
            raise RuntimeError(f"training seed range [{lo}, {hi}) exhausted after "
                               f"{self.episode_batches} episode batches")
        self.episode_batches += 1
        return [np.random.SeedSequence(base + b) for b in range(B)]

    def step(self, actions):
        t0 = time.perf_counter()
        try:
            out = self._step(actions)
            if self.advisor is None:
                return out
            obs, rew, term, trunc, infos = out
            if "final_obs" in infos:  # the finished episode's last observation first
                fin = np.stack(infos["final_obs"])
                aug = self._advise(fin)
                infos["final_obs"] = np.empty(len(aug), object)
                for b in range(len(aug)):
                    infos["final_obs"][b] = aug[b]
            return self._advise(obs), rew, term, trunc, infos
        finally:
            self.env_seconds += time.perf_counter() - t0

    def _advise(self, obs: np.ndarray) -> np.ndarray:
        self.raw_obs = np.array(obs, copy=True)
        return np.concatenate([obs, advice_features(self.advisor, obs, self.advice_candidates)],
                              axis=1)

    def _step(self, actions):
        if self.shield or self.events is not None:
            from coopnav_env.wrappers import check_flat_actions

            a = check_flat_actions(actions, self.num_envs, self.n_fauvs, batched=True)
            if self.events is not None:
                actions = self.events(self._core.obs, a)
            else:
                actions = shield_surfacing(self._core.obs, a, self.spec)
        if self._ref_core is None:
            return super().step(actions)
        ref = self._ref_core
        ra = self._ref_policy.act(ref.obs)
        obs, rew, term, trunc, infos = super().step(actions)
        ref.step(ra[:, 0], ra[:, 1:] == 1)
        rew = rew - ref.reward
        if trunc.any():
            ref.reset([np.random.SeedSequence(s) for s in self._last_seeds])
        return obs, rew, term, trunc, infos

    def reset(self, *, seed=None, options=None):
        out = super().reset(seed=seed, options=options)
        if self._ref_core is not None:
            self._ref_core.reset([np.random.SeedSequence(s) for s in self._last_seeds])
        if self.advisor is not None:
            return self._advise(out[0]), out[1]
        self.raw_obs = out[0]
        return out


# --------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------
@dataclass
class TrainConfig:
    """Everything that defines a training run (saved as ``train_config.json``)."""

    timesteps: int
    out: str
    algo: str = "ppo"
    #: a registered task id (the scenario, budget, reward and v1 observations); None: v0
    task: str | None = None
    #: "central" (one MultiDiscrete actor) or "decentralized" (per-agent actors,
    #: one FAUV actor shared by every FAUV; :mod:`agents.decentralized`)
    scheduler: str = "central"
    estimator: str = "alg2"
    seed: int = 0
    n_envs: int = 32
    surfacing_budget: float | str = "fig8"
    shield: bool = True
    events: bool = True
    reference: str | None = None
    #: behaviour cloning before PPO (None or "greedy"), on this many episode batches
    warm_start: str | None = None
    warm_start_episodes: int = 8
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    checkpoint_every: int = 0  # timesteps; 0: about 10 checkpoints per run
    # PPO
    n_steps: int = 120
    batch_size: int = 0  # 0: a quarter of a rollout (n_steps * n_envs // 4)
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    clip_range: float = 0.2
    net_arch: Sequence[int] = (64, 64)
    torch_threads: int = 1
    #: initial probability of a surfacing command per FAUV and slot (the action
    #: head's bias; a uniform start would send every FAUV up half of the time and
    #: spend the whole budget in the first minute), and of CAUV silence
    surface_prior: float = 0.02
    silence_prior: float = 0.05
    #: behaviour-cloning passes over the teacher's data
    warm_start_epochs: int = 20
    #: an ``.npz`` file caching the teacher's data (:func:`teacher_data`); None: no cache
    warm_start_cache: str | None = None
    #: the greedy heuristic's proposal appended to the policy's input (:func:`advice_features`)
    advice: bool = False
    #: with ``advice``: also the gains and surfacing eligibility the planner chooses among
    advice_candidates: bool = False
    #: GeometricGreedy parameters of the teacher and the advice (e.g. ``threshold_m``)
    teacher_kwargs: dict[str, Any] = field(default_factory=dict)
    #: a grid of GeometricGreedy parameters searched on the first training episodes
    #: (:func:`search_teacher`; ``{"threshold_m": [0.5, 1.0], "dwell": [1, 2]}``); the best
    #: on ``teacher_search_episodes`` episodes replaces ``teacher_kwargs``
    teacher_search: dict[str, list] | None = None
    teacher_search_episodes: int = 64
    #: the search's finalists (0: none) and the episodes each then plays in addition
    teacher_search_top: int = 0
    teacher_search_refine_episodes: int = 0
    #: the command line that started the run (recorded in model.json)
    command: str | None = None
    #: "ppo" or "distill" (:func:`distill`: DAgger imitation of ``distill_teacher``; no PPO
    #: phase, ``timesteps`` must be 0; ``warm_start``, ``reference`` and ``teacher_search``
    #: are PPO's and not used; the advice is the default greedy, the planner's rollout policy)
    method: str = "ppo"
    distill_teacher: str = "planner"
    #: DAgger iterations after the teacher's own episodes (iteration 0)
    distill_iterations: int = 4
    #: episode batches (of ``n_envs`` episodes) of iteration 0 and of each later iteration
    distill_first_episodes: int = 2
    distill_episodes: int = 2
    #: the teacher acts in iteration k with probability distill_beta ** k (else the student)
    distill_beta: float = 0.5
    distill_epochs: int = 10
    distill_lr: float = 1e-3
    distill_batch: int = 1024
    #: cap of the class-balancing weight of a surfacing start
    distill_weight_cap: float = 20.0
    #: which slots teach the FAUVs' surfacing commands: "all" relevant ones, or "teacher":
    #: only those where the teacher weighs surfacing at all (the planner every
    #: ``surface_stride`` slots; its "no" in between is no decision, and a slot-count
    #: pattern an observation-fed network cannot learn)
    distill_surface_slots: str = "all"
    #: what teaches a surfacing start: the teacher's "action", or the "value" of its
    #: scores (soft labels, :func:`distill`) at ``distill_temperature``
    distill_surface_labels: str = "action"
    distill_temperature: float = 1.0

    def validate(self) -> None:
        """Raise ValueError naming a bad field (fills in the automatic batch size)."""
        if self.batch_size == 0 and isinstance(self.n_steps, int) and \
                isinstance(self.n_envs, int):
            rollout = self.n_steps * self.n_envs
            self.batch_size = next(d for d in range(max(1, rollout // 4), 0, -1)
                                   if rollout % d == 0)
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got "
                             f"{self.method!r}")
        if self.method == "distill":
            if self.timesteps != 0:
                raise ValueError(f"timesteps must be 0 with method 'distill' (no PPO phase; "
                                 f"distill_iterations and distill_episodes set its length), "
                                 f"got {self.timesteps!r}")
            if self.distill_teacher not in TEACHERS:
                raise ValueError(f"distill_teacher must be one of {', '.join(TEACHERS)}, got "
                                 f"{self.distill_teacher!r}")
            for name in ("distill_first_episodes", "distill_episodes", "distill_epochs",
                         "distill_batch"):
                integer(name, getattr(self, name), 1)
            integer("distill_iterations", self.distill_iterations, 0)
            number("distill_beta", self.distill_beta, 0.0, 1.0)
            if self.distill_surface_labels not in ("action", "value"):
                raise ValueError(f"distill_surface_labels must be 'action' or 'value', got "
                                 f"{self.distill_surface_labels!r}")
            number("distill_temperature", self.distill_temperature, 0.0, lo_open=True)
            if self.distill_surface_labels == "value" and self.distill_teacher != "planner":
                raise ValueError(f"distill_surface_labels 'value' needs distill_teacher "
                                 f"'planner' (the scores it learns from), got "
                                 f"{self.distill_teacher!r}")
            if self.distill_surface_slots not in ("all", "teacher"):
                raise ValueError(f"distill_surface_slots must be 'all' or 'teacher', got "
                                 f"{self.distill_surface_slots!r}")
            for name in ("distill_lr", "distill_weight_cap"):
                number(name, getattr(self, name), 0.0, lo_open=True)
        for name in (("n_envs", "n_steps", "batch_size", "n_epochs", "torch_threads",
                      "teacher_search_episodes", "warm_start_epochs", "warm_start_episodes")
                     + (("timesteps",) if self.method == "ppo" else ())):
            integer(name, getattr(self, name), 1)
        if self.advice_candidates and not self.advice:
            raise ValueError("advice_candidates needs advice = true (the candidates follow "
                             "the greedy's proposal in the policy's input)")
        if self.algo != "ppo":
            raise ValueError(f"algo must be 'ppo' (the only algorithm implemented), got "
                             f"{self.algo!r}")
        integer("seed", self.seed, 0, MAX_TRAIN_SEED)  # episode seeds: seed * 10**7 + index
        integer("checkpoint_every (timesteps)", self.checkpoint_every, 0)
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(f"batch_size must divide n_steps * n_envs = "
                             f"{self.n_steps * self.n_envs}, got {self.batch_size}")
        for name in ("learning_rate", "clip_range"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        for name in ("surface_prior", "silence_prior"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)!r}")
        if self.warm_start is not None and self.warm_start not in TEACHERS:
            raise ValueError(f"warm_start must be None or one of {', '.join(TEACHERS)}, got "
                             f"{self.warm_start!r}")
        if self.reference is not None and self.reference not in REFERENCES:
            raise ValueError(f"reference must be None or one of {', '.join(REFERENCES)}, got "
                             f"{self.reference!r}")
        if self.scheduler not in SCHEDULERS:
            raise ValueError(f"scheduler must be one of {', '.join(SCHEDULERS)}, got "
                             f"{self.scheduler!r}")
        if self.task is not None:
            from coopnav_env.tasks import get_task

            self.task = get_task(self.task).id  # ValueError naming the registered ids
        elif self.surfacing_budget == "task":
            raise ValueError("surfacing_budget 'task' needs a task")
        for name in ("teacher_search_top", "teacher_search_refine_episodes"):
            integer(name, getattr(self, name), 0)
        if not self.ent_coef >= 0:
            raise ValueError(f"ent_coef must be >= 0, got {self.ent_coef!r}")

    def env_arguments(self) -> dict[str, Any]:
        """The env keyword arguments (budget resolved to seconds; with a task, its id and
        the task's budget unless ``surfacing_budget`` is a number)."""
        kw = dict(self.env_kwargs)
        kw["estimator"] = self.estimator
        if self.task is not None:
            from coopnav_env.tasks import get_task

            kw["task"] = get_task(self.task).id
            if self.surfacing_budget in ("task", None):
                kw["surfacing_budget"] = get_task(self.task).surfacing_budget
                return kw
            if self.surfacing_budget == "fig8":
                raise ValueError("surfacing_budget 'fig8' is the v0 env's; on a task use "
                                 "'task' (its budget) or a number of vehicle-seconds")
        kw["surfacing_budget"] = resolve_budget(self.surfacing_budget, kw)
        return kw

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d


# keys that must agree between a run and its resumption
_RESUME_KEYS = ("timesteps", "algo", "task", "scheduler", "warm_start_epochs", "advice",
                "teacher_kwargs", "teacher_search", "teacher_search_episodes",
                "teacher_search_top", "teacher_search_refine_episodes",
                "estimator",
                "seed", "n_envs", "surfacing_budget", "shield",
                "events", "reference", "warm_start", "warm_start_episodes",
                "env_kwargs", "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma",
                "gae_lambda", "ent_coef", "clip_range", "net_arch", "surface_prior",
                "silence_prior", "method")


def latest_checkpoint(out: str | Path) -> Path | None:
    """The checkpoint with the most timesteps in ``out/checkpoints`` (None if there is none)."""
    d = Path(out) / "checkpoints"
    best, best_t = None, -1
    for p in d.glob("step_*.zip") if d.is_dir() else ():
        m = re.fullmatch(r"step_(\d+)\.zip", p.name)
        if m and int(m.group(1)) > best_t:
            best, best_t = p, int(m.group(1))
    return best


def _atomic_save(model: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".zip")
    os.close(fd)
    try:
        model.save(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------
# training
# --------------------------------------------------------------------------
@dataclass
class TrainResult:
    model_path: Path
    timesteps: int
    wall_seconds: float
    resumed_from: str | None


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


def teacher_data(venv: TrainingVectorEnv, teacher: Policy, episodes: int, gamma: float,
                 progress: bool = False, cache: str | Path | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The warm start's data: ``episodes`` episode batches of ``venv`` played by ``teacher``.

    Returns the policy inputs X (S, D), the teacher's actions A (S, 1 + n) and the
    discounted returns R (S,). With ``cache`` (an ``.npz`` path) the data are read from it
    when it holds the same teacher, seeds and env, else collected and written to it (the
    teacher is deterministic on given seeds, so the cache only saves time: the planner
    takes minutes). The env's seed counter moves on either way.
    """
    from coopnav_env.runner import progress_bar

    key = json.dumps({"teacher": teacher.name, "episodes": episodes, "gamma": gamma,
                      "first_batch": venv.episode_batches, "num_envs": venv.num_envs,
                      "seed_range": list(venv.seed_range()), "advice": venv.advisor is not None,
                      "advice_candidates": venv.advice_candidates,
                      "config": repr(venv.config)}, sort_keys=True)
    if cache is not None and Path(cache).is_file():
        with np.load(cache, allow_pickle=False) as z:
            if str(z["key"]) == key:  # as collected: the reset, then one batch an episode
                venv.episode_batches += episodes + 1
                return z["X"], z["A"], z["R"]
    teacher.reset()
    obs_l, act_l, rew_l = [], [], []
    obs, _ = venv.reset()
    steps = venv.config.max_steps
    bar = progress_bar(episodes * steps * venv.num_envs, f"warm start ({teacher.name})",
                       progress)
    for _ in range(episodes):
        o_ep, a_ep, r_ep = [], [], []
        for _ in range(steps):
            # the teacher reads the env's own observations (without any advice features),
            # a planner the env's beliefs
            if getattr(teacher, "uses_core", False):
                a = teacher.act_core(venv.core)
            else:
                a = teacher.act(venv.raw_obs if venv.advisor is not None else obs)
            o_ep.append(obs.copy())
            a_ep.append(a)
            obs, r, _, _, _ = venv.step(a)
            r_ep.append(r)
            bar.update(venv.num_envs)
        ret = np.zeros_like(r_ep[0])
        rets = []
        for r in reversed(r_ep):
            ret = r + gamma * ret
            rets.append(ret)
        obs_l += o_ep
        act_l += a_ep
        rew_l += rets[::-1]
    bar.close()
    X, A, R = np.concatenate(obs_l), np.concatenate(act_l), np.concatenate(rew_l)
    if cache is not None:
        Path(cache).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(cache).with_suffix(".tmp.npz")
        np.savez_compressed(tmp, X=X, A=A, R=R, key=np.array(key))
        os.replace(tmp, cache)
    return X, A, R


def surfacing_weights(A: Any, M: Any, cap: float) -> Any:
    """Per-sample weights (torch, like the mask ``M``) of the teacher's actions ``A``
    (S, 1 + n): ``M`` itself, with each surfacing dimension's starts weighted up to
    balance its classes among the samples where it counts (``M > 0``), at most ``cap``.
    Surfacing starts are rare (a few per episode): unbalanced, the deterministic (mode)
    policy would never surface."""
    import torch

    W = M.clone()
    for d in range(1, A.shape[1]):
        pos = ((A[:, d] == 1) & (M[:, d] > 0)).float()
        kpos, krel = pos.sum().item(), M[:, d].sum().item()
        if 0 < kpos < krel:
            W[:, d] = M[:, d] * torch.where(pos > 0, min((krel - kpos) / kpos, cap), 1.0)
    return W


def warm_start(model: Any, venv: TrainingVectorEnv, teacher: Policy, episodes: int,
               gamma: float, epochs: int = 20, batch: int = 2048, lr: float = 1e-3,
               progress: bool = False, cache: str | Path | None = None) -> dict[str, float]:
    """Behaviour cloning from ``teacher`` before PPO: the actor learns the teacher's
    actions, the critic the teacher's discounted returns.

    ``episodes`` episode batches of the training env (its seed counter moves on:
    these episodes are training episodes) are played by the teacher; the policy
    network then minimizes ``-log pi(a_teacher | obs)`` and the value head the
    squared error to the Monte Carlo returns (``gamma``), ``epochs`` passes with
    Adam. Returns the final losses and how often the deterministic policy picks
    the teacher's whole action, before and after.
    """
    import torch

    X, A, R = teacher_data(venv, teacher, episodes, gamma, progress, cache)
    X = torch.as_tensor(X, dtype=torch.float32)
    A = torch.as_tensor(A, dtype=torch.long)
    R = torch.as_tensor(R, dtype=torch.float32)
    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=lr)
    n = X.shape[0]
    batch = max(32, min(batch, n // 16))  # small data sets: smaller batches, more steps
    W = surfacing_weights(A, torch.ones(A.shape, dtype=torch.float32), 20.0)
    rs = max(R.abs().mean().item(), 1e-6)

    def agreement() -> float:
        with torch.no_grad():
            return (pol.get_distribution(X).mode() == A).all(dim=1).float().mean().item()

    before = agreement()
    g = torch.Generator().manual_seed(0)
    for _ in range(epochs):
        perm = torch.randperm(n, generator=g)
        for i in range(0, n, batch):
            idx = perm[i:i + batch]
            dist = pol.get_distribution(X[idx])
            logp = torch.stack([c.log_prob(A[idx, d]) for d, c in
                                enumerate(dist.distribution)], dim=1)
            values = pol.predict_values(X[idx]).flatten()
            loss = -(W[idx] * logp).sum(dim=1).mean() + ((values - R[idx]) / rs).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        values, logp, _ = pol.evaluate_actions(X, A)
        vloss = ((values.flatten() - R) ** 2).mean().item()
    return {"nll": float(-logp.mean()), "value_mse": vloss, "return_var": R.var().item(),
            "agreement": agreement(), "agreement_before": before, "samples": int(n)}


# --------------------------------------------------------------------------
# distillation of the planner (DAgger)
# --------------------------------------------------------------------------
def student_actions(model: Any, venv: TrainingVectorEnv, obs: np.ndarray) -> np.ndarray:
    """The deterministic actions of ``model`` for the policy inputs ``obs`` (B, D) of
    ``venv``, as :class:`ModelPolicy` takes them (each component's mode, the CAUV's
    among the range targets its mask allows), before the env's events and shield."""
    import torch

    raw = venv.raw_obs if venv.advisor is not None else obs
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32))
        logits = [d.logits.numpy() for d in dist.distribution]
    cauv = logits[0].copy()
    cauv[:, 1:][venv.spec.layout.in_transit(raw)] = -np.inf
    return np.stack([cauv.argmax(axis=1)] + [lg.argmax(axis=1) for lg in logits[1:]],
                    axis=1).astype(np.int64)


def _relevant(venv: TrainingVectorEnv, raw: np.ndarray, teacher: Policy | None = None
              ) -> np.ndarray:
    """(B, 1 + n) which action components decide anything in this slot: the CAUV's range
    target always; FAUV i's command only while it is at depth and not in an event (the
    events adapter holds the command during an event and ignores it in transit), and,
    given a ``teacher`` with ``weighs_surfacing``, only in the slots where it weighs
    surfacing."""
    lay = venv.spec.layout
    m = np.ones((raw.shape[0], 1 + venv.n_fauvs), bool)
    away = lay.in_transit(raw) | lay.surfaced(raw)
    if venv.events is not None and venv.events.holds_left.shape == away.shape:
        # the adapter's holds (stale at slot 0 of a new episode: it clears them there)
        away = away | ((venv.events.holds_left > 0) & (lay.slot_index(raw) > 0)[:, None])
    m[:, 1:] = ~away
    if teacher is not None and hasattr(teacher, "weighs_surfacing") and \
            not teacher.weighs_surfacing(venv.core.steps):
        m[:, 1:] = False
    return m


def distill(model: Any, venv: TrainingVectorEnv, teacher: Policy, *, iterations: int,
            first_episodes: int, episodes: int, beta: float, epochs: int, lr: float,
            batch: int, weight_cap: float, surface_slots: str = "all",
            surface_labels: str = "action", temperature: float = 1.0,
            progress: bool = False, on_iteration: Any = None) -> dict[str, Any]:
    """DAgger distillation of ``teacher`` (the look-ahead planner) into ``model``'s actor.

    Iteration 0 plays ``first_episodes`` episode batches of ``venv`` with the teacher;
    iteration ``k >= 1`` plays ``episodes`` batches with a per-slot mixture: each copy
    takes the teacher's action with probability ``beta ** k``, else the student's
    deterministic action (:func:`student_actions`). Every visited slot is labelled with
    the teacher's action (the teacher decides from the env's beliefs, never the truth;
    its event holds are set to the events the env actually runs, so that its label is
    the decision it would take in the state the student brought about). After each
    iteration the actor fits the aggregated data (``epochs`` passes of Adam at ``lr``,
    minibatches of ``batch``) by maximizing the log-likelihood of the teacher's actions,
    the CAUV's logits masked as at execution, each FAUV's command only where it decides
    anything (:func:`_relevant`), surfacing starts weighted up to balance the classes
    (at most ``weight_cap``); with ``surface_slots="teacher"`` the FAUVs' commands are
    learned only in the slots where the teacher weighs surfacing (its
    ``weighs_surfacing(slot)``; every slot for a teacher without one). With
    ``surface_labels="value"`` a FAUV the teacher weighed starting is taught a soft label
    instead of its 0/1 choice: ``sigmoid(dV / tau)``, ``dV`` how much lower the teacher
    scored starting its event than starting none (:meth:`LookaheadPlanner.start_values`),
    ``tau`` ``temperature`` times the median ``|dV|`` of the data; a start worth little
    is then a coin toss rather than a certainty, so the student deviates from "none"
    only where the teacher's scores say it pays.
    ``on_iteration(k, env_steps, info)`` is called after each fit (checkpoints).
    The critic is not trained.

    Returns the per-iteration record (samples, agreement with the teacher on the new
    data before the fit, teacher/env/fit seconds) and the totals.
    """
    import torch

    from coopnav_env.runner import progress_bar

    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=lr)
    rng = np.random.default_rng(venv.train_seed)
    g = torch.Generator().manual_seed(int(venv.train_seed))
    steps = venv.config.max_steps
    B = venv.num_envs
    total = (first_episodes + iterations * episodes) * steps * B
    bar = progress_bar(total, f"distill ({teacher.name})", progress)
    X_l: list[np.ndarray] = []
    A_l: list[np.ndarray] = []
    M_l: list[np.ndarray] = []
    T_l: list[np.ndarray] = []  # CAUV targets the mask forbids (in transit)
    V_l: list[np.ndarray] = []  # the teacher's start values and which starts it weighed
    C_l: list[np.ndarray] = []
    values = surface_labels == "value"
    if values and not hasattr(teacher, "start_values"):
        raise ValueError(f"surface_labels='value' needs a teacher with start_values (the "
                         f"planner), got {teacher.name!r}")
    history = []
    env_steps = 0
    teacher.reset()
    obs, _ = venv.reset()  # later episodes: the env's automatic resets
    for k in range(iterations + 1):
        p_teacher = 1.0 if k == 0 else float(beta) ** k
        t_teacher = t_env = t_student = 0.0
        agree = []
        for _ in range(first_episodes if k == 0 else episodes):
            for _ in range(steps):
                raw = venv.raw_obs if venv.advisor is not None else obs
                t0 = time.perf_counter()
                if getattr(teacher, "uses_core", False):
                    a_t = teacher.act_core(venv.core)
                else:
                    a_t = teacher.act(raw)
                t1 = time.perf_counter()
                rel = _relevant(venv, raw, teacher if surface_slots == "teacher" else None)
                X_l.append(obs.copy())
                A_l.append(a_t)
                M_l.append(rel)
                T_l.append(venv.spec.layout.in_transit(raw))
                if values:
                    v, c = teacher.start_values()
                    V_l.append(v)
                    C_l.append(c & rel[:, 1:])
                if p_teacher < 1.0:
                    a_s = student_actions(model, venv, obs)
                    agree.append(((a_s == a_t) | ~rel).all(axis=1))
                    use_t = rng.random(B) < p_teacher
                    a = np.where(use_t[:, None], a_t, a_s)
                else:
                    a = a_t
                t2 = time.perf_counter()
                obs, _, _, _, _ = venv.step(a)
                t3 = time.perf_counter()
                if venv.events is not None and hasattr(teacher, "holds"):
                    # the events the env runs (the student's or the teacher's)
                    teacher.holds = venv.events.holds_left.copy()
                t_teacher += t1 - t0
                t_student += t2 - t1
                t_env += t3 - t2
                env_steps += B
                bar.update(B)
        # fit the aggregated data
        t_fit = time.perf_counter()
        X = torch.as_tensor(np.concatenate(X_l), dtype=torch.float32)
        A = torch.as_tensor(np.concatenate(A_l), dtype=torch.long)
        M = torch.as_tensor(np.concatenate(M_l), dtype=torch.float32)
        T = torch.as_tensor(np.concatenate(T_l))
        W = surfacing_weights(A, M, float(weight_cap))
        S = X.shape[0]
        P = A[:, 1:].float()  # the surfacing targets: the teacher's choices, or soft labels
        tau = None
        if values:
            V = torch.as_tensor(np.concatenate(V_l), dtype=torch.float32)
            C = torch.as_tensor(np.concatenate(C_l))
            if C.any():
                tau = float(temperature) * max(V[C].abs().median().item(), 1e-12)
                P = torch.where(C, torch.sigmoid(V / tau), P)
        bs = max(32, min(batch, S // 16))
        for _ in range(epochs):
            perm = torch.randperm(S, generator=g)
            for i in range(0, S, bs):
                idx = perm[i:i + bs]
                dist = pol.get_distribution(X[idx])
                comps = dist.distribution
                cl = comps[0].logits.clone()
                cl[:, 1:] = cl[:, 1:].masked_fill(T[idx], -1e9)
                logp = [torch.log_softmax(cl, dim=1).gather(1, A[idx, :1]).squeeze(1)]
                if tau is None:  # the 0/1 choices (this path keeps earlier runs bit-identical)
                    logp += [c.log_prob(A[idx, d]) for d, c in enumerate(comps) if d > 0]
                else:
                    for d, c in enumerate(comps[1:]):  # cross-entropy with the soft labels
                        lp = torch.log_softmax(c.logits, dim=1)
                        p1 = P[idx, d]
                        logp.append(p1 * lp[:, 1] + (1.0 - p1) * lp[:, 0])
                loss = -(W[idx] * torch.stack(logp, dim=1)).sum(dim=1).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        rec = {"iteration": k, "teacher_probability": p_teacher,
               "samples": int(S), "env_steps": int(env_steps),
               "agreement_before_fit": float(np.concatenate(agree).mean()) if agree else None,
               "teacher_seconds": t_teacher, "env_seconds": t_env,
               "student_seconds": t_student, "fit_seconds": time.perf_counter() - t_fit,
               "final_loss": float(loss.item()), "temperature_scale": tau}
        history.append(rec)
        if on_iteration is not None:
            on_iteration(k, env_steps, rec)
    bar.close()
    tot = {key: float(sum(h[key] for h in history))
           for key in ("teacher_seconds", "env_seconds", "student_seconds", "fit_seconds")}
    return {"iterations": history, "env_steps": int(env_steps), "samples": int(S), **tot}


def _callbacks(cfg: TrainConfig, out: Path, venv: TrainingVectorEnv, progress: bool,
               t_start: float, wall_before: float):
    from stable_baselines3.common.callbacks import BaseCallback

    every = cfg.checkpoint_every or max(cfg.n_steps * cfg.n_envs, cfg.timesteps // 10)

    class CoopnavCallback(BaseCallback):
        """Progress bar, episode metrics in the logger, periodic atomic checkpoints."""

        def __init__(self) -> None:
            super().__init__()
            self.bar = None
            self.last_ckpt = 0
            B = venv.num_envs
            self._err = np.zeros(B)
            self._ss = np.zeros(B)
            self._ret = np.zeros(B)
            self._n = 0
            self.ep_ret: list[float] = []
            self.ep_err: list[float] = []
            self.ep_ss: list[float] = []

        def _on_training_start(self) -> None:
            self.last_ckpt = self.num_timesteps
            if self.num_timesteps == 0:  # the starting point (after any warm start)
                self.save_checkpoint()
            if progress:
                from tqdm.auto import tqdm

                self.bar = tqdm(total=cfg.timesteps, initial=self.num_timesteps,
                                desc=f"train {cfg.algo} {cfg.estimator}", unit="step",
                                dynamic_ncols=True)

        def _on_step(self) -> bool:
            infos = self.locals["infos"]
            self._err += np.fromiter((i["cauv_error_m"] for i in infos), float, len(infos))
            self._ss += np.fromiter((i["surface_seconds"] for i in infos), float, len(infos))
            self._ret += np.asarray(self.locals["rewards"], float)
            self._n += 1
            if self.locals["dones"].all():
                self.ep_err.extend((self._err / self._n).tolist())
                self.ep_ss.extend(self._ss.tolist())
                self.ep_ret.extend(self._ret.tolist())
                self._err[:] = 0.0
                self._ss[:] = 0.0
                self._ret[:] = 0.0
                self._n = 0
            if self.bar is not None:
                self.bar.update(len(infos))
            return True

        def _on_rollout_start(self) -> None:
            # parameters here are the result of training on exactly num_timesteps steps
            if self.num_timesteps - self.last_ckpt >= every:
                self.save_checkpoint()

        def _on_rollout_end(self) -> None:
            if self.ep_err:
                self.logger.record("coopnav/cauv_error_m", float(np.mean(self.ep_err)))
                self.logger.record("coopnav/surface_seconds", float(np.mean(self.ep_ss)))
                self.logger.record("coopnav/episode_reward", float(np.mean(self.ep_ret)))
                self.ep_err.clear()
                self.ep_ss.clear()
                self.ep_ret.clear()
            self.logger.record("coopnav/wall_seconds", self.wall())

        def wall(self) -> float:
            return wall_before + time.perf_counter() - t_start

        def save_checkpoint(self) -> Path:
            t = self.num_timesteps
            p = out / "checkpoints" / f"step_{t:010d}.zip"
            _atomic_save(self.model, p)
            atomic_write_json(p.with_suffix(".json"),
                              {"num_timesteps": t, "episode_batches": venv.episode_batches,
                               "wall_seconds": self.wall()})
            self.last_ckpt = t
            return p

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return CoopnavCallback()


def train(cfg: TrainConfig, resume: bool = False, progress: bool = True) -> TrainResult:
    """Train (or resume) a PPO scheduler; see the module docstring for the outputs."""
    cfg.validate()
    out = Path(cfg.out)
    cfg_path = out / "train_config.json"
    ckpt = latest_checkpoint(out)
    if resume:
        if not cfg_path.is_file():
            raise ValueError(f"--resume: {cfg_path} not found (nothing to resume in {out})")
        saved = json.loads(cfg_path.read_text())
        mine = json.loads(json.dumps(cfg.to_dict()))
        for k in _RESUME_KEYS:
            if saved.get(k) != mine.get(k):
                raise ValueError(f"--resume: {k} differs from the interrupted run "
                                 f"({saved.get(k)!r} there, {mine.get(k)!r} now)")
    elif ckpt is not None or (out / "model.zip").exists():
        raise ValueError(f"--out {out} already holds a training run; pass --resume to continue "
                         f"it or choose a new folder")
    if cfg.method == "distill":
        if resume:
            raise ValueError("--resume is not supported with method 'distill' (start a new "
                             "run; its checkpoints are per iteration)")
        return _train_distill(cfg, out, cfg_path, progress)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    from coopnav_env.vector_env import SB3VecEnv

    torch.set_num_threads(cfg.torch_threads)
    env_kw = cfg.env_arguments()
    out.mkdir(parents=True, exist_ok=True)
    teacher_kw = dict(cfg.teacher_kwargs)
    search = None
    search_batches = 0
    if cfg.teacher_search:
        # on the first training episodes (the PPO and warm-start episodes come after them)
        search_batches = -(-(cfg.teacher_search_episodes + cfg.teacher_search_refine_episodes
                             * (cfg.teacher_search_top > 0)) // cfg.n_envs)
        spath = out / "teacher_search.json"
        if resume and spath.is_file():
            search = json.loads(spath.read_text())
        else:
            from coopnav_env.env import make_env_config

            t_s = time.perf_counter()
            search = search_teacher(make_env_config(**env_kw), cfg.teacher_search,
                                    cfg.seed * SEED_STRIDE, cfg.teacher_search_episodes,
                                    base=teacher_kw, progress=progress,
                                    top=cfg.teacher_search_top,
                                    refine=cfg.teacher_search_refine_episodes)
            search["seconds"] = time.perf_counter() - t_s
            atomic_write_json(spath, search)
        teacher_kw = dict(search["best"])
    venv = TrainingVectorEnv(num_envs=cfg.n_envs, train_seed=cfg.seed, shield=cfg.shield,
                             events=cfg.events, reference=cfg.reference, advice=cfg.advice,
                             advice_candidates=cfg.advice_candidates,
                             advice_kwargs=teacher_kw, **env_kw)
    venv.episode_batches = search_batches
    # VecMonitor adds SB3's "episode" infos, so rollout/ep_rew_mean and ep_len_mean are logged
    sb3env = VecMonitor(SB3VecEnv(vector_env=venv))
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        atomic_write_json(cfg_path, {**cfg.to_dict(), "env_arguments": env_kw,
                                     "advice_kwargs": teacher_kw})

    wall_before = search["seconds"] if search is not None and not resume else 0.0
    resumed_from = None
    bc_info: dict[str, float] | None = None
    t_setup = time.perf_counter()
    if resume and ckpt is not None:
        model = PPO.load(str(ckpt), env=sb3env, device="cpu")
        state = json.loads(ckpt.with_suffix(".json").read_text())
        venv.episode_batches = int(state["episode_batches"])
        wall_before = float(state.get("wall_seconds", 0.0))
        resumed_from = str(ckpt)
        set_random_seed(cfg.seed + model.num_timesteps)
    else:
        set_random_seed(cfg.seed)
        model = _new_model(cfg, sb3env, venv)
        if cfg.warm_start is not None:
            t_bc = time.perf_counter()
            tkw = teacher_kw if cfg.warm_start == "greedy" else {}
            bc = warm_start(model, venv, teacher_policy(cfg.warm_start, venv.config, **tkw),
                            cfg.warm_start_episodes, cfg.gamma, epochs=cfg.warm_start_epochs,
                            progress=progress, cache=cfg.warm_start_cache)
            bc["seconds"] = time.perf_counter() - t_bc
            bc_info = bc
    segment = len(list((out / "logs").glob("segment_*"))) if (out / "logs").is_dir() else 0
    formats = ["csv"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:  # pragma: no cover
        pass
    model.set_logger(configure(str(out / "logs" / f"segment_{segment:02d}"), formats))

    if bc_info is not None:
        wall_before += time.perf_counter() - t_setup
        atomic_write_json(out / "warm_start.json", bc_info)
    t_start = time.perf_counter()
    start_steps = int(model.num_timesteps)
    env_before = venv.env_seconds  # the warm start's teacher episodes are not PPO's
    cb = _callbacks(cfg, out, venv, progress, t_start, wall_before)
    remaining = cfg.timesteps - model.num_timesteps
    try:
        if remaining > 0:
            model.learn(remaining, callback=cb, reset_num_timesteps=False,
                        log_interval=1, progress_bar=False)
    except KeyboardInterrupt:
        cb.save_checkpoint()
        raise
    finally:
        model.logger.close()  # this segment's progress.csv / event files
    wall = wall_before + time.perf_counter() - t_start
    learn_wall = time.perf_counter() - t_start
    lo, hi = venv.seed_range()
    steps_done = int(model.num_timesteps) - start_steps
    meta = {"algo": cfg.algo, "task": cfg.task, "scheduler": cfg.scheduler,
            "command": cfg.command,
            "policy_spec": venv.spec.to_dict(), "env_arguments": env_kw,
            "shield": cfg.shield, "events": cfg.events, "reference": cfg.reference,
            "advice": cfg.advice, "advice_candidates": cfg.advice_candidates,
            "advice_kwargs": teacher_kw, "teacher_search": search,
            "train_seed": cfg.seed, "warm_start": bc_info,
            "training_seeds": [lo, lo + venv.episode_batches * venv.num_envs],
            "training_seed_range": [lo, hi], "timesteps": int(model.num_timesteps),
            "wall_seconds": wall, "resumed_from": resumed_from, "config": cfg.to_dict(),
            "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg()),
            "torch_threads": cfg.torch_threads,
            # this segment's PPO loop (env plus learner) and the env's part of it
            "steps_per_second": steps_done / max(learn_wall, 1e-9),
            "env_steps_per_second": steps_done / max(venv.env_seconds - env_before, 1e-9),
            "env_share": (venv.env_seconds - env_before) / max(learn_wall, 1e-9),
            "warm_start_seconds": None if bc_info is None else bc_info["seconds"]}
    _atomic_save(model, out / "model.zip")
    atomic_write_json(out / "model.json", meta)
    sb3env.close()
    return TrainResult(out / "model.zip", int(model.num_timesteps), wall, resumed_from)


def _new_model(cfg: TrainConfig, sb3env: Any, venv: TrainingVectorEnv) -> Any:
    """A fresh PPO model of ``cfg``'s scheduler (central MLP or factorized actor)."""
    from stable_baselines3 import PPO

    if cfg.scheduler == "decentralized":
        from .decentralized import FactorizedActorCritic, agent_columns

        cauv_cols, fauv_cols = agent_columns(venv.spec.layout)
        if venv.advice_candidates:
            # FAUV i's actor also reads whether it may start an event now: its own std over
            # the threshold and the CAUV's grant (budget, pace, nobody else away), the
            # grant bit of the CAUV's reply (agents.decentralized); the CAUV's actor reads
            # its own observation only (the greedy's gains use the FAUVs' own covariances)
            first = venv.spec.obs_dim + advice_columns(venv.n_fauvs, True)["eligible"].start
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


def _train_distill(cfg: TrainConfig, out: Path, cfg_path: Path, progress: bool) -> TrainResult:
    """``method="distill"``: :func:`distill` of the teacher into a fresh PPO model, one
    checkpoint per iteration (``num_timesteps``: env steps played so far; the wall time
    counts the teacher's labelling), then ``model.zip``/``model.json`` as :func:`train`."""
    import torch
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    from coopnav_env.vector_env import SB3VecEnv

    t_start, c_start = time.perf_counter(), time.process_time()
    torch.set_num_threads(cfg.torch_threads)
    env_kw = cfg.env_arguments()
    out.mkdir(parents=True, exist_ok=True)
    venv = TrainingVectorEnv(num_envs=cfg.n_envs, train_seed=cfg.seed, shield=cfg.shield,
                             events=cfg.events, reference=None, advice=cfg.advice,
                             advice_candidates=cfg.advice_candidates,
                             advice_kwargs=dict(cfg.teacher_kwargs), **env_kw)
    sb3env = VecMonitor(SB3VecEnv(vector_env=venv))
    atomic_write_json(cfg_path, {**cfg.to_dict(), "env_arguments": env_kw,
                                 "advice_kwargs": dict(cfg.teacher_kwargs)})
    set_random_seed(cfg.seed)
    model = _new_model(cfg, sb3env, venv)
    teacher = teacher_policy(cfg.distill_teacher, venv.config,
                             **(cfg.teacher_kwargs if cfg.distill_teacher == "greedy" else {}))

    def checkpoint(k: int, env_steps: int, rec: dict[str, Any]) -> None:
        model.num_timesteps = env_steps
        p = out / "checkpoints" / f"step_{env_steps:010d}.zip"
        _atomic_save(model, p)
        atomic_write_json(p.with_suffix(".json"), {
            "num_timesteps": env_steps, "episode_batches": venv.episode_batches,
            "wall_seconds": time.perf_counter() - t_start,
            "cpu_seconds": time.process_time() - c_start, "iteration": rec})

    info = distill(model, venv, teacher, iterations=cfg.distill_iterations,
                   first_episodes=cfg.distill_first_episodes, episodes=cfg.distill_episodes,
                   beta=cfg.distill_beta, epochs=cfg.distill_epochs, lr=cfg.distill_lr,
                   batch=cfg.distill_batch, weight_cap=cfg.distill_weight_cap,
                   surface_slots=cfg.distill_surface_slots,
                   surface_labels=cfg.distill_surface_labels,
                   temperature=cfg.distill_temperature, progress=progress,
                   on_iteration=checkpoint)
    wall, cpu = time.perf_counter() - t_start, time.process_time() - c_start
    lo, hi = venv.seed_range()
    steps = info["env_steps"]
    loop = info["teacher_seconds"] + info["env_seconds"] + info["student_seconds"]
    meta = {"algo": cfg.algo, "method": "distill", "task": cfg.task,
            "scheduler": cfg.scheduler, "command": cfg.command,
            "policy_spec": venv.spec.to_dict(), "env_arguments": env_kw,
            "shield": cfg.shield, "events": cfg.events, "reference": None,
            "advice": cfg.advice, "advice_candidates": cfg.advice_candidates,
            "advice_kwargs": dict(cfg.teacher_kwargs),
            "teacher_search": None, "train_seed": cfg.seed, "warm_start": None,
            "distill": info, "training_seeds": [lo, lo + venv.episode_batches * venv.num_envs],
            "training_seed_range": [lo, hi], "timesteps": int(steps),
            "wall_seconds": wall, "cpu_seconds": cpu, "resumed_from": None,
            "config": cfg.to_dict(), "cpu_count": os.cpu_count(),
            "load_average": list(os.getloadavg()), "torch_threads": cfg.torch_threads,
            # the whole loop (teacher labelling, env, student, fits) and the env's part
            "steps_per_second": steps / max(wall, 1e-9),
            "env_steps_per_second": steps / max(info["env_seconds"], 1e-9),
            "env_share": info["env_seconds"] / max(wall, 1e-9),
            "teacher_share": info["teacher_seconds"] / max(wall, 1e-9),
            "collection_seconds": loop, "warm_start_seconds": None}
    _atomic_save(model, out / "model.zip")
    atomic_write_json(out / "model.json", meta)
    sb3env.close()
    return TrainResult(out / "model.zip", int(steps), wall, None)


# --------------------------------------------------------------------------
# using a trained model
# --------------------------------------------------------------------------
def model_meta(path: Path) -> dict[str, Any]:
    """model.json beside the zip, or the run's train_config.json for a checkpoint."""
    for p in (path.with_suffix(".json"), path.parent / "train_config.json",
              path.parent.parent / "train_config.json"):
        if p.is_file():
            meta = json.loads(p.read_text())
            if "policy_spec" in meta or "env_arguments" in meta:
                return meta
    raise ValueError(f"no model config found beside {path} (expected {path.with_suffix('.json')} "
                     f"or a train_config.json of its run)")


class ModelPolicy(Policy):
    """A trained SB3 model as a :class:`agents.base.Policy` (deterministic actions).

    The deterministic action is each component's most likely value, the CAUV's
    among the range targets its action mask allows. The surfacing-event adapter
    and the budget shield are applied as in training (when the model was
    trained with them).
    """

    name = "ppo"
    stateful = True

    def __init__(self, model: Any, env: Any, shield: bool = True, events: bool = False,
                 meta: dict[str, Any] | None = None, advice: bool = False,
                 advice_kwargs: dict[str, Any] | None = None,
                 advice_candidates: bool = False) -> None:
        super().__init__(env)
        self.advice_candidates = bool(advice_candidates)
        self.model = model
        self.advisor = None
        if advice:
            from .evaluation import make_policy

            self.advisor = make_policy("greedy", self.spec, **(advice_kwargs or {}))
        self.shield = bool(shield)
        self.events = SurfacingEvents(self.spec) if events else None
        self.meta = meta or {}
        n = self.spec.n_fauvs
        want = [n + 1] + [2] * n
        got = list(getattr(model.action_space, "nvec", []))
        if got != want:
            raise ValueError(f"the model's action space {got} does not fit the env "
                             f"(MultiDiscrete({want}) for n_fauvs={n})")

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        import torch

        x = obs if self.advisor is None else \
            np.concatenate([obs, advice_features(self.advisor, obs, self.advice_candidates)],
                           axis=1)
        # one intra-op thread: for networks this small, more threads only add overhead
        # (about 8x slower per call on 2 busy cores)
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.no_grad():
                dist = self.model.policy.get_distribution(torch.as_tensor(x,
                                                                          dtype=torch.float32))
                logits = [d.logits.numpy() for d in dist.distribution]
        finally:
            torch.set_num_threads(threads)
        # the deterministic action (each component's mode), the CAUV's among the range
        # targets its mask allows (a FAUV in transit cannot be ranged; silence always can)
        cauv = logits[0].copy()
        cauv[:, 1:][self.layout.in_transit(obs)] = -np.inf
        a = np.stack([cauv.argmax(axis=1)] + [lg.argmax(axis=1) for lg in logits[1:]], axis=1)
        a = a.astype(np.int64)
        if self.events is not None:
            return self.events(obs, a)
        return shield_surfacing(obs, a, self.spec) if self.shield else a

    def reset(self, seed: int | None = None) -> None:
        if self.events is not None:
            self.events.reset()
        if self.advisor is not None:
            self.advisor.reset(seed)


def env_arguments_of(meta: dict[str, Any]) -> dict[str, Any]:
    kw = dict(meta.get("env_arguments", {}))
    b = kw.get("surfacing_budget")
    if isinstance(b, str) or b is None:
        kw["surfacing_budget"] = math.inf if b in (None, "inf", "Infinity") else float(b)
    return kw


def load_policy(path: str | Path, env: Any = None) -> ModelPolicy:
    """Load ``path`` (a ``model.zip`` or a checkpoint) with its config.

    ``env`` (optional): the env the policy will act in; by default the env the
    model was trained in (its config).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"policy model {str(path)!r} not found")
    meta = model_meta(path)
    from stable_baselines3 import PPO

    model = PPO.load(str(path), device="cpu")
    spec_src = env if env is not None else env_arguments_of(meta)
    pol = ModelPolicy(model, spec_src, shield=meta.get("shield", True),
                      events=meta.get("events", False), meta=meta,
                      advice=bool(meta.get("advice", False)),
                      advice_candidates=bool(meta.get("advice_candidates", False)),
                      advice_kwargs=meta.get("advice_kwargs") or {})
    pol.name = str(path)
    return pol


def training_seed_range(meta: dict[str, Any]) -> tuple[int, int] | None:
    r = meta.get("training_seed_range")
    if r is None and "seed" in meta:
        lo = int(meta["seed"]) * SEED_STRIDE
        return lo, lo + SEED_STRIDE
    return (int(r[0]), int(r[1])) if r is not None else None


# --------------------------------------------------------------------------
# per-task training configs and the shipped models
# --------------------------------------------------------------------------
#: one TOML file per task id (``Spread-v1.toml``), sections ``[central]`` and ``[decentralized]``
CONFIG_DIR = Path(__file__).parent / "train_configs"
#: the shipped models: ``pretrained/<Name>-v<k>/model.zip`` (central) and
#: ``decentralized.zip`` (decentralized), each with its ``.json``
PRETRAINED_DIR = Path(__file__).parent / "pretrained"
PRETRAINED = {"pretrained": "central", "pretrained-decentralized": "decentralized"}
_MODEL_FILE = {"central": "model.zip", "decentralized": "decentralized.zip"}


def _task_file_stem(task: Any) -> str:
    from coopnav_env.tasks import get_task

    return get_task(task).id.split("/", 1)[1]


def train_config_path(task: Any) -> Path:
    """``agents/train_configs/<Name>-v<k>.toml`` of ``task`` (a task id or Task)."""
    return CONFIG_DIR / f"{_task_file_stem(task)}.toml"


def task_train_config(task: Any, scheduler: str = "central",
                      method: str | None = None) -> dict[str, Any]:
    """The :class:`TrainConfig` fields of ``task``'s config file for ``scheduler`` (the
    ``[scheduler]`` table; ``{}`` when the file or the table does not exist).

    ``method`` (default: the table's ``method``, else ``"ppo"``): with ``"distill"`` the
    table's ``[scheduler.distill]`` sub-table overrides its keys; with ``"ppo"`` the
    sub-table is left out.

    Raises
    ------
    ValueError
        For a key that is not a :class:`TrainConfig` field (naming the allowed ones).
    """
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    from dataclasses import fields

    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler must be one of {', '.join(SCHEDULERS)}, got "
                         f"{scheduler!r}")
    if method is not None and method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    p = train_config_path(task)
    if not p.is_file():
        return {} if method is None else {"method": method}
    doc = tomllib.loads(p.read_text())
    table = dict(doc.get(scheduler, {}))
    sub = table.pop("distill", {})
    allowed = {f.name for f in fields(TrainConfig)} - {"out", "task", "scheduler", "command"}
    for name, t in ((f"[{scheduler}]", table), (f"[{scheduler}.distill]", sub)):
        bad = sorted(set(t) - allowed)
        if bad:
            raise ValueError(f"{p}: {name} {', '.join(bad)} not allowed; allowed keys: "
                             f"{', '.join(sorted(allowed))}")
    method = method or table.get("method", "ppo")
    if method not in METHODS:
        raise ValueError(f"{p}: [{scheduler}] method must be one of {', '.join(METHODS)}, "
                         f"got {method!r}")
    if method == "distill":
        table.update(sub)
    table["method"] = method
    return table


def pretrained_path(task: Any, scheduler: str = "central") -> Path:
    """The shipped model of ``task`` (``scheduler`` central or decentralized).

    Raises
    ------
    ValueError
        If the task has no shipped model of that kind (naming the tasks that have).
    """
    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler must be one of {', '.join(SCHEDULERS)}, got "
                         f"{scheduler!r}")
    p = PRETRAINED_DIR / _task_file_stem(task) / _MODEL_FILE[scheduler]
    if not p.is_file():
        have = sorted(d.name for d in PRETRAINED_DIR.glob("*")
                      if (d / _MODEL_FILE[scheduler]).is_file())
        raise ValueError(f"no pretrained {scheduler} model for task {task!r}; tasks with "
                         f"one: {', '.join(have) or 'none'}")
    return p
