"""``coopnav train``: SB3 PPO training of the surfacing and ranging scheduler.

Trains one central scheduler (the CAUV's range target and every FAUV's
surfacing command; ``MultiDiscrete``) with Stable-Baselines3 PPO on the
batched vector env, with the surfacing budget shield (``--surfacing-budget``,
default ``fig8``: the time the Fig. 8 schedule spends away from depth).
Writes to ``--out DIR``: ``train_config.json``, periodic checkpoints
(``checkpoints/``), CSV and TensorBoard logs (``logs/``), and the final
``model.zip`` with its ``model.json``. ``--resume`` continues an interrupted
run from its latest checkpoint to the same ``--timesteps``. Training seeds are
``seed * 10**7 + episode``, all below ``10**9`` (evaluation starts there).
With ``--task ID`` the task gives the scenario, budget and v1 observations
and ``agents/train_configs/ID.toml`` (its ``[central]`` or ``[decentralized]``
table) the hyperparameters; flags given on the command line override the file,
so ``coopnav train --task coopnav/Spread-v1 --out runs/spread`` retrains the
shipped Spread model. ``--method distill`` imitates the look-ahead planner
(DAgger) instead of running PPO (the ``[central.distill]`` keys of the task's
config). See :mod:`agents.training`.
"""

from __future__ import annotations

import argparse
import json

from coopnav_env.commands.common import positive_int, require_extra, show_progress

NAME = "train"
OUT_KIND = "dir-add"
HELP = ("train a surfacing/ranging scheduler with SB3 PPO or by distilling the planner "
        "(checkpoints, logs, resume)")


def _budget(text: str) -> str:
    if text in ("fig8", "inf", "task"):
        return text
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of vehicle-seconds, 'inf', "
                                         f"'fig8' or 'task', got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return text


#: v0 defaults of the command line (no --task), as before tasks existed
V0_DEFAULTS = {"n_envs": 64, "surfacing_budget": "fig8",
               "env_kwargs": {"reward_mode": "error", "surfacing_cost": 0.01}}
