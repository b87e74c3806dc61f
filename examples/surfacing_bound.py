"""How much can any surfacing schedule lower the CAUV's error? (against a 20 % goal)

The goal asks for a 20 % lower CAUV error than the Fig. 8 schedule at no
more surfacing time. This script bounds what scheduling can reach in the env
defaults (600 s, 5 s slots, surfacing and diving 10 s, Alg2) by spending far
more surfacing time than Fig. 8 does:

* ``all_surfaced``: all three FAUVs at the surface the whole episode (round-robin
  ranging), the most GPS information the FAUVs can bring;
* ``fig7``: FAUV 1 at the surface the whole episode;
* ``greedy`` at 1x, 4x and 8x Fig. 8's surfacing budget, with its surfacing
  threshold (FAUV position std) lowered so that it spends the larger budgets.

Each row is the paired change of the CAUV's mean eq. 7 error against Fig. 8
on the same seeds (never used in training), with its 95 % CI::

    PYTHONPATH=$PWD python examples/surfacing_bound.py [--episodes 100]
"""

from __future__ import annotations

import argparse

import numpy as np

from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.budget import Budget
from agents.evaluation import paired_change
from agents.schedules import RoundRobin


class AllSurfaced(RoundRobin):
    """Round-robin ranging with every FAUV at the surface all the time."""

    name = "all_surfaced"

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        a = super().act_batch(obs)
        a[:, 1:] = 1
        return a


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    args = ap.parse_args()
    plain = {"estimator": "alg2"}
    budget = Budget.parse("fig8").resolve(plain)
    runs = [("fig8", make_policy("fig8", plain, seed=args.seed), plain),
            ("all_surfaced", AllSurfaced(plain), plain),
            ("fig7", make_policy("fig7", plain), plain)]
    for k, thr in ((1, 1.0), (4, 0.5), (8, 0.25), (8, 0.0)):
        # a larger budget is only spent if the surfacing threshold is lowered with it
        kw = {**plain, "surfacing_budget": k * budget}
        runs.append((f"greedy {k}x budget, {thr:g} m", make_policy(
            "greedy", kw, seed=args.seed, threshold_m=thr), kw))
    res = {name: evaluate_policy(pol, episodes=args.episodes, seed=args.seed, env_kwargs=kw,
                                 name=name) for name, pol, kw in runs}
    base = res["fig8"]
    s0 = base.mean("surfacing_seconds")
    print(f"{'policy':26s} {'CAUV error (m)':>15s} {'surfacing (veh-s)':>18s} "
          f"{'x fig8':>7s} {'CAUV vs fig8':>16s}")
    for name, r in res.items():
        ch = "" if r is base else "{:+.1f} +- {:.1f} %".format(*paired_change(r, base))
        ss = r.mean("surfacing_seconds")
        print(f"{name:26s} {r.mean('cauv_error_m'):15.3f} {ss:18.1f} {ss / s0:7.1f} {ch:>16s}")
    print(f"\n{args.episodes} episodes per policy, seeds {args.seed}.., env defaults; "
          f"the goal is -20 % at x1.0")


if __name__ == "__main__":
    main()
