"""Rough env throughput (not a test): env steps per second.

    PYTHONPATH=$PWD python benchmarks/env_speed.py [--estimator alg2] [--batch 1024]

Default scenario: 4 AUVs, 50 sub-steps of 0.1 s per step (one 5 s slot).
Policy "range": the CAUV ranges FAUVs round robin, nobody surfaces; policy
"random": uniformly random actions (FAUVs surface half the time, so GPS fixes
arrive every second and the estimators do more work). Timed: the bare core
(``World.step_slot`` + ``drive_block``, what every driver must pay), the
ParallelEnv and SchedulingEnv (B = 1) and the vector env (B = --batch).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from coopnav_env import World, estimator_from_config
from coopnav_env.bench import bench_env, bench_vector, random_actions
from coopnav_env.env import make_env_config
from coopnav_env.wrappers import SchedulingEnv
from estimators import available, drive_block


def actions(policy: str, steps: int, B: int = 1, seed: int = 0) -> np.ndarray:
    """(steps, B, 4) central-scheduler actions."""
    if policy == "random":
        return random_actions(steps, B, 3, seed)
    a = np.zeros((steps, B, 4), np.int64)
    a[..., 0] = 1 + (np.arange(steps)[:, None] + np.arange(B)[None]) % 3
    return a


def bench_core(est: str, acts: np.ndarray) -> float:
    cfg = make_env_config(estimator=est).scenario
    e = estimator_from_config(est, cfg)
    w = None
    t = time.perf_counter()
    for a in acts:
        if w is None or w.done:
            w = World(cfg, seeds=[np.random.SeedSequence(0)])
            e.reset(*w.reset())
        surf = np.zeros((1, 4), bool)
        surf[0, 1:] = a[0, 1:] == 1
        b = w.step_slot(a[:, 0], surf)
        drive_block(e, b.odometry(), b.events)
    return len(acts) / (time.perf_counter() - t)


def bench_single(est: str, acts: np.ndarray) -> float:
    env = SchedulingEnv(estimator=est)
    env.reset(seed=0)
    t = time.perf_counter()
    for a in acts:
        if env.step(a[0])[3]:
            env.reset()
    return len(acts) / (time.perf_counter() - t)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--estimator", default="alg2" if "alg2" in available() else "prediction")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--vector-steps", type=int, default=12)
    args = p.parse_args()
    est = args.estimator
    print(f"estimator={est}, 4 AUVs, 50 sub-steps per step")
    for policy in ("range", "random"):
        a1 = actions(policy, args.steps)
        print(f"[{policy}] core (World.step_slot + drive_block), B=1: "
              f"{bench_core(est, a1):7.0f} steps/s")
        par = bench_env(estimator=est, steps=len(a1), actions=a1)["steps_per_s"]
        print(f"[{policy}] ParallelEnv, B=1:   {par:7.0f} steps/s")
        print(f"[{policy}] SchedulingEnv, B=1: {bench_single(est, a1):7.0f} steps/s")
        aB = actions(policy, args.vector_steps + 1, args.batch)
        print(f"[{policy}] CoopNavVectorEnv, B={args.batch}: "
              f"{bench_vector(args.batch, estimator=est, steps=len(aB), actions=aB):7.0f} "
              f"env steps/s")


if __name__ == "__main__":
    main()
