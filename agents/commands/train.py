"""``coopnav train``: train a surfacing and ranging scheduler (SB3 PPO or DAgger distillation).

Trains one central scheduler (the CAUV's range target and every FAUV's surfacing command;
``MultiDiscrete``) or a decentralized one on the batched vector env, with the surfacing
budget shield. The flags are generated from the training config's fields
(:class:`agents.learned.config.TrainConfig`: each field's help, type, range and resume
rule is declared once). With ``--task ID`` the task gives the scenario, budget and v1
observations and ``agents/train_configs/ID.toml`` (its ``[central]`` or
``[decentralized]`` table) the hyperparameters; ``--config FILE`` reads a file of one's
own of that layout instead; flags given on the command line override the file, so
``coopnav train --task coopnav/Spread-v1 --out runs/spread`` retrains the shipped Spread
model. Everything (flags, files, env, teacher, output folder, resume) is checked before
any output exists. Writes to ``--out DIR``: ``train_config.json``, checkpoints, logs and
the final ``model.zip`` with its ``model.json`` (:mod:`agents.learned.plan`).
``--resume`` continues an interrupted run from its latest checkpoint to the same
``--timesteps`` (a finished run is reported, not started again).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from coopnav_env.commands.common import require_extra, show_progress

NAME = "train"
OUT_KIND = "dir-add"
HELP = ("train a surfacing/ranging scheduler with SB3 PPO or by distilling the planner "
        "(checkpoints, logs, resume)")
DESCRIPTION = HELP + (". With --task ID (or --config FILE) the config file sets the "
                      "hyperparameters; flags override it.")

#: flags that go into the env arguments rather than TrainConfig fields: (metavar, help)
ENV_FLAGS = {"mission_time": ("SECONDS", "episode length in s (default: the env's 600 s, or "
                                         "the task's)"),
             "reward_mode": ("{error,uncertainty}", "env reward (default error: the CAUV's "
                                                    "true error, training only)"),
             "surfacing_cost": ("X", "env reward cost per vehicle-second away from depth "
                                     "(default 0.01; a task: its own)")}


def _defaults() -> dict[str, str]:
    from ..learned.config import TrainConfig

    def text(v: Any) -> str:
        return "none" if v is None else ("on" if v else "off") if isinstance(v, bool) \
            else " ".join(map(str, v)) if isinstance(v, tuple) else str(v)

    return {f.name: text(f.default) for f in dataclasses.fields(TrainConfig)
            if f.default is not dataclasses.MISSING}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..learned.config import TrainConfig
    from ..learned.schema import add_flags

    p.add_argument("--task", default=None, metavar="ID",
                   help="a registered task (coopnav tasks): its scenario, budget and v1 "
                        "observations, and its training config agents/train_configs/ID.toml "
                        "(flags given here override the file)")
    p.add_argument("--config", default=None, metavar="FILE.toml",
                   help="a training config of one's own, instead of the task's file: "
                        "[central] and/or [decentralized] tables of training fields (as in "
                        "agents/train_configs/), optionally task = ID at the top")
    p.add_argument("--scheduler", default=None, metavar="{central,decentralized}",
                   help="central (one MultiDiscrete actor) or decentralized (a CAUV actor and "
                        "one FAUV actor shared by the FAUVs; default central)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its latest checkpoint")
    add_flags(p, TrainConfig, _defaults())
    for name, (metavar, help_) in ENV_FLAGS.items():
        p.add_argument("--" + name.replace("_", "-"), dest=name, default=None,
                       metavar=metavar, help=help_)
    p.add_argument("--no-teacher-search", action="store_true",
                   help="skip the config's search of the greedy teacher's parameters")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _env_flags(args: argparse.Namespace) -> dict[str, Any]:
    from coopnav_env.env import REWARD_MODES

    from ..learned.schema import Meta, from_text

    kinds = {"mission_time": Meta("", "float"), "surfacing_cost": Meta("", "float"),
             "reward_mode": Meta("", "choice", choices=REWARD_MODES)}
    return {name: from_text(kinds[name], "--" + name.replace("_", "-"), getattr(args, name))
            for name in ENV_FLAGS if getattr(args, name, None) is not None}


def _command(args: argparse.Namespace, task: str | None, scheduler: str) -> str:
    """The command line as given (the flags set explicitly, in the fields' order)."""
    from ..learned.config import TrainConfig
    from ..learned.schema import flag_of, metas

    words = ["coopnav", "train"] + (["--task", task] if task else []) + \
        (["--config", str(args.config)] if args.config else []) + \
        (["--scheduler", scheduler] if scheduler != "central" else []) + ["--out", str(args.out)]
    for name, meta in metas(TrainConfig).items():
        v = getattr(args, name, None) if meta.flag else None
        if v is True or v is False:
            words.append(flag_of(name) if v else "--no-" + name.replace("_", "-"))
        elif v is not None:
            words += [flag_of(name)] + (list(v) if isinstance(v, list) else [v])
    for name in ENV_FLAGS:
        if getattr(args, name, None) is not None:
            words += ["--" + name.replace("_", "-"), getattr(args, name)]
    if args.no_teacher_search:
        words.append("--no-teacher-search")
    return " ".join(words)


def config_from_args(args: argparse.Namespace) -> tuple[Any, dict[str, str]]:
    """The :class:`~agents.learned.config.TrainConfig` of the command line (the task's or
    ``--config`` file, then every flag given explicitly) and where each field came from.

    Raises
    ------
    ValueError
        One line naming the flag or the file (and table and key).
    """
    from coopnav_env.tasks import get_task

    from ..learned.config import TrainConfig
    from ..learned.config_files import read_config_file, train_config_path
    from ..learned.schema import check, flag_of, given_flags, metas

    scheduler = check(metas(TrainConfig)["scheduler"], "scheduler", args.scheduler or "central",
                      "--scheduler")
    flags = given_flags(args, TrainConfig)
    origins = {k: flag_of(k) for k in flags}
    task = get_task(args.task).id if args.task is not None else None
    path = Path(args.config) if args.config is not None else \
        train_config_path(task) if task is not None else None
    fields: dict[str, Any] = {}
    if path is not None and (args.config is not None or path.is_file()):
        fields, file_origins, file_task = read_config_file(path, scheduler, flags.get("method"),
                                                           task)
        if task is None and file_task is not None:
            task = get_task(file_task).id  # checked by read_config_file
        origins = {**file_origins, **origins}
    env_kwargs = dict(fields.pop("env_kwargs", {}))
    fields.update(flags)
    env_flags = _env_flags(args)
    if env_flags:
        origins.pop("env_kwargs", None)  # an env error then names its argument
    env_kwargs.update(env_flags)
    if args.no_teacher_search:
        fields["teacher_search"] = None
    if flags.get("advice_candidates") and "advice" not in flags:
        fields["advice"] = True  # the candidates are advice
    if flags.get("shield") is False and "events" not in flags:
        fields["events"] = False  # the events adapter shields by itself
    if fields.get("method") == "distill" and "timesteps" not in flags:
        fields["timesteps"] = 0  # no PPO phase (the table's timesteps are PPO's)
    if "timesteps" not in fields:
        raise ValueError("--timesteps is required (no task config gives it)")
    cfg = TrainConfig(out=args.out, task=task, scheduler=scheduler, env_kwargs=env_kwargs,
                      **fields)
    cfg.command = _command(args, task, scheduler)
    return cfg, origins


def check(args: argparse.Namespace) -> None:
    """The CLI's check phase: every check of ``coopnav train`` (flags, files, env, teacher,
    output folder, resume; nothing written yet) and the ``rl`` extra; the
    :class:`agents.learned.plan.Plan` to run is kept on ``args`` for :func:`run`."""
    from ..learned.plan import prepare

    cfg, origins = config_from_args(args)
    args.plan = prepare(cfg, args.resume, origins)
    require_extra("rl", "torch", "stable_baselines3", what="coopnav train")


def run(args: argparse.Namespace) -> int:
    plan = getattr(args, "plan", None)
    if plan is None:  # called without the CLI's check phase
        check(args)
        plan = args.plan
    if plan.finished is not None:
        res = plan.finished
        print(f"{plan.out} holds a finished run ({res.timesteps} timesteps in "
              f"{res.model_path.name}); nothing to resume")
        return 0
    from ..learned.run import execute

    res = execute(plan, progress=show_progress(args))
    meta = json.loads((res.model_path.parent / "model.json").read_text())
    print(f"trained {res.timesteps} steps in {res.wall_seconds:.1f} s "
          f"({meta['steps_per_second']:.0f} steps/s in "
          f"{'the distillation' if meta.get('method') == 'distill' else 'PPO'}, env "
          f"{100 * meta['env_share']:.0f} %; load average "
          f"{meta['load_average'][0]:.2f} on {meta['cpu_count']} cores)"
          + (f", resumed from {res.resumed_from}" if res.resumed_from else ""))
    print(f"wrote {res.model_path} and {res.model_path.with_suffix('.json')}")
    return 0
