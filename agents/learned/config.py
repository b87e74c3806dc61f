"""The training configuration: :class:`TrainConfig`, every field declared once with its metadata.

Each field carries a :class:`agents.learned.schema.Meta` (help, kind, range, choices,
whether a change blocks ``--resume``, whether it is a flag and a TOML key). That one
declaration generates the flags of ``coopnav train``, checks the per-task TOML files and
``--config FILE`` (types, booleans, unknown keys at any depth, ranges), and decides which
changes a resume refuses. :meth:`TrainConfig.validate` checks a whole configuration,
the env it describes and the greedy teacher's parameters, before any output exists.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from coopnav_env.env import make_env_config
from coopnav_env.tasks import get_task

from ..budget import Budget
from ..registry import make_policy
from ..seeds import MAX_TRAIN_SEED, SEED_STRIDE
from .pipeline import ACTIONS
from .schema import check, metas, opt

__all__ = ["TrainConfig", "check_field", "check_greedy_kwargs", "check_teacher_search",
           "SEED_STRIDE", "MAX_TRAIN_SEED", "REFERENCES", "TEACHERS", "SCHEDULERS", "METHODS"]

#: reference schedules of the difference reward (``TrainConfig.reference``)
REFERENCES = ("round_robin", "periodic", "greedy")
#: teachers of the behaviour-cloning warm start and of the distillation
TEACHERS = ("greedy", "planner")
#: scheduler structures (``TrainConfig.scheduler``)
SCHEDULERS = ("central", "decentralized")
#: training methods (``TrainConfig.method``): PPO, or DAgger distillation of a teacher
METHODS = ("ppo", "distill")
#: the machine's memory a run may plan to use (of what is available when it starts)
MEMORY_SHARE = 0.8


@dataclass
class TrainConfig:
    """Everything that defines a training run (saved as ``train_config.json``).

    Every field's help, allowed values and resume rule are in its metadata
    (:func:`agents.learned.schema.metas`); ``docs/guide/training.md`` lists them.
    """

    timesteps: int = opt(help="total env steps (slots) of PPO; 0 with method distill",
                         kind="int", lo=0)
    out: str = opt(help="output folder", kind="str", resume=False, flag=False, toml=False,
                   words="a folder path")
    algo: str = opt("ppo", help="RL algorithm", kind="choice", choices=("ppo",))
    task: str | None = opt(None, help="a registered task id (its scenario, budget, reward and "
                           "v1 observations); none: the v0 env", kind="str", nullable=True,
                           flag=False, toml=False, words="a registered task id")
    scheduler: str = opt("central", help="central (one MultiDiscrete actor) or decentralized "
                         "(a CAUV actor and one FAUV actor shared by every FAUV)",
                         kind="choice", choices=SCHEDULERS, flag=False, toml=False)
    estimator: str = opt("alg2", help="estimator of the env", kind="str",
                         words="a registered estimator name", metavar="NAME")
    seed: int = opt(0, help="training seed: episode seeds seed * 10**7 + e, all below 10**9",
                    kind="int", lo=0, hi=MAX_TRAIN_SEED)
    n_envs: int = opt(64, help="copies in the batched vector env", kind="int", lo=1)
    surfacing_budget: float | str | None = opt(
        None, help="team vehicle-seconds away from depth per episode: a number, inf, fig8 "
        "(what the Fig. 8 schedule uses in this env) or task (the task's budget); none: task "
        "with a task, else fig8", kind="budget", nullable=True, metavar="SECONDS")
    shield: bool = opt(True, help="the budget shield on the actions (--no-shield implies "
                       "--no-events)", kind="bool")
    events: bool = opt(True, help="surfacing commands start whole surfacing events",
                       kind="bool")
    reference: str | None = opt(None, help="difference reward against this schedule played "
                                "on the same seeds (variance reduction)", kind="choice",
                                choices=REFERENCES, nullable=True)
    warm_start: str | None = opt(None, help="behaviour cloning before PPO of this teacher",
                                 kind="choice", choices=TEACHERS, nullable=True)
    warm_start_episodes: int = opt(8, help="episode batches (of n_envs episodes) played by "
                                   "the warm start's teacher", kind="int", lo=1)
    env_kwargs: dict[str, Any] = opt({}, help="further env arguments (mission_time, "
                                     "reward_mode, surfacing_cost, scenario fields)",
                                     kind="table", flag=False, words="a table of env arguments")
    checkpoint_every: int = opt(0, help="timesteps between checkpoints; 0: about 10 per run",
                                kind="int", lo=0, resume=False, metavar="STEPS")
    n_steps: int = opt(120, help="PPO rollout length per copy", kind="int", lo=1)
    batch_size: int = opt(0, help="PPO minibatch size; 0: a quarter of a rollout "
                          "(n_steps * n_envs / 4, rounded down to a divisor)", kind="int", lo=0)
    n_epochs: int = opt(10, help="PPO epochs per rollout", kind="int", lo=1)
    learning_rate: float = opt(3e-4, help="PPO learning rate (Adam)", kind="float", lo=0.0,
                               hi=1.0, lo_open=True)
    gamma: float = opt(0.99, help="discount", kind="float", lo=0.0, hi=1.0, lo_open=True)
    gae_lambda: float = opt(0.95, help="GAE lambda", kind="float", lo=0.0, hi=1.0,
                            lo_open=True)
    ent_coef: float = opt(0.01, help="entropy bonus", kind="float", lo=0.0)
    clip_range: float = opt(0.2, help="PPO clip range", kind="float", lo=0.0, lo_open=True)
    net_arch: Sequence[int] = opt((64, 64), help="hidden layers of the actor and the critic",
                                  kind="ints")
    torch_threads: int = opt(1, help="torch intra-op threads (1: the env uses the other "
                             "core)", kind="int", lo=1, hi=256, resume=False)
    surface_prior: float = opt(0.02, help="initial probability of a surfacing command per "
                               "FAUV and slot (the action head's bias)", kind="float", lo=0.0,
                               hi=1.0, lo_open=True, hi_open=True)
    silence_prior: float = opt(0.05, help="initial probability of CAUV silence", kind="float",
                               lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    warm_start_epochs: int = opt(20, help="behaviour-cloning passes over the teacher's data",
                                 kind="int", lo=1)
    warm_start_cache: str | None = opt(None, help="an .npz file caching the teacher's data: "
                                       "read when it matches, else written", kind="str",
                                       nullable=True, resume=False, metavar="FILE.npz",
                                       words="a file path")
    advice: bool = opt(False, help="the greedy heuristic's proposal appended to the policy's "
                       "input", kind="bool")
    advice_candidates: bool = opt(False, help="with advice: also the gains and surfacing "
                                  "eligibility the planner chooses among (implies --advice)",
                                  kind="bool")
    teacher_kwargs: dict[str, Any] = opt({}, help="parameters of the greedy teacher and "
                                         "advice (GeometricGreedy on v1 observations)",
                                         kind="table", flag=False,
                                         words="a table of greedy parameters")
    teacher_search: dict[str, list] | None = opt(
        None, help="a grid of greedy parameters searched on the first training episodes; "
        "the best replaces teacher_kwargs", kind="grid", nullable=True, flag=False,
        words="a table of lists of greedy parameters")
    teacher_search_episodes: int = opt(64, help="training episodes per candidate of the "
                                       "teacher search", kind="int", lo=1)
    teacher_search_top: int = opt(0, help="finalists of the teacher search (0: none)",
                                  kind="int", lo=0)
    teacher_search_refine_episodes: int = opt(0, help="episodes each finalist plays in "
                                              "addition", kind="int", lo=0)
    command: str | None = opt(None, help="the command line that started the run",
                              kind="str", nullable=True, resume=False, flag=False, toml=False)
    method: str = opt("ppo", help="ppo, or distill: DAgger imitation of distill_teacher (no "
                      "PPO phase)", kind="choice", choices=METHODS)
    distill_teacher: str = opt("planner", help="distill: the teacher imitated",
                               kind="choice", choices=TEACHERS)
    distill_iterations: int = opt(4, help="distill: DAgger iterations after the teacher's "
                                  "own episodes", kind="int", lo=0)
    distill_first_episodes: int = opt(2, help="distill: episode batches played by the "
                                      "teacher first", kind="int", lo=1)
    distill_episodes: int = opt(2, help="distill: episode batches per DAgger iteration",
                                kind="int", lo=1)
    distill_beta: float = opt(0.5, help="distill: the teacher acts in iteration k with "
                              "probability beta ** k", kind="float", lo=0.0, hi=1.0)
    distill_epochs: int = opt(10, help="distill: passes over the aggregated data per "
                              "iteration", kind="int", lo=1)
    distill_lr: float = opt(1e-3, help="distill: learning rate (Adam)", kind="float", lo=0.0,
                            hi=1.0, lo_open=True)
    distill_batch: int = opt(1024, help="distill: minibatch size", kind="int", lo=1)
    distill_weight_cap: float = opt(20.0, help="distill: cap of the class-balancing weight of "
                                    "a surfacing start", kind="float", lo=0.0, lo_open=True)
    distill_surface_slots: str = opt("all", help="distill: slots that teach the surfacing "
                                     "commands (all, or only those where the teacher weighs "
                                     "surfacing)", kind="choice", choices=("all", "teacher"))
    distill_surface_labels: str = opt("action", help="distill: a surfacing start taught by "
                                      "the teacher's choice or by the value of its scores "
                                      "(soft labels)", kind="choice",
                                      choices=("action", "value"))
    distill_temperature: float = opt(1.0, help="distill: soft labels' temperature, in medians "
                                     "of the score gaps", kind="float", lo=0.0, lo_open=True)
    surface_stride: int = opt(0, help="surfacing events start only in every k-th slot of an "
                              "episode, where the look-ahead planner weighs them (its "
                              "surface_stride; needs events); 0: in any slot", kind="int",
                              lo=0)
    distill_branch_points: int = opt(0, help="distill: episodes branched per iteration at "
                                     "slots where the planner weighs starting an event, each "
                                     "taking another surfacing choice there (0: none)",
                                     kind="int", lo=0)
    distill_branch_slots: int = opt(12, help="distill: slots a branched episode runs past its "
                                    "branch slot (the planner labels its decision slots)",
                                    kind="int", lo=1)
    actions: str | None = opt(None, help="how the model is meant to act when evaluated "
                              "(recorded in model.json; coopnav evaluate --actions overrides "
                              "it): mode (each component's most likely value) or sample (a "
                              "seeded draw, as PPO acts in training); none: mode with method "
                              "distill, sample with ppo", kind="choice", choices=ACTIONS,
                              nullable=True, resume=False)

    # ------------------------------------------------------------------ checks
    def validate(self, origins: Mapping[str, str] | None = None) -> None:
        """Check the whole run (every field, the rules between them, the env, the greedy
        teacher's parameters and grid, the seed range and the memory) and normalize it
        (task id, budget, automatic batch size). Nothing is written.

        ``origins``: field -> where its value came from (``--n-envs``, ``FILE: [central]
        n_envs``), for the messages.

        Raises
        ------
        ValueError
            One line naming the field (where it came from) and what is allowed.
        """
        where = dict(origins or {})
        label = lambda name: where.get(name, name)  # noqa: E731
        for name in ("out", "warm_start_cache"):
            if isinstance(getattr(self, name), os.PathLike):
                setattr(self, name, os.fspath(getattr(self, name)))
        for name, meta in metas(type(self)).items():
            setattr(self, name, check(meta, name, getattr(self, name), label(name)))
        if self.task is not None:
            self.task = get_task(self.task).id  # ValueError naming the registered ids
        if self.actions is None:
            self.actions = "mode" if self.method == "distill" else "sample"
        if self.surfacing_budget is None:
            self.surfacing_budget = "task" if self.task is not None else "fig8"
        elif self.surfacing_budget == "task" and self.task is None:
            raise ValueError(f"{label('surfacing_budget')} 'task' needs a task (--task ID)")
        if self.method == "distill":
            if self.timesteps != 0:
                raise ValueError(f"{label('timesteps')} must be 0 with method 'distill' (no "
                                 f"PPO phase; distill_iterations and distill_episodes set its "
                                 f"length), got {self.timesteps!r}")
            if self.distill_surface_labels == "value" and self.distill_teacher != "planner":
                raise ValueError(f"{label('distill_surface_labels')} 'value' needs "
                                 f"distill_teacher 'planner' (the scores it learns from), got "
                                 f"{self.distill_teacher!r}")
            if self.distill_branch_points and (self.distill_teacher != "planner"
                                               or not self.events):
                raise ValueError(f"{label('distill_branch_points')} needs distill_teacher "
                                 f"'planner' and events = true (the planner's decision slots "
                                 f"and event holds), got {self.distill_teacher!r} and events "
                                 f"= {str(self.events).lower()}")
        elif self.timesteps < 1:
            raise ValueError(f"{label('timesteps')} must be an integer >= 1 with method 'ppo', "
                             f"got {self.timesteps!r}")
        if self.surface_stride > 1 and not self.events:
            raise ValueError(f"{label('surface_stride')} needs events = true (a dropped wish "
                             f"must not end a FAUV's time at the surface)")
        if self.advice_candidates and not self.advice:
            raise ValueError("advice_candidates needs advice = true (the candidates follow "
                             "the greedy's proposal in the policy's input)")
        if self.advice_candidates and self.task is None:
            raise ValueError("advice_candidates needs a task (the planner's candidates come "
                             "from GeometricGreedy on v1 observations)")
        rollout = self.n_steps * self.n_envs
        if self.batch_size == 0:
            self.batch_size = next(d for d in range(max(1, rollout // 4), 0, -1)
                                   if rollout % d == 0)
        if rollout % self.batch_size:
            raise ValueError(f"{label('batch_size')} must divide n_steps * n_envs = {rollout}, "
                             f"got {self.batch_size}")
        try:
            env = make_env_config(**self.env_arguments())
        except ValueError as e:
            origin = label("env_kwargs")
            raise ValueError(f"{origin}: {e}" if origin != "env_kwargs" else str(e)) from None
        check_greedy_kwargs(env, self.teacher_kwargs, label("teacher_kwargs"))
        if self.teacher_search is not None:
            check_teacher_search(env, self.teacher_search, self.teacher_kwargs,
                                 label("teacher_search"))
        need = self.episode_batches_needed(env.max_steps) * self.n_envs
        if need > SEED_STRIDE:
            raise ValueError(f"the run needs about {need:,} training episodes, more than the "
                             f"{SEED_STRIDE:,} seeds of one training seed: fewer timesteps or "
                             f"episodes, or split the run")
        self._check_memory(env)

    def episode_batches_needed(self, max_steps: int) -> int:
        """Episode batches the run draws from its training seed range (at most)."""
        if self.method == "distill":
            return self.distill_first_episodes + self.distill_iterations * self.distill_episodes \
                + 1
        batches = 1 + -(-self.timesteps // (self.n_envs * max_steps))
        if self.teacher_search is not None:
            batches += -(-(self.teacher_search_episodes + self.teacher_search_refine_episodes
                           * (self.teacher_search_top > 0)) // self.n_envs)
        if self.warm_start is not None:
            batches += self.warm_start_episodes + 1
        return batches

    def _check_memory(self, env: Any) -> None:
        """Refuse a run whose buffers and network would not fit the machine's memory."""
        from .features import advice_size

        n = env.n_fauvs
        d = env.obs_spec.dim + (advice_size(n, self.advice_candidates) if self.advice else 0)
        a = 1 + n
        layers = [d, *self.net_arch]
        params = 2 * sum(i * o + o for i, o in zip(layers, layers[1:])) + \
            self.net_arch[-1] * (3 * n + 2)
        need = 16.0 * params  # weights, gradients and Adam's two moments, float32
        if self.method == "distill":
            slots = (self.distill_first_episodes + self.distill_iterations
                     * self.distill_episodes) * env.max_steps * self.n_envs
            need += 2.0 * slots * (4 * d + 9 * a + 5 * n)
        else:
            need += 4.0 * self.n_steps * self.n_envs * (d + a + 6)
            if self.warm_start is not None:
                need += 2.0 * self.warm_start_episodes * env.max_steps * self.n_envs \
                    * (4 * d + 8 * a + 8)
        copies = self.n_envs * (2 if self.reference is not None else 1)
        need += copies * env.n_fauvs * env.max_steps * 64.0  # the env's per-copy state
        from coopnav_env.world import available_memory

        have = available_memory()
        if have is not None and need > MEMORY_SHARE * have:
            raise ValueError(f"the run needs about {need / 2**30:.1f} GiB of memory (n_envs "
                             f"{self.n_envs}, n_steps {self.n_steps}, net_arch "
                             f"{list(self.net_arch)}), more than {MEMORY_SHARE:.0%} of the "
                             f"{have / 2**30:.1f} GiB available: fewer copies, a shorter "
                             f"rollout or smaller layers")

    # ------------------------------------------------------------------ views
    def env_arguments(self) -> dict[str, Any]:
        """The env keyword arguments: ``env_kwargs``, the estimator, the task's id and the
        budget resolved to vehicle-seconds (:class:`agents.budget.Budget`)."""
        kw = dict(self.env_kwargs)
        kw["estimator"] = self.estimator
        budget = self.surfacing_budget
        if self.task is not None:
            kw["task"] = get_task(self.task).id
            budget = "task" if budget is None else budget
        budget = "fig8" if budget is None else budget
        kw["surfacing_budget"] = Budget.parse(budget).resolve(kw)
        return kw

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d


def check_field(name: str, value: Any) -> Any:
    """``value`` of the :class:`TrainConfig` field ``name``, checked and normalized
    (``ValueError`` naming the field and what it allows)."""
    return check(metas(TrainConfig)[name], name, value)


def _greedy_parameters(env: Any) -> tuple[str, list[str]]:
    """The env's greedy heuristic's class name and keyword parameters."""
    cls = type(make_policy("greedy", env))
    sig = inspect.signature(cls.__init__)
    names = [p.name for p in list(sig.parameters.values())[2:]
             if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return cls.__name__, names


def check_greedy_kwargs(env: Any, kwargs: dict[str, Any], label: str = "teacher_kwargs"
                        ) -> None:
    """``ValueError`` (one line naming ``label``) unless ``kwargs`` are parameters the env's
    greedy heuristic takes, with values it accepts."""
    cls, names = _greedy_parameters(env)
    unknown = sorted(set(kwargs) - set(names))
    if unknown:
        raise ValueError(f"{label}: unknown {cls} parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(unknown)}; allowed: {', '.join(names)}")
    try:
        make_policy("greedy", env, **kwargs)
    except ValueError as e:
        raise ValueError(f"{label}: {e}") from None


def check_teacher_search(env: Any, grid: dict[str, list], base: dict[str, Any],
                         label: str = "teacher_search") -> None:
    """``ValueError`` (one line naming ``label``) unless ``grid`` maps greedy parameters to
    non-empty lists of values the heuristic accepts (on top of ``base``), on a task."""
    if getattr(env, "task", None) is None:
        raise ValueError(f"{label} needs a task (GeometricGreedy runs on v1 observations)")
    if not isinstance(grid, dict) or not grid or not all(
            isinstance(v, list) and v for v in grid.values()):
        raise ValueError(f"{label} must be a table of non-empty lists of GeometricGreedy "
                         f"parameters, got {grid!r}")
    check_greedy_kwargs(env, {k: v[0] for k, v in grid.items()}, label)
    for key, values in grid.items():
        for v in values:
            check_greedy_kwargs(env, {**base, key: v}, f"{label} {key}")
