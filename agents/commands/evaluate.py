"""``coopnav evaluate``: a scheduling policy over many seeded episodes, with 95 % CIs.

``--policy`` is a fixed schedule (``round_robin``: Table I, no surfacing;
``fig7``: FAUV 1 always up; ``fig8``: a random FAUV every 100 s; ``periodic``:
round-robin surfacing at ``--surfacing-per-hour``), the information-greedy
heuristic (``greedy``), the look-ahead planner (``planner``), a trained model
(``PATH/model.zip``; its env settings come from the ``model.json`` beside it)
or, with ``--task``, the task's shipped model (``pretrained``: central,
``pretrained-decentralized``: one actor per agent). Episodes use seeds
``--seed .. --seed + episodes - 1`` (default start ``10**9``: training seeds
are below it; a model evaluated on seeds it was trained on is refused). The policy
has a seed of its own (``--policy-seed``, default 0): an episode's result depends on
its seed and the policy's seed only, not on ``--n-envs`` or ``--seed``'s start.

Printed per policy: the mean CAUV and FAUV eq. 7 errors, the team's seconds
away from depth (surfacing seconds) and number of surfacings, the episode
reward, each with the half-width of its 95 % confidence interval. ``--json``
prints ``{"policy", "episodes", "mean_cauv_error_m", "mean_fauv_error_m",
"surfacing_seconds", "reward", ...}`` (plus ``ci95_*`` half-widths and
details), ``per_episode`` (one dict per episode: its ``seed`` and every metric;
:meth:`agents.evaluation.EvalResult.from_json` rebuilds the result) and, with
``--task``, the normalized ``score`` (0: the task's best fixed schedule, 100: the
privileged reference; :mod:`agents.scores`) with ``score_ci95`` and
``score_pairing`` (``paired`` on the references' seeds, else ``unpaired``), from
the reference values that ship with the task (nothing is rerun).
"""

from __future__ import annotations

import argparse
import json
import math

from coopnav_env.commands.common import nonneg_int, positive_int, require_extra, show_progress

NAME = "evaluate"
OUT_KIND = "file"
HELP = "evaluate a scheduling policy (fixed, greedy or a trained model) with 95% CIs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True,
                   help="round_robin, fig7, fig8, periodic, greedy, planner, privileged, "
                        "pretrained (the task's shipped central model), "
                        "pretrained-decentralized, or PATH/model.zip")
    p.add_argument("--task", default=None, metavar="ID",
                   help="a registered task (coopnav tasks); default: the v0 env of the "
                        "other options")
    p.add_argument("--episodes", type=positive_int, default=100, help="episodes (default 100)")
    p.add_argument("--seed", type=nonneg_int, default=None,
                   help="first episode seed (default 10**9, disjoint from training seeds)")
    p.add_argument("--estimator", default=None,
                   help="env estimator (default alg2, or the model's)")
    p.add_argument("--surfacing-budget", default=None,
                   help="team vehicle-seconds away from depth per episode: a number, 'inf', "
                        "'fig8' or 'task' (default inf, or the model's)")
    p.add_argument("--mission-time", type=float, default=None, metavar="SECONDS",
                   help="episode length in s (default: the env's 600 s, or the model's)")
    p.add_argument("--surfacing-per-hour", type=float, default=None,
                   help="--policy periodic: its budget in vehicle-seconds per hour (default "
                        "750; with --task: the task's budget)")
    p.add_argument("--threshold", type=float, default=None,
                   help="--policy greedy: FAUV position std (m) that triggers surfacing")
    p.add_argument("--policy-seed", type=nonneg_int, default=0, metavar="SEED",
                   help="the policy's own seed (fig8's picks, the planner's imagined "
                        "futures; default 0): with each episode's seed it decides the "
                        "policy's draws, whatever --seed and --n-envs are")
    p.add_argument("--n-envs", type=positive_int, default=100,
                   help="episodes simulated at once (default 100; never changes results)")
    p.add_argument("--actions", choices=("mode", "sample"), default=None,
                   help="a trained model's actions: mode (each component's most likely "
                        "value) or sample (seeded draws per episode, as PPO acts in "
                        "training); default: what its model.json says it is meant for")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--out", metavar="FILE", help="also write the JSON result to FILE (atomic)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def env_kwargs_for(args: argparse.Namespace) -> tuple[dict, dict | None]:
    """The env arguments of this evaluation and the model's metadata (None if not a model)."""
    from ..budget import Budget
    from ..learned.artifacts import PRETRAINED, env_arguments_of

    meta = None
    kw: dict = {}
    if getattr(args, "task", None) is not None:
        from coopnav_env.tasks import get_task

        kw["task"] = get_task(args.task).id
    if args.policy.endswith(".zip"):
        meta = policy_model_meta(args.policy, kw.get("task"))
        if "task" in kw and kw["task"] != meta.get("task", kw["task"]):
            raise ValueError(f"--task {kw['task']}: the model {args.policy} was trained on "
                             f"{meta['task'] or 'the v0 env'} (its metadata); evaluate it on "
                             f"its own task")
        kw = env_arguments_of(meta)
    elif args.policy in PRETRAINED:
        if "task" not in kw:
            raise ValueError(f"--policy {args.policy} needs --task ID (one shipped model per "
                             f"task)")
        meta = policy_model_meta(args.policy, kw["task"])
    if args.estimator is not None:
        kw["estimator"] = args.estimator
    if "task" not in kw:
        kw.setdefault("estimator", "alg2")
    if args.mission_time is not None:
        kw["mission_time"] = args.mission_time
    if args.surfacing_budget is not None:
        kw["surfacing_budget"] = Budget.parse(args.surfacing_budget, "--surfacing-budget"
                                              ).resolve(kw)
    return kw, meta