#: flags that go into the env arguments rather than TrainConfig fields
ENV_FLAGS = ("mission_time", "reward_mode", "surfacing_cost")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", default=None, metavar="ID",
                   help="a registered task (coopnav tasks): its scenario, budget and v1 "
                        "observations, and its training config agents/train_configs/ID.toml "
                        "(flags given here override the file)")
    p.add_argument("--scheduler", choices=("central", "decentralized"), default="central",
                   help="central (one MultiDiscrete actor) or decentralized (a CAUV actor and "
                        "one FAUV actor shared by the FAUVs; default central)")
    p.add_argument("--algo", choices=("ppo",), default=None, help="RL algorithm (ppo)")
    p.add_argument("--method", choices=("ppo", "distill"), default=None,
                   help="ppo, or distill: DAgger imitation of the look-ahead planner into the "
                        "PPO policy network (the task config's [central.distill] keys; "
                        "default: the config's method, else ppo)")
    p.add_argument("--estimator", default=None, help="estimator of the env (default alg2)")
    p.add_argument("--timesteps", type=positive_int, default=None,
                   help="total env steps (slots) to train on (required without a task "
                        "config)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=None,
                   help="training seed in [0, 99] (episode seeds seed*10**7 + e; default 0)")
    p.add_argument("--n-envs", type=positive_int, default=None,
                   help="copies in the batched vector env (default 64; a task: its config)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its latest checkpoint")
    p.add_argument("--surfacing-budget", type=_budget, default=None,
                   help="team vehicle-seconds away from depth per episode: a number, 'inf', "
                        "'fig8' (v0 default: what the Fig. 8 schedule uses) or 'task' (the "
                        "task's budget, the default with --task)")
    p.add_argument("--no-shield", action="store_true", default=None,
                   help="no budget shield (only the env's own budget mask; implies --no-events)")
    p.add_argument("--no-events", action="store_true", default=None,
                   help="per-slot surfacing commands instead of whole surfacing events")
    p.add_argument("--reference", choices=("none", "round_robin", "periodic", "greedy"),
                   default=None,
                   help="difference reward against this schedule played on the same seeds "
                        "(variance reduction; default none)")
    p.add_argument("--warm-start", choices=("none", "greedy", "planner"), default=None,
                   help="behaviour cloning before PPO of the greedy heuristic (GeometricGreedy "
                        "on v1 observations) or of the look-ahead planner (default none)")
    p.add_argument("--warm-start-episodes", type=positive_int, default=None,
                   help="episode batches (of --n-envs episodes) played by the teacher")
    p.add_argument("--warm-start-epochs", type=positive_int, default=None,
                   help="behaviour-cloning passes over the teacher's data (default 20)")
    p.add_argument("--warm-start-cache", default=None, metavar="FILE.npz",
                   help="cache of the teacher's data: read when it matches (same teacher, "
                        "seeds and env), else written (the planner's data take minutes)")
    p.add_argument("--teacher-search-episodes", type=positive_int, default=None,
                   help="training episodes per candidate of the config's teacher_search grid")
    p.add_argument("--no-teacher-search", action="store_true",
                   help="skip the config's search of the greedy teacher's parameters")
    p.add_argument("--mission-time", type=float, default=None, metavar="SECONDS",
                   help="episode length in s (default: the env's, 600, or the task's)")
    p.add_argument("--reward-mode", choices=("error", "uncertainty"), default=None,
                   help="env reward (default error: the CAUV's true error, training only)")
    p.add_argument("--surfacing-cost", type=float, default=None,
                   help="env reward cost per vehicle-second away from depth (default 0.01; "
                        "a task: its own, 0)")
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="STEPS",
                   help="timesteps between checkpoints (default: about 10 per run)")
    p.add_argument("--n-steps", type=positive_int, default=None,
                   help="PPO rollout length per copy (default 120)")
    p.add_argument("--batch-size", type=positive_int, default=None,
                   help="PPO minibatch size (default: a quarter of a rollout)")
    p.add_argument("--n-epochs", type=positive_int, default=None,
                   help="PPO epochs per rollout (default 10)")
    p.add_argument("--learning-rate", type=float, default=None, help="PPO learning rate")
    p.add_argument("--gamma", type=float, default=None, help="discount (default 0.99)")
    p.add_argument("--ent-coef", type=float, default=None, help="entropy bonus (default 0.01)")
    p.add_argument("--clip-range", type=float, default=None, help="PPO clip range (0.2)")
    p.add_argument("--net-arch", type=positive_int, nargs="+", default=None,
                   metavar="UNITS", help="hidden layers of the actor and critic (default 64 64)")
    p.add_argument("--torch-threads", type=positive_int, default=None,
                   help="torch intra-op threads (default 1: the env uses the other core)")
    p.add_argument("--distill-iterations", type=int, default=None, metavar="K",
                   help="distill: DAgger iterations after the teacher's own episodes")
    p.add_argument("--distill-first-episodes", type=positive_int, default=None,
                   help="distill: episode batches played by the teacher first")
    p.add_argument("--distill-episodes", type=positive_int, default=None,
                   help="distill: episode batches per DAgger iteration")
    p.add_argument("--distill-epochs", type=positive_int, default=None,
                   help="distill: passes over the aggregated data per iteration")
    p.add_argument("--distill-surface-slots", choices=("all", "teacher"), default=None,
                   help="distill: slots that teach the surfacing commands (all, or only "
                        "those where the teacher weighs surfacing)")
    p.add_argument("--distill-surface-labels", choices=("action", "value"), default=None,
                   help="distill: a surfacing start taught by the teacher's choice or by "
                        "the value of its scores (soft labels)")
    p.add_argument("--distill-temperature", type=float, default=None,
                   help="distill: soft labels' temperature, in medians of the score gaps")
    p.add_argument("--advice-candidates", action="store_true", default=None,
                   help="with advice: the greedy's gains and surfacing eligibility (what the "
                        "planner chooses among) in the policy's input too")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


