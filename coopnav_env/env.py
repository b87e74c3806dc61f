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

import dataclasses
import importlib.util
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from estimators import available, drive_block
from estimators.events import GpsEvent, RangeEvent
from estimators.validation import integer

from .config import PRESETS, ScenarioConfig, preset
from .contacts import NO_EXCHANGES, apply_masks, record_slot
from .observation import ObservationSpec, ObservationState, make_spec
from .render import EnvRenderer, Trail
from .rng import episode_keys
from .runner import estimator_from_config
from .views import BeliefView, CoreSnapshot, PrivilegedView
from .world import World

__all__ = ["CoopNavParallelEnv", "CoopNavAECEnv", "parallel_env", "env", "EnvConfig",
           "make_env_config", "episode_seed", "render_modes", "one_of", "Core",
           "CoreSnapshot", "BeliefView", "PrivilegedView"]

REWARD_MODES = ("error", "uncertainty")
MASK_MODES = ("info", "observation", "observation_only")
RENDER_MODES = (None, "rgb_array", "human")


def one_of(name: str, value: Any, allowed: Sequence[Any]) -> Any:
    """``value`` if it is one of ``allowed``, else ``ValueError`` naming ``name`` and them."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, "
                         f"got {value!r}")
    return value


def render_modes() -> list[str]:
    """The render modes that can work here: both need matplotlib (``coopnav[plot]``)."""
    return ["human", "rgb_array"] if importlib.util.find_spec("matplotlib") else []
_ENV_ARGS = ("n_fauvs", "estimator", "observation_time", "mission_time", "reward_mode",
             "team_reward", "surfacing_cost", "surfacing_budget", "action_masks", "render_mode",
             "scenario", "task")
_FORCED = {"n_auvs": "n_fauvs", "duration": "mission_time",
           "acoustic__schedule": "the actions (always 'external')",
           "gps__schedule": "the actions (always 'external')"}


# --------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class EnvConfig:
    """Validated arguments of the environments (built by :func:`make_env_config`)."""

    scenario: ScenarioConfig
    n_fauvs: int
    estimator: str
    reward_mode: str
    team_reward: bool
    surfacing_cost: float
    surfacing_budget: float
    action_masks: str
    render_mode: str | None
    #: the task these settings come from (None: the v0 env of the arguments)
    task: Any = None

    @property
    def observation(self) -> str:
        """Observation spec version: the task's, else ``"v0"``."""
        return "v0" if self.task is None else self.task.observation

    @property
    def obs_spec(self) -> ObservationSpec:
        """The observation spec of these settings (the one place that knows the layout)."""
        spec = self.__dict__.get("_spec")
        if spec is None:
            t = self.task
            scales = {} if t is None else {"pos_scale": t.pos_scale,
                                           "time_scale": t.time_scale,
                                           "range_scale": t.range_scale}
            spec = make_spec(self.observation, self.n_fauvs, self.max_steps,
                             self.scenario.duration, self.surfacing_budget, **scales)
            object.__setattr__(self, "_spec", spec)
        return spec

    @property
    def max_steps(self) -> int:
        """Steps (slots) per episode."""
        return int(round(self.scenario.duration / self.scenario.observation_time))

    @property
    def observation_time(self) -> float:
        return self.scenario.observation_time

    @property
    def mission_time(self) -> float:
        return self.scenario.duration


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
        x, (bool, np.bool_))


def _positive(name: str, value: Any, allow_inf: bool = False, allow_zero: bool = False) -> float:
    ok = _is_number(value) and not math.isnan(value) and (allow_inf or math.isfinite(value))
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        rng = "[0, " if allow_zero else "(0, "
        rng += "inf]" if allow_inf else "inf)"
        raise ValueError(f"{name} must be a number in {rng}, got {value!r}")
    return float(value)


