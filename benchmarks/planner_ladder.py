"""The planner against greedy on training seeds: is it behind on any task?

Per task (``--tasks``, default all), greedy and the look-ahead planner play the same
``--episodes`` training episodes (seeds from ``--seed``, default 0; the evaluation seeds
from 10**9 are refused: nothing is tuned on them), in batches of ``--n-envs``. Printed per
task: each policy's mean CAUV error, the planner's paired change against greedy with its
95 % CI, its decision_ms and surfacing seconds. ``--variant NAME:KEY=VALUE,...`` adds
planner settings to compare on the same episodes (e.g. ``--variant rh5:range_horizon=5``,
``--variant joint:search=joint``), each paired against greedy and against the default
planner; ``--out`` writes the per-episode errors as JSON::

    python benchmarks/planner_ladder.py --episodes 300 --out planner_ladder.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import coopnav_env  # noqa: F401  (registers the tasks)
from agents.evaluation import TRAIN_SEED_LIMIT, evaluate_policy, make_policy, paired_change


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME:KEY=VALUE,...`` -> (NAME, {KEY: VALUE}) (values read as JSON where they
    parse, else kept as strings)."""
    name, _, spec = text.partition(":")
    if not name or not spec:
        raise ValueError(f"--variant must be NAME:KEY=VALUE[,KEY=VALUE...], got {text!r}")
    kwargs = {}
    for item in spec.split(","):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"--variant {text!r}: {item!r} is not KEY=VALUE")
        try:
            kwargs[key] = json.loads(value)
        except json.JSONDecodeError:
            kwargs[key] = value
    return name, kwargs


def ladder(task: str, episodes: int, seed: int, n_envs: int, variants: dict[str, dict],
           mission_time: float | None = None) -> dict:
    """greedy, the planner and its variants on the same training episodes of ``task``
    (``mission_time``: shorter episodes than the task's)."""
    kw = {"task": task} | ({"mission_time": mission_time} if mission_time else {})
    runs = {"greedy": ("greedy", {}), "planner": ("planner", {})}
    runs |= {name: ("planner", v) for name, v in variants.items()}
    res = {name: evaluate_policy(make_policy(pol, kw, **extra), episodes=episodes, seed=seed,
                                 env_kwargs=kw, n_envs=n_envs, name=name)
           for name, (pol, extra) in runs.items()}
    out = {"task": task, "episodes": episodes, "seed": seed, "rows": {}}
    for name, r in res.items():
        row = {"cauv_error_m": r.mean("cauv_error_m"), "decision_ms": r.decision_ms,
               "surfacing_seconds": r.mean("surfacing_seconds"),
               "per_episode": r.per_episode["cauv_error_m"].tolist()}
        if name != "greedy":
            row["vs_greedy_pct"] = paired_change(r, res["greedy"])
        if name not in ("greedy", "planner"):
            row["vs_planner_pct"] = paired_change(r, res["planner"])
        out["rows"][name] = row
    return out


def main(argv: list[str] | None = None) -> int:
    from coopnav_env.tasks import task_ids

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=None, metavar="ID")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--seed", type=int, default=0, help="first training seed (default 0)")
    p.add_argument("--n-envs", type=int, default=100)
    p.add_argument("--variant", action="append", default=[], metavar="NAME:KEY=VALUE,...")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    try:
        variants = dict(parse_variant(v) for v in args.variant)
        tasks = args.tasks or list(task_ids())
        bad = [t for t in tasks if t not in task_ids()]
        if bad:
            raise ValueError(f"unknown task(s) {', '.join(bad)}; allowed: "
                             f"{', '.join(task_ids())}")
        if args.episodes < 1 or args.n_envs < 1:
            raise ValueError("--episodes and --n-envs must be >= 1")
        if not 0 <= args.seed or args.seed + args.episodes > TRAIN_SEED_LIMIT:
            raise ValueError(f"--seed and --episodes must stay within the training seeds "
                             f"[0, {TRAIN_SEED_LIMIT}) (nothing is tuned on evaluation seeds)")
        if args.out is not None and not args.out.parent.is_dir():
            raise ValueError(f"--out {args.out}: no such folder")
    except ValueError as e:
        print(f"planner_ladder: error: {e}", file=sys.stderr)
        return 2
    docs = []
    for task in tasks:
        doc = ladder(task, args.episodes, args.seed, min(args.n_envs, args.episodes), variants)
        docs.append(doc)
        for name, row in doc["rows"].items():
            line = f"{task:28s} {name:12s} CAUV {row['cauv_error_m']:.4f} m  " \
                   f"{row['decision_ms']:7.2f} ms  surfacing {row['surfacing_seconds']:6.1f} s"
            if "vs_greedy_pct" in row:
                d, h = row["vs_greedy_pct"]
                line += f"  vs greedy {d:+.1f} ± {h:.1f} %"
            if "vs_planner_pct" in row:
                d, h = row["vs_planner_pct"]
                line += f"  vs planner {d:+.1f} ± {h:.1f} %"
            print(line, flush=True)
        if args.out is not None:
            from coopnav_env.io import atomic_write_json

            atomic_write_json(args.out, {"tasks": docs})
    return 0


if __name__ == "__main__":
    sys.exit(main())