_FIELDS = ("algo", "estimator", "timesteps", "seed", "n_envs", "surfacing_budget", "reference",
           "warm_start", "warm_start_episodes", "warm_start_epochs", "warm_start_cache",
           "teacher_search_episodes",
           "checkpoint_every",
           "n_steps", "batch_size", "n_epochs", "learning_rate", "gamma", "ent_coef",
           "clip_range", "net_arch", "torch_threads", "distill_iterations",
           "distill_first_episodes", "distill_episodes", "distill_epochs",
           "distill_surface_slots", "distill_surface_labels", "distill_temperature")


def config_from_args(args: argparse.Namespace):
    """The :class:`agents.training.TrainConfig` of the command line: the v0 defaults (or
    the task's config file), then every flag given explicitly."""
    from ..training import TrainConfig, task_train_config

    fields: dict = {}
    if args.task is not None:
        from coopnav_env.tasks import get_task

        task = get_task(args.task).id
        fields.update(task_train_config(task, args.scheduler, args.method))
        fields.setdefault("surfacing_budget", "task")
    else:
        task = None
        fields.update({k: (dict(v) if isinstance(v, dict) else v)
                       for k, v in V0_DEFAULTS.items()})
    env_kwargs = dict(fields.pop("env_kwargs", {}))
    explicit: list[str] = []
    if args.method is not None:
        fields["method"] = args.method
        explicit += ["--method", args.method]
    for name in _FIELDS:
        v = getattr(args, name)
        if v is None:
            continue
        flag = "--" + name.replace("_", "-")
        explicit += [flag] + ([str(x) for x in v] if isinstance(v, list) else [str(v)])
        if name in ("reference", "warm_start") and v == "none":
            v = None
        if name == "surfacing_budget" and v not in ("fig8", "inf", "task"):
            v = float(v)
        if name == "batch_size":
            v = int(v)
        fields[name] = v
    for name in ENV_FLAGS:
        v = getattr(args, name)
        if v is not None:
            env_kwargs[name] = v
            explicit += ["--" + name.replace("_", "-"), str(v)]
    if args.no_teacher_search:
        fields["teacher_search"] = None
        explicit.append("--no-teacher-search")
    if args.advice_candidates:
        fields["advice"] = fields["advice_candidates"] = True  # the candidates are advice
        explicit.append("--advice-candidates")
    if args.no_shield:
        fields["shield"] = False
        fields["events"] = False
        explicit.append("--no-shield")
    elif args.no_events:
        fields["events"] = False
        explicit.append("--no-events")
    if fields.get("method") == "distill" and args.timesteps is None:
        fields["timesteps"] = 0  # no PPO phase (the table's timesteps are PPO's)
    if "timesteps" not in fields:
        raise ValueError("--timesteps is required (no task config gives it)")
    head = ["coopnav", "train"] + (["--task", task] if task else []) + \
        (["--scheduler", args.scheduler] if args.scheduler != "central" else [])
    cfg = TrainConfig(out=args.out, task=task, scheduler=args.scheduler,
                      env_kwargs=env_kwargs, **fields)
    cfg.command = " ".join(head + ["--out", str(args.out)] + explicit)
    return cfg


def run(args: argparse.Namespace) -> int:
    require_extra("rl", "torch", "stable_baselines3", what="coopnav train")
    from ..training import train

    cfg = config_from_args(args)
    res = train(cfg, resume=args.resume, progress=show_progress(args))
    meta = json.loads((res.model_path.parent / "model.json").read_text())
    print(f"trained {res.timesteps} steps in {res.wall_seconds:.1f} s "
          f"({meta['steps_per_second']:.0f} steps/s in "
          f"{'the distillation' if meta.get('method') == 'distill' else 'PPO'}, env "
          f"{100 * meta['env_share']:.0f} %; load average "
          f"{meta['load_average'][0]:.2f} on {meta['cpu_count']} cores)"
          + (f", resumed from {res.resumed_from}" if res.resumed_from else ""))
    print(f"wrote {res.model_path} and {res.model_path.with_suffix('.json')}")
    return 0