def make_env_config(*, task: Any = None, n_fauvs: int | None = None,
                    estimator: str | None = None, observation_time: float | None = None,
                    mission_time: float | None = None, reward_mode: str | None = None,
                    team_reward: bool | None = None, surfacing_cost: float | None = None,
                    surfacing_budget: float | None = None, action_masks: str = "info",
                    render_mode: str | None = None, scenario: ScenarioConfig | str | None = None,
                    **overrides: Any) -> EnvConfig:
    """Validate the environment arguments (see the module docstring) and build the scenario.

    With ``task`` (an id such as ``"coopnav/Spread-v1"`` or a
    :class:`coopnav_env.tasks.Task`) the task gives the scenario, estimator,
    budget, reward and observation spec; the other arguments, where given,
    override its values (the observation spec stays the task's). Arguments left
    at None take the v0 defaults: estimator ``"alg2"``, reward ``"error"``, no
    team reward, surfacing cost 0.01, unlimited budget.

    Raises
    ------
    ValueError
        Naming the bad argument and its allowed values.
    """
    task_obj = None
    if task is not None:
        from .tasks import get_task

        task_obj = get_task(task)
        if scenario is not None:
            raise ValueError("pass either task or scenario, not both (a task fixes its "
                             "scenario; override its fields as keyword arguments)")
        scenario = task_obj.scenario
        defaults = task_obj.env_arguments()
    else:
        defaults = {"estimator": "alg2", "reward_mode": "error", "team_reward": False,
                    "surfacing_cost": 0.01, "surfacing_budget": math.inf}
    estimator = defaults["estimator"] if estimator is None else estimator
    reward_mode = defaults["reward_mode"] if reward_mode is None else reward_mode
    team_reward = defaults["team_reward"] if team_reward is None else team_reward
    surfacing_cost = defaults["surfacing_cost"] if surfacing_cost is None else surfacing_cost
    surfacing_budget = defaults["surfacing_budget"] if surfacing_budget is None \
        else surfacing_budget
    # ---- the scenario
    if scenario is None:
        base = preset("default")
    elif isinstance(scenario, str):
        if scenario not in PRESETS:
            raise ValueError(f"scenario must be None, a ScenarioConfig or one of the presets "
                             f"{', '.join(map(repr, sorted(PRESETS)))}, got {scenario!r}")
        base = preset(scenario)
    elif isinstance(scenario, ScenarioConfig):
        base = scenario
    else:
        raise ValueError(f"scenario must be None, a preset name or a ScenarioConfig, got "
                         f"{type(scenario).__name__}")
    fields = {f.name for f in dataclasses.fields(ScenarioConfig)}
    for key in overrides:
        if key in _FORCED:
            raise ValueError(f"{key!r} cannot be overridden: it is set by {_FORCED[key]}")
        if key.split("__")[0] not in fields:
            raise ValueError(f"unknown argument {key!r}; allowed: {', '.join(_ENV_ARGS)}, or "
                             f"scenario fields (nested with '__', e.g. acoustic__packet_loss): "
                             f"{', '.join(sorted(fields - {'n_auvs', 'duration'}))}")
    if overrides:
        base = base.with_(**overrides)

    # ---- team size and timing
    if n_fauvs is None:
        n_fauvs = base.n_auvs - 1
    n_fauvs = integer("n_fauvs", n_fauvs, 1, 63)
    obs_t = base.observation_time if observation_time is None else \
        _positive("observation_time", observation_time)
    mis_t = base.duration if mission_time is None else _positive("mission_time", mission_time)
    if obs_t != base.observation_time:
        base = base.with_(observation_time=obs_t)  # checks it against dt and the guard time
    ratio = mis_t / obs_t
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ValueError(f"mission_time must be a positive multiple of observation_time="
                         f"{obs_t:g} s, got {mis_t!r}")
    # gps.vehicles only matters for the built-in schedules, which the actions replace
    cfg = base.with_(n_auvs=n_fauvs + 1, observation_time=obs_t, duration=mis_t,
                     acoustic__schedule="external", gps__schedule="external",
                     gps__vehicles=tuple(v for v in base.gps.vehicles if v <= n_fauvs))

    # ---- the rest
    if not isinstance(estimator, str):
        raise ValueError(f"estimator must be a string, one of {', '.join(available())}, "
                         f"got {estimator!r}")
    names = available()
    if estimator not in names:
        hint = " (the default)" if estimator == "alg2" else ""
        raise ValueError(f"estimator {estimator!r}{hint} is not registered in this "
                         f"installation; estimator must be one of {', '.join(names)}")
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"reward_mode must be one of {', '.join(map(repr, REWARD_MODES))}, "
                         f"got {reward_mode!r}")
    if not isinstance(team_reward, (bool, np.bool_)):
        raise ValueError(f"team_reward must be True or False, got {team_reward!r}")
    cost = _positive("surfacing_cost", surfacing_cost, allow_zero=True)
    budget = _positive("surfacing_budget", surfacing_budget, allow_inf=True)
    one_of("action_masks", action_masks, MASK_MODES)
    one_of("render_mode", render_mode, RENDER_MODES)
    if render_mode is not None and render_mode not in render_modes():
        raise ValueError(f"render_mode={render_mode!r} needs matplotlib, which is not "
                         f"installed: pip install 'coopnav[plot]', or render_mode=None")
    return EnvConfig(scenario=cfg, n_fauvs=n_fauvs, estimator=estimator,
                     reward_mode=reward_mode, team_reward=bool(team_reward),
                     surfacing_cost=cost, surfacing_budget=budget, action_masks=action_masks,
                     render_mode=render_mode, task=task_obj)


