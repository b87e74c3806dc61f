"""Where the time goes (not a test): cProfile of one of the speed targets.

    PYTHONPATH=$PWD python benchmarks/profile_env.py env          # ParallelEnv, B = 1
    PYTHONPATH=$PWD python benchmarks/profile_env.py env 1200 coopnav/Spread-v1  # a v1 task
    PYTHONPATH=$PWD python benchmarks/profile_env.py vector 1024  # CoopNavVectorEnv
    PYTHONPATH=$PWD python benchmarks/profile_env.py table1 400   # Table I runner

Prints the functions with the largest own time (numba kernels appear under their
Python names; their cost is the kernel's). A warm-up run comes first, so numba's
compilation / cache loading is not profiled.
"""

from __future__ import annotations

import cProfile
import pstats
import sys

from coopnav_env.bench import bench_env, bench_table1, bench_vector


def main() -> None:
    what = sys.argv[1] if len(sys.argv) > 1 else "env"
    size = int(sys.argv[2]) if len(sys.argv) > 2 else None
    if what == "env":
        task = sys.argv[3] if len(sys.argv) > 3 else None
        bench_env(steps=100, task=task)
        run = lambda: bench_env(steps=size or 1200, task=task)  # noqa: E731
    elif what == "vector":
        B = size or 1024
        bench_vector(B, steps=3)
        run = lambda: bench_vector(B, steps=max(24, 24_000 // B))  # noqa: E731
    elif what == "table1":
        bench_table1(8)
        run = lambda: bench_table1(size or 400)  # noqa: E731
    else:
        raise SystemExit("usage: profile_env.py {env,vector,table1} [size]")
    prof = cProfile.Profile()
    prof.runcall(run)
    pstats.Stats(prof).sort_stats("tottime").print_stats(30)


if __name__ == "__main__":
    main()
