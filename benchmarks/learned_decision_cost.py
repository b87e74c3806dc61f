"""Decision cost of the shipped learned schedulers against the look-ahead planner, side by
side in one run.

For each task, a batch of ``--copies`` episodes (evaluation seeds) is played by greedy; at
every one of the first ``--slots`` slots the shipped central model, the decentralized one
(where it ships) and the planner each decide from the same belief view, in alternating
order, and each call is timed (after one untimed warm-up call each). Printed: milliseconds
per copy and decision (the view's construction included, as in ``evaluate_policy``'s
``decision_ms``) and the planner's cost over each model's, with the load average::

    python benchmarks/learned_decision_cost.py --copies 25 --slots 30
"""

from __future__ import annotations

import argparse
import os
import time

import coopnav_env  # noqa: F401  (registers the tasks)
from agents import EVAL_SEED, make_policy
from agents.learned.artifacts import PRETRAINED_DIR
from coopnav_env.tasks import suite_tasks
from coopnav_env.vector_env import CoopNavVectorEnv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--copies", type=int, default=25)
    ap.add_argument("--slots", type=int, default=30)
    args = ap.parse_args()
    tasks = args.tasks or [t.id for t in suite_tasks()]
    print(f"{args.copies} copies, first {args.slots} slots; load average "
          f"{os.getloadavg()[0]:.1f}")
    print("| task | central (ms) | decentralized (ms) | planner (ms) | planner / central | "
          "planner / decentralized |")
    print("|---|---|---|---|---|---|")
    for task in tasks:
        kw = {"task": task}
        stem = task.split("/")[1]
        names = ["pretrained"]
        if (PRETRAINED_DIR / stem / "decentralized.zip").is_file():
            names.append("pretrained-decentralized")
        names.append("planner")
        pols = {n: make_policy(n, kw) for n in names}
        for p in pols.values():
            p.reset()
        driver = make_policy("greedy", kw)
        venv = CoopNavVectorEnv(num_envs=args.copies, **kw)
        venv.reset(seed=[EVAL_SEED + b for b in range(args.copies)])
        for p in pols.values():  # warm-up (torch, kernels), untimed
            p.act(venv.belief_view())
        spent = dict.fromkeys(names, 0.0)
        for t in range(min(args.slots, venv.config.max_steps)):
            order = names if t % 2 == 0 else names[::-1]
            for n in order:
                t0 = time.perf_counter()
                pols[n].act(venv.belief_view())
                spent[n] += time.perf_counter() - t0
            venv.step(driver.act(venv.belief_view()))
        ms = {n: 1e3 * s / (args.copies * min(args.slots, venv.config.max_steps))
              for n, s in spent.items()}
        dec = ms.get("pretrained-decentralized")
        dec_ms, dec_x = ("", "") if dec is None else (f"{dec:.3f}", f"{ms['planner'] / dec:.0f}x")
        print(f"| {task} | {ms['pretrained']:.3f} | {dec_ms} | {ms['planner']:.2f} | "
              f"{ms['planner'] / ms['pretrained']:.0f}x | {dec_x} |", flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
