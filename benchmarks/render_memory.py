"""Memory an rgb_array env holds as an episode grows, and the time of a render at its end.

    PYTHONPATH=$PWD python benchmarks/render_memory.py [--steps 10000]

Steps the PettingZoo env (prediction, 4 AUVs, 5 s slots of 50 sub-steps, a 50,000 s
mission) with ``render_mode="rgb_array"`` and prints the memory traced (tracemalloc)
above the episode start after 1,000, 5,000 and the last step, then times one
``render()``. Run it on two checkouts side by side (alternately) to compare them; a
timing is a ratio within one run of both, never an absolute figure across runs.
"""

from __future__ import annotations

import argparse
import os
import time
import tracemalloc


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=10000)
    args = p.parse_args()
    from coopnav_env.env import parallel_env

    env = parallel_env(estimator="prediction", render_mode="rgb_array",
                       mission_time=5.0 * args.steps)
    env.reset(seed=0)
    acts = {a: 0 for a in env.possible_agents}
    acts["cauv"] = 1
    marks = sorted({1000, 5000, args.steps} & set(range(1, args.steps + 1)))
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    held = {}
    for k in range(1, args.steps + 1):
        env.step(acts)
        if k in marks:
            held[k] = (tracemalloc.get_traced_memory()[0] - base) / 1e6
    tracemalloc.stop()
    t = time.perf_counter()
    env.render()
    render_s = time.perf_counter() - t
    print("MB held above the episode start: " + ", ".join(
        f"{k} steps {v:.2f}" for k, v in held.items())
        + f"; render() at the end {render_s:.2f} s; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