#: flags only some policies read (argument name -> those policies): given with another
#: policy, such a flag is refused, never silently ignored
POLICY_FLAGS = {"surfacing_per_hour": ("periodic",), "threshold": ("greedy",)}


def policy_model_meta(policy: str, task: str | None) -> dict | None:
    """The ``model.json`` of a model policy (a ``.zip`` path, or ``pretrained`` /
    ``pretrained-decentralized`` of ``task``); None for other policies."""
    from pathlib import Path

    from ..learned.artifacts import PRETRAINED, model_meta, pretrained_path

    if policy.endswith(".zip"):
        if not Path(policy).is_file():
            raise ValueError(f"--policy {policy!r}: no such model file")
        return model_meta(Path(policy))
    if policy in PRETRAINED and task is not None:
        return model_meta(pretrained_path(task, PRETRAINED[policy]))
    return None


def check_training_seeds(meta: dict, seed: int, episodes: int) -> None:
    """ValueError when seeds ``seed .. seed + episodes - 1`` overlap the model's training
    seeds (``meta``: its ``model.json``; :func:`agents.seeds.check_disjoint`)."""
    from ..seeds import check_disjoint, training_seed_range

    check_disjoint(training_seed_range(meta), seed, episodes,
                   f"--seed {seed} with --episodes {episodes}")