def episode_seed(rng: np.random.Generator, seed: int | None) -> np.random.SeedSequence:
    """The SeedSequence of the next episode: ``SeedSequence(seed)``, or one drawn from ``rng``.

    Every driver (ParallelEnv, SchedulingEnv, each copy of the vector env) uses
    this, so copy ``b`` of a vector env reset with seeds ``[s_0, ..]`` replays a
    single env reset with ``seed=s_b``, episode after episode.
    """
    if seed is None:
        seed = int(rng.integers(0, 2**63 - 1))
    return np.random.SeedSequence(int(seed))


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """Validate a reset seed (None or a non-negative integer)."""
    if seed is None:
        return None
    try:
        return integer(name, seed, 0)
    except ValueError:
        raise ValueError(f"{name} must be None or a non-negative integer, got {seed!r}") from None


# --------------------------------------------------------------------------
# the batched engine shared by every driver
# --------------------------------------------------------------------------
def _pos_std(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(cov[..., 0, 0] + cov[..., 1, 1], 0.0))


class Core:
    """B copies of the environment in one :class:`World` and one batched estimator.

    Drivers (the ParallelEnv with B = 1, :class:`~coopnav_env.wrappers.SchedulingEnv`,
    :class:`~coopnav_env.vector_env.CoopNavVectorEnv`) translate actions into
    ``target`` (B,) and ``surface`` (B, n) and read the batched results:
    ``obs`` (B, spec.dim) float32 (flat: cauv block + table, then each FAUV's
    block; :mod:`coopnav_env.observation`), ``reward`` (B,), ``cauv_mask`` (B, n + 1)
    and ``fauv_mask`` (B, n, 2) int8, diagnostics ``err`` (B, N) (truth), ``pos_std``
    (B, N),
    ``delivered`` (B,), ``surface_seconds`` (B, N), ``invalid_cauv`` (B,),
    ``invalid_fauv`` (B, n).

    ``record`` lists the copies whose trajectories are kept for rendering. With
    ``errors=False`` the truth-based error (``err``, and with it an error reward) is not
    computed (NaN): a look-ahead planner that scores its imagined futures by the beliefs
    saves that work.
    """

    def __init__(self, config: EnvConfig, batch: int, record: Sequence[int] = (),
                 errors: bool = True) -> None:
        self.config = config
        self.errors = bool(errors)
        self.cfg = cfg = config.scenario
        self.B = int(batch)
        self.N = cfg.n_auvs
        self.n = self.N - 1
        self.est = estimator_from_config(config.estimator, cfg)
        # the CAUV learns a FAUV's uncertainty only from a message that can be sent
        self.has_messages = self.est.uplink is not None and not self.est.drop_messages
        self.max_steps = config.max_steps
        self.spec = config.obs_spec
        self.obs_dim = self.spec.dim
        self.cauv_dim = self.spec.agent_slice("cauv").stop
        self._delivery = cfg.acoustic.delivery_probability
        self.record = tuple(int(r) for r in record)
        self.world: World | None = None
        self.steps = 0

    # ------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Mission time (s) at the current slot boundary."""
        return self.steps * self.cfg.observation_time

    @property
    def truncated(self) -> bool:
        return self.steps >= self.max_steps

    def reset(self, seeds: Sequence[np.random.SeedSequence]) -> None:
        """Start a new episode in every copy; copy b draws from ``seeds[b]`` only."""
        if len(seeds) != self.B:
            raise ValueError(f"need {self.B} seeds, got {len(seeds)}")
        B, N, n = self.B, self.N, self.n
        self.world = World(self.cfg, seeds=list(seeds))
        #: (B, 2) uint64 each copy's opaque episode key (:func:`coopnav_env.rng.episode_keys`)
        self.episode_keys = episode_keys(self.world.seeds)
        mean0, cov0 = self.world.belief0  # drawn by World(): no second reset
        self.est.reset(mean0, cov0)
        self.steps = 0
        self.t_fix = np.zeros((B, N))
        self.t_range = np.zeros((B, N))
        mean, cov = self.est.beliefs()
        self.pos_std = _pos_std(cov)
        self.table_std = self.pos_std[:, 1:].copy()
        self.last_range = np.zeros((B, n))
        self.report_pos = mean[:, 1:, :2].copy()
        sx = np.sqrt(np.maximum(cov[:, 1:, 0, 0], 0.0))
        sy = np.sqrt(np.maximum(cov[:, 1:, 1, 1], 0.0))
        rho = np.where(sx * sy > 0, cov[:, 1:, 0, 1] / np.maximum(sx * sy, 1e-300), 0.0)
        self.report_shape = np.stack([sx, sy, rho], -1)
        self.surfaced = np.zeros((B, N), bool)
        self.transit = np.zeros((B, N), bool)
        self.budget_used = np.zeros(B)
        self.reward = np.zeros(B)
        d = self.world.pose[..., :2] - mean[..., :2]
        self.err = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        self.delivered = np.zeros(B, bool)
        self.target = np.zeros(B, np.int64)
        self.surface_seconds = np.zeros((B, N))
        self.invalid_cauv = np.zeros(B, bool)
        self.invalid_fauv = np.zeros((B, n), bool)
        self._observe(cov, mean)
        self.history = {b: Trail.for_scenario(self.world.pose[b], mean[b], self.cfg)
                        for b in self.record}  # fixed size: what a frame shows
        self.cov = cov

    def step(self, target: np.ndarray, surface: np.ndarray) -> None:
        """One slot in every copy. ``target`` (B,) int in [0, n], ``surface`` (B, n) bool.

        The inputs must already be validated (the drivers do it); masked
        choices are replaced by their no-op (silence, stay at depth).
        """
        B, N = self.B, self.N
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.truncated:
            raise RuntimeError("the episode is over: call reset()")
        tgt = np.empty(B, np.int64)
        full = np.empty((B, N), bool)
        self.invalid_cauv = np.empty(B, bool)
        self.invalid_fauv = np.empty((B, self.n), bool)
        apply_masks(self.cauv_mask, self.fauv_mask, np.ascontiguousarray(target, np.int64),
                    np.ascontiguousarray(surface, bool), tgt, full, self.invalid_cauv,
                    self.invalid_fauv)
        # validated above (and by the drivers); the events are the World's own for this
        # block, valid by construction: neither is checked a second time
        block = self.world.step_slot(tgt, full, trusted=True)
        track = drive_block(self.est, block.odometry(), block.events, lazy=True, trusted=True)
        mean, cov = self.est.beliefs()
        self.steps += 1

        # eq. 7 over the slot's sub-steps 1..T (truth: reward and diagnostics only)
        self.err = track.position_error(block.truth_complex, sum_over_time=True) * \
            (1.0 / block.T) if self.errors else np.full((B, N), np.nan)

        range_ev = None
        for ev in block.events:
            if isinstance(ev, GpsEvent):
                np.copyto(self.t_fix, ev.time, where=ev.mask)
            elif isinstance(ev, RangeEvent):
                range_ev = ev
        delivered = block.ranges.delivered
        self.delivered = delivered
        self.target = block.target
        self.surfaced = block.surfaced[:, -1].copy()
        self.transit = block.away[:, -1] & ~self.surfaced
        self.surface_seconds = ss = block.surface_seconds
        ss_total = ss.sum(axis=1)
        self.budget_used += ss_total
        # the range bookkeeping needs this slot's position std: computed with the features
        self._observe(cov, mean, range_ev if range_ev is not None and delivered.any() else None,
                      tgt)
        pos_std = self.pos_std
        ec = self.config
        if ec.reward_mode == "error":
            e = self.err.mean(axis=1) if ec.team_reward else self.err[:, 0]
        else:
            e = pos_std.mean(axis=1) if ec.team_reward else pos_std[:, 0]
        self.reward = -e - ec.surfacing_cost * ss_total
        self.cov = cov
        for b in self.record:
            self.history[b].add(block.truth[b, 1:], track.array[b])

    # ------------------------------------------------------------------ views
    def snapshot(self) -> CoreSnapshot:
        """The state every copy's next slot depends on, *without the truth*: beliefs,
        contact table, schedule and depth state and the filters' state, all values
        (copies; later steps leave the snapshot unchanged)."""
        if self.world is None:
            raise RuntimeError("call reset() before snapshot()")
        mean, cov = self.est.beliefs()
        return CoreSnapshot(
            steps=self.steps, mean=mean.copy(), cov=cov.copy(), t_fix=self.t_fix.copy(),
            t_range=self.t_range.copy(), table_std=self.table_std.copy(),
            last_range=self.last_range.copy(), report_pos=self.report_pos.copy(),
            report_shape=self.report_shape.copy(), surfaced=self.surfaced.copy(),
            transit=self.transit.copy(), budget_used=self.budget_used.copy(),
            depth=self.world.depth_state(), filters=self.est.save_runs())

    def belief_view(self) -> BeliefView:
        """What a causal policy decides from (:class:`~coopnav_env.views.BeliefView`):
        observations, beliefs, contact table, schedule state, slots, episode keys and the
        filters' state, all copies; no truth and no live object."""
        snap = self.snapshot()
        return BeliefView(config=self.config, obs=self.obs.copy(),
                          slot=np.full(self.B, self.steps, np.int64),
                          episode_key=self.episode_keys.copy(), state=snap)

    def privileged_view(self) -> PrivilegedView:
        """The :meth:`belief_view` plus the true poses, gyro biases and current *now*
        (:class:`~coopnav_env.views.PrivilegedView`): for the privileged reference only."""
        v = self.belief_view()
        w = self.world
        return PrivilegedView(config=v.config, obs=v.obs, slot=v.slot,
                              episode_key=v.episode_key, state=v.state,
                              true_pose=w.pose.copy(), true_bias=w.bias.copy(),
                              true_current=None if w.current is None else w.current.copy())

    # ------------------------------------------------------------------ look-ahead
    def restart_from(self, snap: CoreSnapshot, truth: np.ndarray,
                     bias: np.ndarray | None = None, current: np.ndarray | None = None,
                     noise: dict[str, Any] | None = None) -> None:
        """Continue from ``snap`` (one entry per copy) with true poses ``truth`` (B, N, 3):
        a look-ahead planner's imagined futures, on a core of its own.

        The estimator takes over the snapshot's filter state (runs ``snap.runs`` of
        ``snap.filters``: joint covariances too; without ``filters``, the marginal
        beliefs). ``bias``, ``current``: the runs' gyro biases and ocean current.

        Without ``noise`` the copies draw on from this core's World (reset it once, with
        as many copies as the snapshot has; ``bias`` and ``current`` default to its own
        draws). With ``noise`` (:meth:`coopnav_env.world.World.restart_from`: pre-drawn
        numbers per stream) the core takes the snapshot's batch size, whatever it was,
        and draws from ``noise`` only (no reset needed).
        """
        B = snap.batch
        if truth.shape != (B, self.N, 3):
            raise ValueError(f"restart_from needs the truth (B, N, 3) = ({B}, {self.N}, 3) of "
                             f"the snapshot's copies, got {truth.shape}")
        if noise is None:
            if self.world is None:
                raise RuntimeError("reset() the look-ahead core once before restart_from()")
            if B != self.B:
                raise ValueError(f"restart_from needs {self.B} copies of the snapshot (or "
                                 f"noise=...), got {B}")
        elif self.world is None:
            # a placeholder World: every draw of an imagined future comes from ``noise``
            self.world = World(self.cfg, seeds=[np.random.SeedSequence(0)])
        self.B = B
        self.steps = snap.steps
        self.world.restart_from(snap.steps * self.cfg.slot_steps, truth, snap.depth, bias,
                                current, noise)
        if snap.filters is not None:
            self.est.load_runs(snap.filters, np.arange(B) if snap.runs is None else snap.runs)
        else:
            self.est.reset(snap.mean, snap.cov)
        for name in ("t_fix", "t_range", "table_std", "last_range", "report_pos",
                     "report_shape", "surfaced", "transit", "budget_used"):
            setattr(self, name, getattr(snap, name).copy())
        mean, cov = self.est.beliefs()
        self.delivered = np.zeros(B, bool)
        self.target = np.zeros(B, np.int64)
        self.surface_seconds = np.zeros((B, self.N))
        self.invalid_cauv = np.zeros(B, bool)
        self.invalid_fauv = np.zeros((B, self.n), bool)
        self.err = np.zeros((B, self.N))
        self.reward = np.zeros(B)
        self.episode_keys = np.zeros((B, 2), np.uint64)  # imagined: no episode of its own
        self.record, self.history = (), {}
        self._observe(cov, mean)
        self.cov = cov

    # ------------------------------------------------------------------
    def _observe(self, cov: np.ndarray, mean: np.ndarray, range_ev: RangeEvent | None = None,
                 target: np.ndarray | None = None) -> None:
        """The contact table (``range_ev``: this slot's delivered exchanges), the action
        masks (:func:`coopnav_env.contacts.record_slot`) and the features of every copy,
        encoded by the observation spec (:mod:`coopnav_env.observation`)."""
        B, N, n = self.B, self.N, self.n
        budget = self.config.surfacing_budget
        if range_ev is not None:
            delivered, z = self.delivered, range_ev.z
        else:
            delivered, target, z = NO_EXCHANGES
        self.pos_std = np.empty((B, N))
        self.cauv_mask = np.empty((B, n + 1), np.int8)
        self.fauv_mask = np.empty((B, n, 2), np.int8)
        record_slot(cov, mean, self.t, delivered, target, z, self.has_messages,
                    self.spec.encodes_reports, self.transit, self.budget_used < budget,
                    self.pos_std, self.t_range, self.last_range, self.table_std,
                    self.report_pos, self.report_shape, self.cauv_mask, self.fauv_mask)
        self.obs = np.empty((B, self.obs_dim), np.float32)
        st = ObservationState(
            t=self.t, t_fix=self.t_fix, t_range=self.t_range, surfaced=self.surfaced,
            transit=self.transit, time_left=1.0 - self.steps / self.max_steps,
            budget_left=1.0 - self.budget_used / budget if math.isfinite(budget) else
            np.ones(B), table_std=self.table_std, last_range=self.last_range,
            report_pos=self.report_pos, report_shape=self.report_shape, obs=self.obs)
        if not self.spec.encode(st, cov, mean, self._delivery):
            raise FloatingPointError(f"estimator {self.config.estimator!r} produced a "
                                     f"non-finite covariance at t={self.t:g} s")

    # ------------------------------------------------------------------ spaces
    def flat_low(self) -> np.ndarray:
        return self.spec.low.copy()

    def flat_high(self) -> np.ndarray:
        return self.spec.high.copy()

    def frame(self, b: int = 0) -> dict[str, Any]:
        """What the renderer draws for copy ``b`` (must be in ``record``)."""
        truth, est = self.history[b].arrays()
        mean, _ = self.est.beliefs()
        return {"truth": truth, "est": est, "mean": mean[b].copy(), "cov": self.cov[b].copy(),
                "target": int(self.target[b]), "delivered": bool(self.delivered[b]),
                "surfaced": self.surfaced[b].copy(), "transit": self.transit[b].copy(),
                "t": self.t, "reward": float(self.reward[b]), "step": self.steps,
                "estimator": self.config.estimator}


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
        try:
            return self._obs_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are "
                             f"{', '.join(self.possible_agents)}") from None

    def action_space(self, agent: str) -> spaces.Space:
        try:
            return self._act_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are "
                             f"{', '.join(self.possible_agents)}") from None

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
        core.step(np.array([target]), surface)
        agents = self.agents
        obs = self._observations()
        rewards = dict.fromkeys(agents, float(core.reward[0]))
        trunc = core.truncated
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, trunc)
        infos = self._infos()
        if trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _parse(self, actions: Any) -> tuple[int, np.ndarray]:
        if type(actions) is dict and len(actions) == len(self.possible_agents):
            try:  # the common case: every agent, plain ints in range
                vals = [actions[a] for a in self.possible_agents]
            except KeyError:
                vals = None
            if vals is not None and all(type(v) is int for v in vals) and \
                    0 <= vals[0] <= self.n_fauvs and all(v == 0 or v == 1 for v in vals[1:]):
                return vals[0], np.array([vals[1:]], bool)
        return self._parse_checked(actions)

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
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are "
                             f"{', '.join(self.possible_agents)}")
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
        surf = core.surfaced[0].tolist()
        deliv = bool(core.delivered[0])
        invalid = [bool(core.invalid_cauv[0])] + core.invalid_fauv[0].tolist()
        tgt = int(core.target[0]) if deliv else -1
        ranged = [deliv] + [tgt == i for i in range(1, len(std))]
        infos = {a: {"invalid_action": inv, "range_delivered": r, "surfaced": su,
                     "position_std_m": sd}
                 for a, inv, r, su, sd in zip(self.possible_agents, invalid, ranged, surf, std)}
        if self._masks_in_infos:
            infos["cauv"]["action_mask"] = core.cauv_mask[0].copy()
            for a, m in zip(self.possible_agents[1:], core.fauv_mask[0].copy()):
                infos[a]["action_mask"] = m
        if self.truth_infos:
            err = core.err[0].tolist()
            for a, e in zip(self.possible_agents, err):
                infos[a]["cauv_error_m"] = err[0]
                infos[a]["position_error_m"] = e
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
