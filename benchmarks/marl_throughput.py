"""Throughput of the MARL routes, side by side in one run (ratios, not absolute figures).

    PYTHONPATH=$PWD python benchmarks/marl_throughput.py [--batch 1024] [--rounds 3]

1. The native TorchRL env (:mod:`coopnav_env.torchrl_env`, random actions collected with
   ``env.rollout``) against the raw vector env it wraps, alternated, at ``--batch`` copies,
   on every suite task. Target: >= 50 % of the vector env's team steps/s.
2. The single PettingZoo env against MPE simple_spread (``mpe2``), alternated, on v0 and
   every task. Target: >= 1.2x.

Prints the load average beside the figures (other work on the machine changes both sides
of a ratio alike only roughly: compare ratios from quiet runs).
"""

from __future__ import annotations

import argparse
import os

from coopnav_env.bench import bench_env_vs_mpe, bench_torchrl
from coopnav_env.tasks import suite_tasks


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=2.0, help="per env/MPE round")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args()
    out: dict = {"load_average_start": os.getloadavg()[0], "torchrl": {}, "env_vs_mpe": {}}
    for t in suite_tasks():
        r = bench_torchrl(B=args.batch, steps=args.steps, rounds=args.rounds, task=t.id)
        if r is None:
            print("torchrl is not installed: pip install 'coopnav[marl]'")
            break
        out["torchrl"][t.id] = r
        print(f"{t.id:26s} TorchRL env {r['torchrl_env_steps_per_s']:8.0f} / vector env "
              f"{r['vector_env_steps_per_s']:8.0f} team steps/s at B = {args.batch}: "
              f"{100 * r['ratio']:.0f} % (rounds: "
              + ", ".join(f"{100 * x:.0f} %" for x in r["ratios_per_round"]) + ")", flush=True)
    for task in [None] + [t.id for t in suite_tasks()]:
        r = bench_env_vs_mpe(rounds=args.rounds, seconds=args.seconds, task=task)
        if r is None:
            print("mpe2 is not installed: pip install 'coopnav[bench]'")
            break
        out["env_vs_mpe"][task or "coopnav_v0"] = r
        print(f"{task or 'coopnav_v0 (Alg2)':26s} PettingZoo env / MPE simple_spread: "
              + ", ".join(f"{e:.0f}/{m:.0f} = {x:.2f}x" for e, m, x in
                          zip(r["env_steps_per_s"], r["mpe_steps_per_s"], r["ratios"])),
              flush=True)
    out["load_average_end"] = os.getloadavg()[0]
    print(f"load average: {out['load_average_start']:.2f} at the start, "
          f"{out['load_average_end']:.2f} at the end")
    if args.json:
        from coopnav_env.io import atomic_write_json

        atomic_write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
