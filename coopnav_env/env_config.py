"""The validated arguments of the environments (:func:`make_env_config`) and episode seeds.

The arguments themselves are documented in :mod:`coopnav_env.env`.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimators import available
from estimators.validation import integer, one_of

from .config import PRESETS, ScenarioConfig, preset
from .observation import ObservationSpec, make_spec

__all__ = ["EnvConfig", "make_env_config", "episode_seed", "check_seed", "render_modes",
           "one_of", "REWARD_MODES", "MASK_MODES", "RENDER_MODES"]

REWARD_MODES = ("error", "uncertainty")
MASK_MODES = ("info", "observation", "observation_only")
RENDER_MODES = (None, "rgb_array", "human")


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
    one_of("reward_mode", reward_mode, REWARD_MODES)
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
