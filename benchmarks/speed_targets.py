"""The three headline speed targets, best of N repeats, with the machine load.

    PYTHONPATH=$PWD python benchmarks/speed_targets.py [--repeats 5] [--only table1,env,vector]

The measurements are those of ``coopnav bench`` (:mod:`coopnav_env.bench`), repeated:

1. Table I at paper size (:func:`~coopnav_env.bench.bench_table1`: the 7 estimators of
   ``table1_estimators()``, 400 runs x 300 s), wall seconds (a first call warms caches).
2. ``parallel_env(estimator="alg2")``, 4 AUVs, 50 sub-steps a step, uniformly
   random actions (surfacing included): steps/s.
3. ``CoopNavVectorEnv(num_envs=B, estimator="alg2")``, random actions, B = 1, 64, 1024:
   env steps/s.

The load average (1 min) is printed before and after each figure: the machine
is shared, so compare figures taken under the same load.
"""

from __future__ import annotations

import argparse
import os

from coopnav_env.bench import bench_env, bench_table1, bench_vector


def best(fn, repeats: int, lower_is_better: bool, label: str, fmt: str) -> None:
    l0 = os.getloadavg()[0]
    vals = [fn() for _ in range(repeats)]
    b = min(vals) if lower_is_better else max(vals)
    print(f"{label}: best {b:{fmt}} of {repeats} [{', '.join(f'{v:{fmt}}' for v in vals)}] "
          f"load {l0:.2f}->{os.getloadavg()[0]:.2f}")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--only", default="table1,env,vector")
    p.add_argument("--runs", type=int, default=400)
    args = p.parse_args()
    only = set(args.only.split(","))
    print(f"cpus={os.cpu_count()} load(1 min)={os.getloadavg()[0]:.2f}")
    if "table1" in only:
        bench_table1(8)  # warm-up (imports, numba caches)
        best(lambda: bench_table1(args.runs)["seconds"], args.repeats, True,
             f"table1({args.runs})", ".3f")
    if "env" in only:
        best(lambda: bench_env(steps=1200)["steps_per_s"], args.repeats, False,
             "parallel_env alg2 random (steps/s)", ".0f")
    if "vector" in only:
        for B, steps in ((1, 1200), (64, 120), (1024, 24)):
            bench_vector(B, steps=3)
            best(lambda B=B, steps=steps: bench_vector(B, steps=steps), args.repeats, False,
                 f"vector env alg2 random B={B} (env steps/s)", ".0f")


if __name__ == "__main__":
    main()
