"""``coopnav tasks``: the registered scheduling tasks (see :mod:`coopnav_env.tasks`).

``--json`` prints ``{"tasks": [{"id", "n_auvs", "observation_time", "mission_time",
"surfacing_budget", "description", ..., "references"}]}``; ``references`` is the content
of the task's reference file (the seeds, the command that made it, the commit, the best
fixed schedule, ``e_fixed_m``, ``e_priv_m`` and the per-episode CAUV errors of both), or
null when none ship. The table shows ``e_fixed`` (score 0) and ``e_priv`` (score 100).
"""

from __future__ import annotations

import argparse
import json

NAME = "tasks"
HELP = "list the scheduling task suite (ids, team, slot, mission, budget, score references)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")


def run(args: argparse.Namespace) -> int:
    from ..io import to_jsonable
    from ..tasks import available_tasks, task_references

    tasks = []
    for task in available_tasks():
        refs = task_references(task)
        tasks.append({**task.summary(), "references": None if refs is None else refs.to_json()})
    if args.json:
        print(json.dumps(to_jsonable({"tasks": tasks}), indent=2))
        return 0
    print("| id | AUVs | slot (s) | mission (s) | budget (veh-s) | e_fixed (m) | e_priv (m) | "
          "ref. episodes | description |")
    print("|---|---|---|---|---|---|---|---|---|")
    for t in tasks:
        r = t["references"]
        fixed = "-" if r is None else f"{r['e_fixed_m']:.3f} ({r['best_fixed']})"
        priv = "-" if r is None else f"{r['e_priv_m']:.3f}"
        n = "-" if r is None else f"{r['episodes']}"
        print(f"| {t['id']} | {t['n_auvs']} | {t['observation_time']:g} | "
              f"{t['mission_time']:g} | {t['surfacing_budget']:g} | {fixed} | {priv} | {n} | "
              f"{t['description']} |")
    if any(t["references"] is not None for t in tasks):
        print("\ne_fixed: the best fixed schedule within the budget (score 0), e_priv: the "
              "privileged reference (score 100), on the seeds of each task's reference file "
              "(coopnav tasks --json; coopnav evaluate --task ID reports the score)")
    return 0
