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

**Reference values.** Each suite task ships, under its version, the per-episode CAUV
errors of its two score references on the suite's evaluation seeds:
``references/<Name>-v<version>.json`` (written by ``coopnav suite
--write-references``, with the command that made it), read by
:func:`task_references`. The normalized score (:mod:`agents.scores`) puts 0 at the
best fixed schedule within the budget and 100 at the privileged reference.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from estimators.registry import Registry
from estimators.validation import integer

from ..config import ScenarioConfig

__all__ = ["Task", "register_task", "get_task", "available_tasks", "suite_tasks", "task_ids",
           "register_ids", "RegisteredEntry", "TASKS", "TaskReferences", "task_references",
           "references_path", "REFERENCES_DIR", "FIXED_SCHEDULES"]

#: where the reference files of the suite's tasks live (package data)
REFERENCES_DIR = Path(__file__).resolve().parent / "references"
#: the fixed schedules the best fixed reference is chosen from (``periodic`` at the budget)
FIXED_SCHEDULES = ("round_robin", "fig8", "periodic")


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


@dataclass(frozen=True)
class TaskReferences:
    """The score references of a task, per episode, on the suite's evaluation seeds.

    ``score = 100 * (e_fixed - e) / (e_fixed - e_priv)`` (:mod:`agents.scores`).

    Attributes
    ----------
    task : str
        The task id.
    seeds : tuple of int
        The episodes' seeds, in order (consecutive).
    best_fixed : str
        The best fixed schedule within the budget (the lowest mean CAUV error among
        :data:`FIXED_SCHEDULES` whose every episode kept to the budget).
    fixed_cauv_error_m, privileged_cauv_error_m : tuple of float
        Per-episode CAUV eq. 7 errors (m) of ``best_fixed`` and of the privileged
        reference, one per seed.
    policy_seed : int
        The policies' own seed.
    command : str
        The command that makes these values (``coopnav suite ...``).
    coopnav_version, commit : str
        The code that made them (``commit``: the git commit, ``+dirty`` with
        uncommitted changes; ``"unknown"`` outside a checkout).
    fixed_schedules : dict
        Every fixed schedule considered: ``{name: {"mean_cauv_error_m",
        "max_surfacing_seconds", "within_budget"}}``.
    """

    task: str
    seeds: tuple[int, ...]
    best_fixed: str
    fixed_cauv_error_m: tuple[float, ...]
    privileged_cauv_error_m: tuple[float, ...]
    policy_seed: int = 0
    command: str = ""
    coopnav_version: str = ""
    commit: str = "unknown"
    fixed_schedules: dict[str, dict[str, Any]] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        n = len(self.seeds)
        if n < 1:
            raise ValueError("references need at least one episode (seeds)")
        if list(self.seeds) != list(range(self.seeds[0], self.seeds[0] + n)):
            raise ValueError("references seeds must be consecutive, in order")
        for k in ("fixed_cauv_error_m", "privileged_cauv_error_m"):
            v = getattr(self, k)
            if len(v) != n or not all(isinstance(x, (int, float)) and math.isfinite(x)
                                      for x in v):
                raise ValueError(f"references {k} must hold {n} finite numbers (one per seed)")

    @property
    def seed(self) -> int:
        """The first seed."""
        return self.seeds[0]

    @property
    def episodes(self) -> int:
        return len(self.seeds)

    @property
    def e_fixed(self) -> float:
        """The best fixed schedule's mean CAUV error (m): score 0."""
        return math.fsum(self.fixed_cauv_error_m) / self.episodes

    @property
    def e_priv(self) -> float:
        """The privileged reference's mean CAUV error (m): score 100."""
        return math.fsum(self.privileged_cauv_error_m) / self.episodes

    def to_json(self) -> dict[str, Any]:
        """The reference file's content (:func:`task_references` reads it back)."""
        return {"task": self.task, "command": self.command,
                "coopnav_version": self.coopnav_version, "commit": self.commit,
                "policy_seed": self.policy_seed, "seed": self.seed, "episodes": self.episodes,
                "best_fixed": self.best_fixed, "e_fixed_m": self.e_fixed,
                "e_priv_m": self.e_priv, "fixed_schedules": self.fixed_schedules,
                "per_episode": {"seed": list(self.seeds),
                                "fixed_cauv_error_m": list(self.fixed_cauv_error_m),
                                "privileged_cauv_error_m": list(self.privileged_cauv_error_m)}}

    @classmethod
    def from_json(cls, doc: dict[str, Any], where: str = "references") -> TaskReferences:
        """Read a reference file's content; ValueError naming ``where`` and the field."""
        if not isinstance(doc, dict):
            raise ValueError(f"{where}: expected a JSON object")
        try:
            per = doc["per_episode"]
            return cls(task=str(doc["task"]), seeds=tuple(int(x) for x in per["seed"]),
                       best_fixed=str(doc["best_fixed"]),
                       fixed_cauv_error_m=tuple(per["fixed_cauv_error_m"]),
                       privileged_cauv_error_m=tuple(per["privileged_cauv_error_m"]),
                       policy_seed=int(doc.get("policy_seed", 0)),
                       command=str(doc.get("command", "")),
                       coopnav_version=str(doc.get("coopnav_version", "")),
                       commit=str(doc.get("commit", "unknown")),
                       fixed_schedules=dict(doc.get("fixed_schedules", {})))
        except KeyError as e:
            raise ValueError(f"{where}: no {e.args[0]!r} field") from None
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None


def references_path(task: str | Task, folder: str | Path | None = None) -> Path:
    """Where the reference file of ``task`` goes: ``FOLDER/<Name>-v<version>.json``
    (default folder: :data:`REFERENCES_DIR`, the package's)."""
    t = get_task(task)
    return Path(REFERENCES_DIR if folder is None else folder) / f"{t.name}-v{t.version}.json"


def task_references(task: str | Task, folder: str | Path | None = None
                    ) -> TaskReferences | None:
    """The reference values that ship with ``task`` (None when none ship, e.g. for a task
    registered from user code).

    Raises
    ------
    ValueError
        The file exists but is malformed, or holds another task's values.
    """
    t = get_task(task)
    path = references_path(t, folder)
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    ref = TaskReferences.from_json(doc, str(path))
    if ref.task != t.id:
        raise ValueError(f"{path}: holds the references of {ref.task!r}, not {t.id!r}")
    return ref