def _setup(args: argparse.Namespace) -> tuple[int, dict, dict | None, dict]:
    """The first seed, env arguments, model metadata and policy arguments of ``args``,
    each checked (``ValueError`` naming the flag)."""
    from estimators.validation import number

    from ..registry import policy_names
    from ..seeds import EVAL_SEED

    for name, users in POLICY_FLAGS.items():
        if getattr(args, name) is not None and args.policy not in users:
            flag = "--" + name.replace("_", "-")
            raise ValueError(f"{flag} applies to --policy {' or '.join(users)} only, got "
                             f"--policy {args.policy}")
    model = args.policy.endswith(".zip") or args.policy.startswith("pretrained")
    if getattr(args, "actions", None) is not None and not model:
        raise ValueError(f"--actions applies to a trained model (--policy pretrained, "
                         f"pretrained-decentralized or PATH.zip), got --policy {args.policy}")
    if model:
        require_extra("rl", "torch", "stable_baselines3", what="coopnav evaluate --policy MODEL")
    elif args.policy not in policy_names():
        raise ValueError(f"--policy must be one of {', '.join(policy_names())} or a path to "
                         f"a model .zip, got {args.policy!r}")
    seed = EVAL_SEED if args.seed is None else args.seed
    kw, meta = env_kwargs_for(args)
    if meta is not None:
        check_training_seeds(meta, seed, args.episodes)
    extra: dict = {}
    if args.policy == "periodic":
        rate = args.surfacing_per_hour
        extra["surfacing_seconds_per_hour"] = (
            ("budget" if "task" in kw else 750.0) if rate is None else
            number("--surfacing-per-hour", rate, 0.0, lo_open=True))
    if args.threshold is not None:
        extra["threshold_m"] = number("--threshold", args.threshold, 0.0)
    if getattr(args, "actions", None) is not None:
        extra["actions"] = args.actions
    return seed, kw, meta, extra


def check(args: argparse.Namespace) -> None:
    """Every flag, before any output exists: the policy and its flags, the env arguments
    (as the env checks them), the model's seeds, and the memory the episodes need."""
    from coopnav_env.env import make_env_config
    from coopnav_env.world import check_memory, check_scenario_memory, run_bytes

    _, kw, _, _ = _setup(args)
    config = make_env_config(**kw)
    copies = min(args.n_envs, args.episodes)
    check_scenario_memory(config.scenario, copies, "--n-envs", "--mission-time")
    # the per-episode metrics (6 float64 columns, gathered then joined)
    check_memory("--episodes", args.episodes, 6 * 8 * 2,
                 fixed=copies * run_bytes(config.scenario))


def run(args: argparse.Namespace) -> int:
    from coopnav_env.io import atomic_write_json

    from ..evaluation import evaluate_policy
    from ..registry import make_policy
    from ..report import format_table

    seed, kw, meta, extra = _setup(args)
    policy = make_policy(args.policy, kw, seed=args.policy_seed, **extra)
    res = evaluate_policy(policy, episodes=args.episodes, seed=seed, env_kwargs=kw,
                          n_envs=args.n_envs, progress=show_progress(args), name=args.policy)
    summary = res.summary()
    summary["policy_seed"] = args.policy_seed
    if hasattr(policy, "actions"):
        summary["actions"] = policy.actions
    if res.task is not None:
        from ..scores import score_fields

        summary.update(score_fields(res))
    if args.out:
        atomic_write_json(args.out, summary)
    if args.json:
        from coopnav_env.io import to_jsonable

        print(json.dumps(to_jsonable(summary), indent=2))
    else:
        print(format_table([res], baseline=None))
        settings = ", ".join(f"{k} {'inf' if v == math.inf else v}" for k, v in kw.items())
        acts = f"; {policy.actions} actions" if hasattr(policy, "actions") else ""
        print(f"{args.episodes} episodes, seeds {seed}..{seed + args.episodes - 1}; env: "
              f"{settings}{acts}; {res.seconds:.1f} s")
        if res.task is not None:
            print(score_line(summary))
    return 0


def score_line(summary: dict) -> str:
    """The score sentence under the table (``score_fields``'s keys of ``summary``)."""
    ref = summary.get("score_references")
    if summary.get("score") is None:
        return f"score: n/a ({summary['score_pairing'].removeprefix('undefined: ')})"
    ci = summary.get("score_ci95")
    pm = "" if ci is None else f" ± {ci:.1f}"
    return (f"score {summary['score']:.1f}{pm} ({summary['score_pairing']}; 0 = "
            f"{ref['best_fixed']} {ref['e_fixed_m']:.3f} m, 100 = privileged "
            f"{ref['e_priv_m']:.3f} m, on {ref['episodes']} episodes from seed {ref['seed']})")
