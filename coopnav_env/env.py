r"""PettingZoo parallel environment: an AUV team that schedules acoustic ranging and GPS surfacing.

## Description

A team of autonomous underwater vehicles localizes itself cooperatively, as in
the seed paper (Sections III-IV): one *CAUV* (vehicle 0, the central processor,
always submerged) runs the cooperative filter, and ``n`` *FAUVs* (vehicles
1..n) dead-reckon and, when the CAUV ranges them over the acoustic modem, send
it their pose and covariance. Every vehicle runs the estimator chosen with
``estimator=`` (``prediction``, ``alg1``, ``alg2``, ``cekf``, ``ci``, ...: any
name in :func:`estimators.available`). The agents decide *who talks when* and
*who surfaces when*:

* the CAUV picks, in every acoustic slot, which FAUV to range (or silence),
* each FAUV decides whether to stay at depth or to go up for GPS fixes
  (ascending takes ``gps.ascent_time`` s, diving back ``gps.descent_time`` s:
  ``surface_time`` / ``dive_time``, or ``depth / vertical_speed``; fixes arrive
  every ``gps.period`` s while at the surface, after ``gps.acquisition_time``).

One environment step is one TDMA slot of ``observation_time`` seconds (default
5 s, i.e. 50 simulator sub-steps of ``dt`` = 0.1 s). The simulator core
(:class:`coopnav_env.world.World`) produces the truth, the dead-reckoning
measurements, the one-way-travel-time range with its propagation delay, and the
GPS fixes; the estimator (driven by :func:`estimators.drive_block`) turns them
into beliefs. **Observations are estimator outputs, never truth**; the truth
enters only the reward (``reward_mode="error"``), the rendering and the
diagnostic ``infos`` keys listed below.

Agents: ``"cauv"``, ``"fauv_1"`` .. ``"fauv_n"`` (``n = n_fauvs``, default 3).

## Action Space

| Agent     | Space               | Meaning                                               |
|-----------|---------------------|-------------------------------------------------------|
| `cauv`    | `Discrete(n + 1)`   | 0: silence in this slot; i: range FAUV i (1..n)       |
| `fauv_i`  | `Discrete(2)`       | 0: stay at / dive to depth; 1: go to / stay at surface |

Actions may be Python ints, numpy integer scalars or 0-d integer arrays. An
unknown agent, a missing live agent, a value out of range, a non-integer
(float, bool, string) or a non-scalar array raises ``ValueError`` naming the
agent and the allowed values, *before* anything changes: the env stays usable.

**Action masks.** ``infos[agent]["action_mask"]`` (``int8``, 1 = allowed) is
provided by default (the PettingZoo convention ``api_test`` and
``parallel_seed_test`` read); with ``action_masks="observation"`` each
observation is additionally a dict ``{"observation": Box, "action_mask": Box}``
(the convention of PettingZoo's classic envs), and with
``action_masks="observation_only"`` the masks are in that dict only, not in the
infos (for wrappers that pad or stack the infos). Masked entries:

* `cauv` action i is masked while FAUV i is *in transit* (ascending or diving)
  at the start of the slot: a vehicle changing depth cannot hold an acoustic
  exchange. (Silence is always allowed.)
* `fauv_i` action 1 is masked once the team's ``surfacing_budget``
  (vehicle-seconds away from depth per episode, default unlimited) is used up.

A masked action is a documented **no-op**, not an error: a masked range
target is replaced by silence, a masked surfacing command by "stay at / dive
to depth"; ``infos[agent]["invalid_action"]`` is then True.

## Observation Space

`Box(float32)` with finite bounds, every entry scaled to order one and clipped.
Each vehicle first observes its *own* block of 8 features (from its own
filter):

| Num | Observation                                  | Scale             | Min | Max |
|-----|----------------------------------------------|-------------------|-----|-----|
| 0   | own position std sqrt(P_xx + P_yy)           | / 10 m            | 0   | 10  |
| 1   | own heading std sqrt(P_thth)                 | / 0.1 rad         | 0   | 10  |
| 2   | time since own last GPS fix (start = a fix)  | / 100 s           | 0   | 10  |
| 3   | time since own last delivered range          | / 100 s           | 0   | 10  |
| 4   | at the surface (GPS available) at slot end   | flag              | 0   | 1   |
| 5   | in transit (ascending / diving) at slot end  | flag              | 0   | 1   |
| 6   | mission time remaining                       | fraction          | 0   | 1   |
| 7   | team surfacing budget remaining              | fraction (1 = unlimited) | 0 | 1 |

``fauv_i`` observes this block only (shape ``(8,)``). ``cauv`` observes its
block followed by its table about every FAUV i = 1..n (shape ``(8 + 3 n,)``):

| Num       | Observation (FAUV i)                                   | Scale   | Min | Max |
|-----------|--------------------------------------------------------|---------|-----|-----|
| 8 + 3(i-1)     | FAUV i position std at the last exchange (see below) | / 10 m  | 0 | 10 |
| 8 + 3(i-1) + 1 | time since the last delivered range with FAUV i      | / 100 s | 0 | 10 |
| 8 + 3(i-1) + 2 | last measured range to FAUV i (0 before any)          | / 100 m | 0 | 10 |

The table entry "position std at the last exchange" is FAUV i's own belief at
the end of the slot of its last delivered exchange: for estimators that send
messages it is what the CAUV received and (Alg1/Alg2) sent back; with
``prediction`` (no messages) it keeps the initial value. A non-finite belief
raises ``FloatingPointError`` instead of being hidden by the clipping.

### Observations v1 (the tasks of :mod:`coopnav_env.tasks`)

An env built with ``task=`` (e.g. ``parallel_env(task="coopnav/Spread-v1")``)
observes the **v1** features, which add the geometry a range schedule needs (a
range informs only along the line of sight). Every vehicle's own block (11
features, from its own filter; scales: ``pos_scale`` m, ``time_scale`` s):

| Feature                  | Observation                                  | Min | Max |
|--------------------------|----------------------------------------------|-----|-----|
| `position_std`           | own position std sqrt(P_xx + P_yy)           | 0   | 10  |
| `cov_sx`, `cov_sy`       | own position std along east, north           | 0   | 10  |
| `cov_rho`                | own position correlation (P_xy / sx sy)      | -1  | 1   |
| `heading_std`            | own heading std (/ 0.1 rad)                  | 0   | 10  |
| `time_since_fix`         | time since own last GPS fix (start = a fix)  | 0   | 10  |
| `time_since_range`       | time since own last delivered range          | 0   | 10  |
| `surfaced`, `in_transit` | at the surface / ascending or diving (flags) | 0   | 1   |
| `time_remaining`         | mission time remaining (fraction)            | 0   | 1   |
| `budget_remaining`       | team surfacing budget remaining (fraction)   | 0   | 1   |

and the CAUV's table about each FAUV i (9 features; ``range_scale`` m):

| Feature                  | Observation (FAUV i)                              | Min   | Max  |
|--------------------------|---------------------------------------------------|-------|------|
| `position_std`           | its position std at the last exchange (report)    | 0     | 10   |
| `report_sx`, `report_sy` | its reported std along east, north                | 0     | 10   |
| `report_rho`             | its reported position correlation                 | -1    | 1    |
| `time_since_contact`     | age of that report (since the last range)         | 0     | 10   |
| `last_range`             | last measured range (0 before any)                | 0     | 10   |
| `rel_x`, `rel_y`         | reported position minus the CAUV's estimate (E/N) | -10   | 10   |
| `p_deliver`              | delivery probability at that estimated distance   | 0     | 1    |

``rel_x``/``rel_y`` are in the east-north navigation frame every filter shares;
``p_deliver`` is ``acoustic.delivery_probability`` of the task's channel model.
Every entry comes from estimator beliefs and schedule state, never the truth.
Names are ``cauv.position_std``, ``cauv.fauv_2.rel_x``, ``fauv_1.surfaced``, ...;
the scales come from the task (``pos_scale``, ``time_scale``, ``range_scale``).
:class:`coopnav_env.observation.ObservationSpec` (``env.config.obs_spec``) is the
one place that knows the layout: policies read features by name through it
(``spec.table(obs, "rel_x")``, ``spec.own(obs, "surfaced")``), and
``spec.describe()`` prints the table for any team size.

``state()`` (for centralized critics) is the concatenation of all agents'
observations in the order ``cauv, fauv_1, .., fauv_n`` (shape ``(8 + 11 n,)`` in v0,
``state_space``): estimator beliefs and schedule state only, **no truth**. It
equals the flat observation of :class:`coopnav_env.wrappers.SchedulingEnv`.

## Rewards

One team reward, identical for every agent (a Python float), in **metres per
step** (slot)::

    r = - e - surfacing_cost * S

* ``reward_mode="error"`` (default): ``e`` is the CAUV's *true* position error
  ``||p - p_hat||`` averaged over the slot's sub-steps 1..T (the paper's eq. 7
  restricted to the slot; over an episode the mean of ``-r`` is the eq. 7
  error), or with ``team_reward=True`` its mean over all vehicles.
* ``reward_mode="uncertainty"``: ``e`` uses the estimator's covariance only,
  ``sqrt(P_xx + P_yy)`` of the CAUV's belief at the slot end (team: mean over
  vehicles); no truth is involved.
* ``S`` is the vehicle-seconds spent away from depth in the slot (ascending,
  at the surface, diving; ``block.surface_seconds`` summed over vehicles), and
  ``surfacing_cost`` (default 0.01) is in metres per vehicle-second.

With the defaults and no cooperation the CAUV error is a few metres (3.2 m
mean over 600 s with prediction only), so an episode return is of the order
of -120 steps x a few metres.

## Starting State

Vehicles start at the mission's nominal poses (``mission.kind``, default the
paper's Fig. 2 layout: CAUV lawnmower survey at 1 m/s, FAUVs on circles at
0.2 m/s) perturbed uniformly within ``initial.area`` (50 m) with random
headings; beliefs start from a surface fix of accuracy
``initial.belief_pos_std`` (default exact, as in the paper). All vehicles are at
depth; times since the last fix/range are 0.

## Episode End

No termination. All agents are truncated after ``mission_time`` seconds
(default 600 s = 120 steps); the ``agents`` list is then empty (PettingZoo
convention) and ``step`` raises until ``reset``.

## Arguments

``parallel_env(**config)`` / ``CoopNavParallelEnv(**config)``:

| Argument            | Default     | Allowed                                                  |
|---------------------|-------------|----------------------------------------------------------|
| `n_fauvs`           | 3 (or scenario.n_auvs - 1) | integer in [1, 63]                         |
| `estimator`         | `"alg2"`    | any name in `estimators.available()`                     |
| `observation_time`  | 5.0 (or scenario's) | slot length (s), multiple of `dt`, > guard_time  |
| `mission_time`      | 600.0 (or scenario's duration) | positive multiple of `observation_time` |
| `reward_mode`       | `"error"`   | `"error"` (truth), `"uncertainty"` (covariance only)     |
| `team_reward`       | False       | bool: average the error over all vehicles                |
| `surfacing_cost`    | 0.01        | >= 0, metres per vehicle-second away from depth          |
| `surfacing_budget`  | inf         | > 0 vehicle-seconds per episode for the whole team       |
| `action_masks`      | `"info"`    | `"info"`, `"observation"` (+ a Dict), `"observation_only"` |
| `truth_infos`       | None        | bool: truth keys in the infos (None: on v0 only)         |
| `render_mode`       | None        | None, `"rgb_array"`, `"human"` (both need matplotlib)    |
| `scenario`          | None        | None (preset `"default"`), preset name, ScenarioConfig |
| `**overrides`       |             | scenario fields, nested: `acoustic__packet_loss=0.1`  |

``acoustic.schedule`` and ``gps.schedule`` are always set to ``"external"``
(the actions decide); ``n_auvs``, ``duration`` and the schedules cannot be
overridden (use ``n_fauvs`` / ``mission_time``). Every bad argument raises
``ValueError`` naming it and its allowed values. ``reset(seed=s)`` makes the
episode bit-identical; ``reset()`` without a seed draws the next episode's seed
from the env's own ``np_random`` (seeded by the last seeded reset).

Info keys (per agent, every step): ``action_mask``, ``invalid_action``,
``range_delivered`` (this slot's exchange reached the CAUV), ``surfaced``,
``position_std_m`` (own belief), and on ``coopnav/coopnav_v0`` (or with
``truth_infos=True``) the **truth-based evaluation keys** ``cauv_error_m`` (CAUV
true error over the slot, m) and ``position_error_m`` (this vehicle's true error
over the slot, m). Policies must not use them as inputs: on the v1 tasks they
are kept out of the per-agent infos by default, where MARL libraries copy infos
beside the observations; read them with :meth:`CoopNavParallelEnv.truth_metrics`
(evaluation only).

``metadata["name"]`` and ``str(env)`` name the task (``spread_v1``; ``coopnav_v0``
without a task); ``metadata["render_modes"]`` lists the modes that can work in
this installation (none without matplotlib).

```python
>>> from coopnav_env import parallel_env
>>> env = parallel_env(n_fauvs=3, estimator="prediction")
>>> obs, infos = env.reset(seed=0)
>>> obs["cauv"].shape, obs["fauv_1"].shape
((17,), (8,))
>>> actions = {"cauv": 1, "fauv_1": 0, "fauv_2": 0, "fauv_3": 1}
>>> obs, rewards, terms, truncs, infos = env.step(actions)
>>> isinstance(rewards["cauv"], float)
True

```

Registered as ``"coopnav/coopnav_v0"`` in PettingZoo's registries
(``pettingzoo.make("parallel", "coopnav/coopnav_v0")``; ``"aec"`` gives the AEC view
:func:`coopnav_env.env.env`, PettingZoo's ``parallel_to_aec`` conversion whose ``step``
checks each agent's action at its own turn, before anything changes). The single-agent
central scheduler for SB3 is
:class:`coopnav_env.wrappers.SchedulingEnv` (``gymnasium.make("coopnav/Scheduling-v0")``)
and the batched version :class:`coopnav_env.vector_env.CoopNavVectorEnv`.

## Version History

* v0: initial version (coopnav 0.1); ``coopnav/coopnav_v0`` and
  ``coopnav/Scheduling-v0`` keep it, bit for bit.
* v1: the task suite (``coopnav tasks``; ``coopnav/<Task>-v1`` in Gymnasium,
  ``coopnav/<task>_v1`` in PettingZoo) with the v1 observations above; the
  truth-based keys left the per-agent infos (``truth_infos``, ``truth_metrics()``;
  observations and rewards unchanged).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .config import ScenarioConfig
from .core import Core
from .env_config import (
    REWARD_MODES,
    EnvConfig,
    check_seed,
    episode_seed,
    make_env_config,
    one_of,
    render_modes,
)
from .render import EnvRenderer
from .views import BeliefView, CoreSnapshot, PrivilegedView

__all__ = ["CoopNavParallelEnv", "CoopNavAECEnv", "parallel_env", "env", "EnvConfig",
           "make_env_config", "episode_seed", "check_seed", "render_modes", "one_of",
           "REWARD_MODES", "Core", "CoreSnapshot", "BeliefView", "PrivilegedView"]


# --------------------------------------------------------------------------
# the PettingZoo parallel env
# --------------------------------------------------------------------------
def _as_action(value: Any, agent: str, k: int, meaning: str) -> int:
    """A validated integer action in [0, k) (Python int, numpy integer or 0-d integer array)."""
    if type(value) is int and 0 <= value < k:  # the common case, checked first
        return value
    v = value
    if isinstance(v, np.ndarray) and v.shape == () and np.issubdtype(v.dtype, np.integer):
        v = v.item()
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"action for {agent!r} must be an integer in [0, {k - 1}] ({meaning}), "
                         f"got {value!r} of type {type(value).__name__}")
    if not 0 <= v < k:
        raise ValueError(f"action for {agent!r} must be an integer in [0, {k - 1}] ({meaning}), "
                         f"got {int(v)}")
    return int(v)


class CoopNavParallelEnv(ParallelEnv):
    """PettingZoo ``ParallelEnv`` for cooperative AUV localization (see the module docstring).

    ``truth_infos`` (None: True on v0, False on the v1 tasks) keeps the truth-based keys
    ``cauv_error_m`` and ``position_error_m`` in the per-agent infos;
    :meth:`truth_metrics` reads them either way (evaluation only).
    """

    metadata = {"render_modes": render_modes(), "render_fps": 4, "name": "coopnav_v0",
                "is_parallelizable": True}

    def __init__(self, truth_infos: bool | None = None, **config: Any) -> None:
        self.config = make_env_config(**config)
        if truth_infos is None:
            truth_infos = self.config.task is None
        if not isinstance(truth_infos, (bool, np.bool_)):
            raise ValueError(f"truth_infos must be None, True or False, got {truth_infos!r}")
        self.truth_infos = bool(truth_infos)
        task = self.config.task
        # per task: loggers label runs by metadata["name"] and str(env)
        self.metadata = dict(type(self).metadata,
                             name="coopnav_v0" if task is None else
                             task.pettingzoo_id.split("/", 1)[1])
        self.render_mode = self.config.render_mode
        n = self.n_fauvs = self.config.n_fauvs
        self.possible_agents = ["cauv"] + [f"fauv_{i}" for i in range(1, n + 1)]
        self.agents: list[str] = []
        self._core = Core(self.config, 1, record=(0,) if self.render_mode else ())
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._cauv_meaning = f"0 = silence, i = range fauv_i for i in 1..{n}"
        self._fauv_meaning = "0 = stay at depth, 1 = surface"
        self._plain, self._binary = frozenset((int,)), frozenset((0, 1))  # ``_parse``
        self._masks_in_obs = self.config.action_masks in ("observation", "observation_only")
        self._masks_in_infos = self.config.action_masks != "observation_only"
        spec = self._core.spec
        self._slices = [(a, spec.agent_slice(a)) for a in self.possible_agents]
        # every agent gets its own space objects (seeding one must not seed another)
        self._obs_spaces = {a: self._make_obs_space(a) for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(n + 1 if a == "cauv" else 2)
                            for a in self.possible_agents}
        self.state_space = spaces.Box(self._core.flat_low(), self._core.flat_high(),
                                      dtype=np.float32)
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._renderer = EnvRenderer(self.render_mode, self.metadata["render_fps"],
                                     " to parallel_env()")

    # ------------------------------------------------------------------ spaces
    def _make_obs_space(self, agent: str) -> spaces.Space:
        n = self.n_fauvs
        low, high = self._core.spec.agent_bounds(agent)
        box = spaces.Box(low.copy(), high.copy(), dtype=np.float32)
        if not self._masks_in_obs:
            return box
        k = n + 1 if agent == "cauv" else 2
        return spaces.Dict({"observation": box, "action_mask": spaces.Box(0, 1, (k,), np.int8)})

    def observation_space(self, agent: str) -> spaces.Space:
        return self._space(self._obs_spaces, agent)

    def action_space(self, agent: str) -> spaces.Space:
        return self._space(self._act_spaces, agent)

    def _space(self, spaces_of: dict[str, spaces.Space], agent: str) -> spaces.Space:
        if isinstance(agent, str) and agent in spaces_of:
            return spaces_of[agent]
        raise ValueError(f"unknown agent {agent!r}; agents are {', '.join(self.possible_agents)}")

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (draws the seeds of unseeded episodes)."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @property
    def scenario(self) -> ScenarioConfig:
        """The scenario actually simulated (schedules external, n_auvs = n_fauvs + 1)."""
        return self.config.scenario

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options`` is accepted and ignored (no options are defined)."""
        seed = check_seed(seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {options!r}")
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._core.reset([episode_seed(self.np_random, seed)])
        self.agents = self.possible_agents[:]
        obs = self._observations()
        infos = self._infos()
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict[str, Any]):
        """Advance one acoustic slot; see the module docstring for actions and masks."""
        if not self.agents:
            raise RuntimeError("no live agents: call reset() (the episode is over or was "
                               "never started)")
        target, surface = self._parse(actions)
        core = self._core
        core.step(target, surface)
        agents = self.agents
        obs = self._observations()
        rewards = dict.fromkeys(agents, core.reward.item())
        trunc = core.truncated
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, trunc)
        infos = self._infos()
        if trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _parse(self, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        """The actions as the core's (1,) target and (1, n) surfacing arrays (fresh: the
        core may keep them)."""
        if type(actions) is dict and len(actions) == len(self.possible_agents):
            try:  # the common case: every agent, plain ints in range
                vals = [actions[a] for a in self.possible_agents]
            except KeyError:
                vals = None
            if vals is not None and self._plain.issuperset(map(type, vals)) and \
                    0 <= vals[0] <= self.n_fauvs and self._binary.issuperset(vals[1:]):
                return np.array(vals[:1], np.int64), np.array([vals[1:]], bool)
        target, surface = self._parse_checked(actions)
        return np.array([target], np.int64), surface

    def _parse_checked(self, actions: Any) -> tuple[int, np.ndarray]:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: action}} for the agents "
                             f"{', '.join(self.agents)}, got {type(actions).__name__}")
        for a in actions:
            if a not in self._index:
                raise ValueError(f"unknown agent {a!r} in actions; agents are "
                                 f"{', '.join(self.possible_agents)}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing action for agent(s) {', '.join(missing)}: every live "
                             f"agent must act every step (agents: {', '.join(self.agents)})")
        target = self.check_action("cauv", actions["cauv"])
        surface = np.array([[self.check_action(a, actions[a]) == 1
                             for a in self.possible_agents[1:]]], bool)
        return target, surface

    def check_action(self, agent: str, action: Any) -> int:
        """``action`` of ``agent`` as a validated int, or ``ValueError`` naming the agent and
        the allowed values (nothing changes: the AEC view checks each step with it)."""
        if agent == "cauv":
            return _as_action(action, "cauv", self.n_fauvs + 1, self._cauv_meaning)
        self._space(self._act_spaces, agent)  # an unknown agent: ValueError
        return _as_action(action, agent, 2, self._fauv_meaning)

    def _observations(self) -> dict[str, Any]:
        core = self._core
        flat = core.obs[0]
        obs = {a: flat[sl] for a, sl in self._slices}
        if self._masks_in_obs:
            cm, fm = core.cauv_mask[0], core.fauv_mask[0]
            obs = {a: {"observation": o, "action_mask": (cm if a == "cauv" else fm[i - 1]).copy()}
                   for i, (a, o) in enumerate(obs.items())}
        return obs

    def _infos(self) -> dict[str, dict[str, Any]]:
        core = self._core
        std = core.pos_std[0].tolist()
        ranged = [False] * len(std)
        if core.delivered[0]:
            ranged[0] = ranged[core.target.item()] = True
        infos = {a: {"invalid_action": inv, "range_delivered": r, "surfaced": su,
                     "position_std_m": sd}
                 for a, inv, r, su, sd in zip(self.possible_agents,
                                              core.invalid_cauv.tolist() +
                                              core.invalid_fauv[0].tolist(),
                                              ranged, core.surfaced[0].tolist(), std)}
        if self._masks_in_infos:
            fm = core.fauv_mask[0].copy()  # (rows by index: cheaper than iterating)
            masks = [core.cauv_mask[0].copy()] + [fm[i] for i in range(self.n_fauvs)]
            for info, m in zip(infos.values(), masks):
                info["action_mask"] = m
        if self.truth_infos:
            err = core.err[0].tolist()
            for info, e in zip(infos.values(), err):
                info["cauv_error_m"] = err[0]
                info["position_error_m"] = e
        return infos

    def belief_view(self) -> BeliefView:
        """The truth-free view every policy can decide from (a batch of one copy:
        ``policy.act(env.belief_view())[0]`` is the flat action, the CAUV's target then
        each FAUV's command; :class:`~coopnav_env.views.BeliefView`)."""
        if not self.agents:
            raise RuntimeError("no live agents: call reset() before belief_view()")
        return self._core.belief_view()

    def truth_metrics(self) -> dict[str, Any]:
        """The last slot's truth-based metrics (evaluation only, never a policy input):
        ``cauv_error_m`` (the CAUV's true error over the slot, m), ``team_error_m`` (its
        mean over vehicles) and ``position_error_m`` ({agent: m})."""
        if self._core.world is None:
            raise RuntimeError("call reset() before truth_metrics()")
        err = self._core.err[0].tolist()
        return {"cauv_error_m": err[0], "team_error_m": float(np.mean(err)),
                "position_error_m": dict(zip(self.possible_agents, err))}

    def state(self) -> np.ndarray:
        """Global state for centralized critics: all observations concatenated (no truth)."""
        if self._core.world is None:
            raise RuntimeError("call reset() before state()")
        return self._core.obs[0].copy()

    def render(self):
        """rgb_array: uint8 (H, W, 3) frame; human: draw in a matplotlib window (None)."""
        return self._renderer.render(self._core)

    def close(self) -> None:
        self._renderer.close()

    def __str__(self) -> str:
        return self.metadata["name"]


def parallel_env(**config: Any) -> CoopNavParallelEnv:
    """Create the PettingZoo parallel env (arguments: see :mod:`coopnav_env.env`)."""
    return CoopNavParallelEnv(**config)


class CoopNavAECEnv(parallel_to_aec_wrapper):
    """The AEC view of :class:`CoopNavParallelEnv` (PettingZoo's ``parallel_to_aec``
    conversion) whose ``step`` checks the acting agent's action *before* anything changes:
    a bad action raises ``ValueError`` at that agent's turn (not at the last agent's,
    where the parallel step runs), the turn stays with it and the env stays usable."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            action = self.env.check_action(agent, action)
        super().step(action)


def env(**config: Any) -> OrderEnforcingWrapper:
    """The AEC version: :class:`CoopNavAECEnv` over ``parallel_env(**config)``, wrapped as
    PettingZoo's ``parallel_to_aec`` wraps it (order enforcing: ``step`` before ``reset``
    is an error)."""
    return OrderEnforcingWrapper(CoopNavAECEnv(parallel_env(**config)))
