"""``coopnav sweep``: a parameter sweep in batched chunks, on local processes or Ray."""

from __future__ import annotations

import argparse

from .common import show_progress

NAME = "sweep"
OUT_KIND = "dir-add"
HELP = "run a parameter sweep (TOML) in chunks on local processes or Ray; resumable"
DESCRIPTION = (HELP + ". See coopnav_env.sweep for the file format; finished chunks are kept "
               "in OUT/chunks and not recomputed when the sweep is run again.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", metavar="CONFIG.toml", help="sweep description")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes / Ray CPUs (default: all cores)")
    p.add_argument("--out", default="results/sweep", metavar="DIR")
    p.add_argument("--quiet", action="store_true")


def check(args: argparse.Namespace) -> None:
    """``--workers`` and the sweep file."""
    from ..sweep import load_sweep

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be a positive integer, got {args.workers}")
    load_sweep(args.config)


def run(args: argparse.Namespace) -> int:
    from ..sweep import load_sweep, run_sweep

    spec = load_sweep(args.config)
    rows = run_sweep(spec, args.out, backend=args.backend, workers=args.workers,
                     progress=show_progress(args))
    keys = [k for k in rows[0] if k not in ("cauv_variance", "cauv_ci95_m", "runs")]
    print("  ".join(f"{k:>16s}" for k in keys))
    for r in rows:
        print("  ".join(f"{r[k]:>16.3f}" if isinstance(r[k], float) else f"{str(r[k]):>16s}"
                        for k in keys))
    print(f"wrote {args.out}/sweep.csv")
    return 0
