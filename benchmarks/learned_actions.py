"""Mode against sampled actions for the shipped learned schedulers (or given model files).

Each model is evaluated both ways on the same seeds (default: 300 from 10**9, the
evaluation seeds) and the paired difference of the CAUV error is printed with its 95 % CI
and the verdict of :func:`agents.learned.actions.compare_actions`::

    python benchmarks/learned_actions.py --episodes 300
    python benchmarks/learned_actions.py --models runs/ppo/model.zip --episodes 300

Writes ``--out`` (JSON, atomic) with every row.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import coopnav_env  # noqa: F401  (registers the tasks)
from agents import EVAL_SEED
from agents.learned.actions import compare_actions
from agents.learned.artifacts import PRETRAINED_DIR
from coopnav_env.io import atomic_write_json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=None,
                    help="model zips (default: every shipped model)")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--out", default=None, help="JSON file of the rows")
    args = ap.parse_args()
    if args.episodes < 2:
        raise SystemExit("--episodes must be >= 2 (a paired CI needs two episodes)")
    models = [Path(m) for m in args.models] if args.models else \
        sorted(PRETRAINED_DIR.glob("*/*.zip"))
    print(f"load average {os.getloadavg()[0]:.1f}; {args.episodes} seeds from {args.seed}")
    print("| model | meant for | mode (m) | sample (m) | sample - mode (m) | agree |")
    print("|---|---|---|---|---|---|")
    rows = []
    for m in models:
        c = compare_actions(m, episodes=args.episodes, seed=args.seed)
        name = f"{m.parent.name}/{m.name}" if m.parent.parent == PRETRAINED_DIR else str(m)
        row = {"model": name, "intended": c.intended,
               "mode_cauv_error_m": c.mode.mean("cauv_error_m"),
               "mode_ci95_m": c.mode.ci("cauv_error_m"),
               "sample_cauv_error_m": c.sample.mean("cauv_error_m"),
               "sample_ci95_m": c.sample.ci("cauv_error_m"),
               "mode_surfacing_seconds": c.mode.mean("surfacing_seconds"),
               "sample_surfacing_seconds": c.sample.mean("surfacing_seconds"),
               "difference_m": c.difference_m, "ci95_difference_m": c.ci95_m,
               "agree": c.agree, "message": c.message(name)}
        rows.append(row)
        print(f"| {name} | {c.intended} | {row['mode_cauv_error_m']:.3f} "
              f"({row['mode_surfacing_seconds']:.0f} veh-s) | {row['sample_cauv_error_m']:.3f} "
              f"({row['sample_surfacing_seconds']:.0f} veh-s) | {c.difference_m:+.3f} ± "
              f"{c.ci95_m:.3f} | {'yes' if c.agree else '**no**'} |", flush=True)
    if args.out:
        atomic_write_json(args.out, {"episodes": args.episodes, "seed": args.seed,
                                     "rows": rows})


if __name__ == "__main__":
    main()
