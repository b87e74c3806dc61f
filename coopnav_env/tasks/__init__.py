"""Scheduling tasks: one unit per task (scenario, observation spec, reward, budget, length).

A :class:`Task` is to coopnav what a scenario is to PettingZoo MPE or VMAS: a
small file that fixes everything a scheduling benchmark needs, registered under
a versioned id. The parallel env, the single-agent wrapper and the vector env
all take one (``parallel_env(task="coopnav/Spread-v1")``)::

    import gymnasium as gym
    import coopnav_env                                   # registers the ids
    env = gym.make("coopnav/Spread-v1")                  # central scheduler
    penv = coopnav_env.parallel_env(task="coopnav/Spread-v1")

Adding a task means adding one file to this package that defines ``TASK = Task(...)``;
:func:`available_tasks` finds it (or call :func:`register_task` from your own code).
``coopnav tasks`` lists the suite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from estimators.registry import Registry
from estimators.validation import integer

from ..config import ScenarioConfig

__all__ = ["Task", "register_task", "get_task", "available_tasks", "suite_tasks", "task_ids",
           "register_ids", "RegisteredEntry", "TASKS"]


@dataclass(frozen=True)
class Task:
    """One scheduling task.

    Parameters
    ----------
    name, version : str, int
        The ids are ``coopnav/{name}-v{version}`` (Gymnasium) and
        ``coopnav/{name.lower()}_v{version}`` (PettingZoo).
    description : str
        One line for ``coopnav tasks``.
    scenario : ScenarioConfig
        The simulated world: team, mission (its ``duration`` is the episode
        length), channel, odometry, surfacing. The schedules become external.
    surfacing_budget : float
        Team vehicle-seconds away from depth per episode (``inf``: unlimited).
    estimator : str
        The observation filter every vehicle runs.
    observation : str
        Observation spec version (:mod:`coopnav_env.observation`).
    pos_scale, time_scale, range_scale : float
        Scales of the observation features (metres, seconds, metres mapped to 1).
    reward_mode, team_reward, surfacing_cost :
        As the env arguments of the same names.
    sources : tuple of str
        Where the parameters come from (published figures).
    """

    name: str
    version: int
    description: str
    scenario: ScenarioConfig
    surfacing_budget: float = math.inf
    estimator: str = "alg2"
    observation: str = "v1"
    pos_scale: float = 10.0
    time_scale: float = 100.0
    range_scale: float = 100.0
    reward_mode: str = "error"
    team_reward: bool = False
    surfacing_cost: float = 0.0
    sources: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"task name must be an identifier, got {self.name!r}")
        integer("task version", self.version, 0)
        if not isinstance(self.scenario, ScenarioConfig):
            raise ValueError(f"task scenario must be a ScenarioConfig, got "
                             f"{type(self.scenario).__name__}")
        if not (self.surfacing_budget > 0):
            raise ValueError(f"task surfacing_budget must be > 0 (inf: unlimited), got "
                             f"{self.surfacing_budget!r}")
        for k in ("pos_scale", "time_scale", "range_scale"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"task {k} must be a positive finite number, got {v!r}")

    @property
    def id(self) -> str:
        """The Gymnasium id, ``coopnav/{name}-v{version}``."""
        return f"coopnav/{self.name}-v{self.version}"

    @property
    def pettingzoo_id(self) -> str:
        """The PettingZoo id, ``coopnav/{name.lower()}_v{version}``."""
        return f"coopnav/{self.name.lower()}_v{self.version}"

    @property
    def n_auvs(self) -> int:
        return self.scenario.n_auvs

    @property
    def mission_time(self) -> float:
        return self.scenario.duration

    @property
    def observation_time(self) -> float:
        return self.scenario.observation_time

    def env_arguments(self) -> dict[str, Any]:
        """The env arguments this task stands for (``make_env_config(**args)``)."""
        return {"scenario": self.scenario, "n_fauvs": self.scenario.n_auvs - 1,
                "estimator": self.estimator, "surfacing_budget": self.surfacing_budget,
                "reward_mode": self.reward_mode, "team_reward": self.team_reward,
                "surfacing_cost": self.surfacing_cost}

    def summary(self) -> dict[str, Any]:
        """The ``coopnav tasks --json`` entry."""
        return {"id": self.id, "pettingzoo_id": self.pettingzoo_id, "n_auvs": self.n_auvs,
                "observation_time": self.observation_time, "mission_time": self.mission_time,
                "surfacing_budget": self.surfacing_budget, "estimator": self.estimator,
                "observation": self.observation, "description": self.description}


def _check(name: str, task: Any) -> None:
    if not isinstance(task, Task):
        raise ValueError(f"register_task needs a Task, got {type(task).__name__}")


#: task id -> Task: the ``TASK`` of every file of this package, then registered ones
TASKS = Registry("task", __name__,
                 lambda m: {m.TASK.id: m.TASK} if isinstance(getattr(m, "TASK", None), Task)
                 else {}, _check,
                 added=lambda _, t: register_ids(t.id, t.pettingzoo_id, task=t.id))


def register_task(task: Task, replace: bool = False) -> Task:
    """Add ``task`` to the registry and its ids to Gymnasium's and PettingZoo's. A
    different task under an existing id is an error unless ``replace`` (bump the version)."""
    _check("", task)
    return TASKS.register(task.id, task, replace)


@dataclass(frozen=True)
class RegisteredEntry:
    """The entry point of a registered id: ``target`` (``"module:attr"``) built with the
    id's own task (None: the v0 env).

    Gymnasium's and PettingZoo's ``make`` merge the caller's keyword arguments over the
    registered ones, so a ``task=`` naming another task would silently replace the id's;
    it is refused instead (the id fixes its task: make the other id). A plain module-level
    dataclass, so registered envs stay picklable.
    """

    target: str
    env_id: str
    task: str | None = None

    def __call__(self, **kwargs: Any) -> Any:
        import importlib

        given = kwargs.pop("task", self.task)
        if given is not None and get_task(given).id != self.task:
            shown = given.id if isinstance(given, Task) else given
            fixed = f"task {self.task!r}" if self.task else "the v0 env (no task)"
            raise ValueError(f"{self.env_id} fixes {fixed}; task={shown!r} contradicts it: "
                             f"make that task's own id (coopnav tasks lists them) instead of "
                             f"passing task=")
        if self.task is not None:
            kwargs["task"] = self.task
        module, attr = self.target.split(":")
        return getattr(importlib.import_module(module), attr)(**kwargs)


def register_ids(gym_id: str, pettingzoo_id: str, task: str | None = None) -> None:
    """Register the env of ``task`` (None: the v0 env) under a Gymnasium id (the single-agent
    scheduler, the vector env as its vector entry point) and a PettingZoo id (parallel and
    AEC); each entry point refuses a ``task=`` other than the id's (:class:`RegisteredEntry`)."""
    import gymnasium

    kwargs = {} if task is None else {"task": task}
    if gym_id not in gymnasium.registry:
        gymnasium.register(
            id=gym_id, entry_point=RegisteredEntry("coopnav_env.wrappers:SchedulingEnv",
                                                   gym_id, task),
            vector_entry_point=RegisteredEntry("coopnav_env.vector_env:CoopNavVectorEnv",
                                               gym_id, task),
            kwargs=kwargs)
    try:  # PettingZoo >= 1.26 has a registry
        from pettingzoo import aec_registry, parallel_registry, register
    except ImportError:  # pragma: no cover
        return
    for kind, registry, entry in (("parallel", parallel_registry, "parallel_env"),
                                  ("aec", aec_registry, "env")):
        if pettingzoo_id not in registry:
            register(kind, pettingzoo_id, kwargs=kwargs,
                     entry_point=RegisteredEntry(f"coopnav_env.env:{entry}", pettingzoo_id,
                                                 task))


def available_tasks() -> list[Task]:
    """Every registered task, in id order."""
    return [TASKS.get(k) for k in sorted(TASKS.names())]


def suite_tasks() -> list[Task]:
    """The suite: the tasks of this package's files (not those registered by user code)."""
    TASKS.names()
    return [TASKS.get(k) for k in sorted(TASKS.scanned)]


def task_ids() -> list[str]:
    return [t.id for t in available_tasks()]


def get_task(task: str | Task) -> Task:
    """A task by id (``coopnav/Spread-v1``, ``Spread-v1``, or the PettingZoo form
    ``coopnav/spread_v1``), or the Task itself."""
    if isinstance(task, Task):
        return task
    if not isinstance(task, str):
        raise ValueError(f"task must be a task id or a Task, got {type(task).__name__}")
    key = task if task.startswith("coopnav/") else f"coopnav/{task}"
    for t in available_tasks():
        if key in (t.id, t.pettingzoo_id):
            return t
    raise ValueError(f"task must be one of {', '.join(task_ids())}, got {task!r}")
