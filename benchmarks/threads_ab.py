"""How the batch loops are split, interleaved in one process (not a test).

    PYTHONPATH=$PWD python benchmarks/threads_ab.py [B] [steps] [rounds]

Prints the vector env's env steps/s at batch size B (default 1024) in three modes,
alternated ``rounds`` times (default 4) so that a noisy machine affects them alike:

* ``twins``: numba kernels through their parallel twins (TBB), numpy's generators
  through the thread pool (the default);
* ``pool``: everything through the Python thread pool;
* ``serial``: one thread.

The results are bit-identical in every mode (tests/test_threads.py); only the
speed differs.
"""

from __future__ import annotations

import argparse

import coopnav_kernels as threads
from coopnav_env.bench import bench_vector


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    for name, default in (("B", 1024), ("steps", 119), ("rounds", 4)):
        p.add_argument(name, type=int, nargs="?", default=default, help=f"default {default}")
    args = p.parse_args()
    B, steps, rounds = args.B, args.steps, args.rounds
    def mode(name: str) -> None:
        threads.set_twin_mode("never" if name == "pool" else "always")
        threads.set_threads(1 if name == "serial" else None)

    bench_vector(B, steps=3)  # warm-up: numba cache, pools
    res: dict[str, list[int]] = {"twins": [], "pool": [], "serial": []}
    try:
        for _ in range(rounds):
            for name in res:
                mode(name)
                res[name].append(round(bench_vector(B, steps=steps)))
    finally:
        threads.set_twin_mode(None)
        threads.set_threads(None)
    if not threads.twins_ready():
        print("(numba's TBB layer is not available here: 'twins' splits through the pool)")
    med = {k: sorted(v)[len(v) // 2] for k, v in res.items()}
    for name, vals in res.items():
        print(f"B = {B}, {name:6s}: env steps/s {sorted(vals)}, median {med[name]}"
              f" ({100 * (med[name] / med['serial'] - 1):+.0f} % against one thread)")


if __name__ == "__main__":
    main()
