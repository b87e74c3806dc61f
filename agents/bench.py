"""``coopnav bench --planner``: the look-ahead planner's and the privileged reference's
decision time on every task (measured, one batch of episodes per task and policy).

The section is found by ``coopnav bench`` through the ``coopnav.bench`` entry point
(the CLI sits below ``agents``). ``benchmarks/planner_speed.py`` measures the same
figures side by side with an earlier tree, with their paired CAUV errors.
"""

from __future__ import annotations

import os
import time
from typing import Any

NAME = "planner"
POLICIES = ("planner", "privileged")


def run(quick: bool = False, progress: bool = True) -> dict[str, Any]:
    """Per task and policy: ``decision_ms`` (one copy, one slot), the CAUV error and the
    wall seconds of ``episodes`` episodes in one batch (quick: 2 episodes of 4 slots)."""
    from coopnav_env.tasks import get_task, task_ids

    from .evaluation import evaluate_policy
    from .registry import make_policy
    from .seeds import EVAL_SEED

    episodes = 2 if quick else 8
    rows = []
    t0 = time.perf_counter()
    for task in task_ids():
        slot = get_task(task).scenario.observation_time
        kw = {"task": task} | ({"mission_time": 4 * slot} if quick else {})
        for name in POLICIES:
            if progress:
                print(f"{name} on {task} ...", flush=True)
            r = evaluate_policy(make_policy(name, kw), episodes=episodes, seed=EVAL_SEED,
                                env_kwargs=kw, n_envs=episodes, name=name)
            rows.append({"task": task, "policy": name, "decision_ms": r.decision_ms,
                         "cauv_error_m": r.mean("cauv_error_m"), "wall_s": r.seconds})
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"episodes": episodes, "seed": EVAL_SEED, "quick": quick, "rows": rows,
            "wall_s": time.perf_counter() - t0, "load_average_1min": load}


def lines(r: dict[str, Any]) -> list[str]:
    """The printed table of :func:`run`'s result."""
    out = [f"look-ahead search, {r['episodes']} episodes per task in one batch (seeds from "
           f"{r['seed']}): ms per decision (one copy, one slot)"]
    for row in r["rows"]:
        out.append(f"  {row['task']:28s} {row['policy']:10s} {row['decision_ms']:8.2f} ms  "
                   f"CAUV {row['cauv_error_m']:.3f} m  ({row['wall_s']:.1f} s)")
    load = r.get("load_average_1min")
    out.append(f"  total {r['wall_s']:.1f} s" + ("" if load is None else
                                                  f", load average {load:.2f}"))
    return out
