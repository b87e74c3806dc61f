"""The look-ahead planner's and the privileged reference's decision time, side by side with
an earlier tree, on the same seeds, in one run.

For every task (``--tasks``, default all) and policy (``planner``, ``privileged``) the
same seeded episodes (``--episodes``, one batch, seeds from ``--seed``; default the
training seeds from 0, never the evaluation seeds) are evaluated by this checkout and by
a baseline tree (``--baseline``, default commit e921390, the search before it became
batch-independent, extracted with ``git archive`` into ``--baseline-dir``). Each
evaluation runs in a subprocess of its own with the same ``COOPNAV_THREADS`` (``--threads``)
after a warm-up (two short episodes in one batch, as many slots as the look-ahead simulates:
every kernel specialization the timed run uses is loaded from numba's cache there, not in
the timed run); the two trees alternate which goes
first. Printed per row: each tree's ``decision_ms`` (one copy, one slot, wall clock), the
speed-up, the process CPU time per decision of the whole evaluation (env included: the same
in both trees; the figure a loaded machine disturbs least) and its speed-up,
each tree's mean CAUV error and the paired change of the new one against the old one (the
same episodes: the env's noise cancels) with its 95 % CI, plus each evaluation's wall time
and the load average before and after; ``--out`` writes it all as JSON (per-episode
errors included)::

    python benchmarks/planner_speed.py --episodes 30 --threads 1 --out planner_speed.json

The goal it reads: at least 3x fewer ms per decision on every task for both policies, at a
CAUV error no higher on the same seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASELINE = "e921390"
POLICIES = ("planner", "privileged")

#: runs inside either tree (only APIs both have): a warm-up, then the timed evaluation
WORKER = """
import json, sys, time
from agents.evaluation import evaluate_policy, make_policy
a = json.loads(sys.argv[1])
kw = {"task": a["task"]} | ({"mission_time": a["mission_time"]} if a["mission_time"] else {})
evaluate_policy(make_policy(a["policy"], dict(kw, mission_time=a["warmup_s"])), episodes=2,
                seed=a["seed"], env_kwargs=dict(kw, mission_time=a["warmup_s"]), n_envs=2)
pol = make_policy(a["policy"], kw)
cpu = time.process_time()
r = evaluate_policy(pol, episodes=a["episodes"], seed=a["seed"], env_kwargs=kw,
                    n_envs=a["episodes"])
cpu = time.process_time() - cpu
print(json.dumps({"decision_ms": r.decision_ms, "wall_s": r.seconds, "cpu_s": cpu,
                  "cauv_error_m": r.per_episode["cauv_error_m"].tolist()}))
"""


def baseline_tree(commit: str, where: Path) -> Path:
    """The files of ``commit`` in ``where`` (``git archive``; reused once complete)."""
    done = where / ".complete"
    if done.is_file() and done.read_text() == commit:
        return where
    where.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], capture_output=True,
                             check=False)
    if archive.returncode != 0:
        raise ValueError(f"--baseline {commit!r}: git archive failed: "
                         f"{archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive.stdout, check=True)
    done.write_text(commit)
    return where


def evaluate(tree: Path, task: str, policy: str, episodes: int, seed: int, threads: int | None,
             warmup_s: float, mission_time: float | None = None) -> dict:
    """One evaluation of ``policy`` on ``task`` by the code of ``tree`` (a subprocess)."""
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")
    if threads is not None:
        env["COOPNAV_THREADS"] = str(threads)
    arg = json.dumps({"task": task, "policy": policy, "episodes": episodes, "seed": seed,
                      "warmup_s": warmup_s, "mission_time": mission_time})
    p = subprocess.run([sys.executable, "-c", WORKER, arg], cwd=tree, env=env,
                       capture_output=True, text=True, check=False)
    if p.returncode != 0:
        raise RuntimeError(f"{policy} on {task} in {tree} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def paired(new: np.ndarray, old: np.ndarray) -> tuple[float, float]:
    """Mean change of ``new`` against ``old`` (same episodes) and its 95 % CI, in %."""
    d = new - old
    m = float(np.mean(old))
    ci = 1.96 * float(np.std(d, ddof=1)) / math.sqrt(len(d)) if len(d) > 1 else math.nan
    return 100.0 * float(np.mean(d)) / m, 100.0 * ci / m


def run(tasks: list[str], episodes: int, seed: int, baseline: Path, threads: int | None,
        policies: tuple[str, ...] = POLICIES, progress: bool = True,
        mission_time: float | None = None) -> dict:
    """Every (task, policy) in both trees, alternating which runs first (module doc)."""
    out = {"episodes": episodes, "seed": seed, "threads": threads, "baseline": str(baseline),
           "mission_time": mission_time, "load_before": os.getloadavg()[0], "rows": []}
    t0 = time.perf_counter()
    i = 0
    for task in tasks:
        warm = _warmup_seconds(task, mission_time)
        for policy in policies:
            order = ("old", "new") if i % 2 == 0 else ("new", "old")
            i += 1
            res = {}
            for which in order:
                tree = baseline if which == "old" else ROOT
                res[which] = evaluate(tree, task, policy, episodes, seed, threads, warm,
                                      mission_time)
                if progress:
                    print(f"  {task} {policy} {which}: {res[which]['decision_ms']:.2f} ms",
                          file=sys.stderr, flush=True)
            decisions = episodes * _slots(task, mission_time)
            cpu = {k: 1e3 * v["cpu_s"] / decisions for k, v in res.items()}
            e_new = np.asarray(res["new"]["cauv_error_m"])
            e_old = np.asarray(res["old"]["cauv_error_m"])
            d, h = paired(e_new, e_old)
            out["rows"].append({
                "task": task, "policy": policy, "first": order[0],
                "ms_old": res["old"]["decision_ms"], "ms_new": res["new"]["decision_ms"],
                "speedup": res["old"]["decision_ms"] / res["new"]["decision_ms"],
                "cpu_ms_old": cpu["old"], "cpu_ms_new": cpu["new"],
                "cpu_speedup": cpu["old"] / cpu["new"],
                "cauv_old": float(e_old.mean()), "cauv_new": float(e_new.mean()),
                "change_pct": d, "ci95_pct": h,
                "wall_old_s": res["old"]["wall_s"], "wall_new_s": res["new"]["wall_s"],
                "per_episode_old": e_old.tolist(), "per_episode_new": e_new.tolist()})
    out["wall_s"] = time.perf_counter() - t0
    out["load_after"] = os.getloadavg()[0]
    return out


def _warmup_seconds(task: str, mission_time: float | None) -> float:
    """The warm-up's mission: 30 slots (the longest look-ahead, an event and its dive
    included), at most the timed one's."""
    from coopnav_env.tasks import get_task

    t = get_task(task)
    return min(30 * t.scenario.observation_time, mission_time or t.mission_time)


def _slots(task: str, mission_time: float | None) -> int:
    from coopnav_env.env import make_env_config

    kw = {"mission_time": mission_time} if mission_time else {}
    return make_env_config(task=task, **kw).max_steps


def table(r: dict) -> str:
    lines = ["| task | policy | ms old | ms new | speed-up | CPU ms old | CPU ms new | "
             "CPU speed-up | CAUV old (m) | CAUV new (m) | new vs old (paired) | "
             "wall old / new (s) |", "|" + "---|" * 12]
    for x in r["rows"]:
        lines.append(f"| {x['task']} | {x['policy']} | {x['ms_old']:.2f} | {x['ms_new']:.2f} | "
                     f"{x['speedup']:.2f}x | {x['cpu_ms_old']:.2f} | {x['cpu_ms_new']:.2f} | "
                     f"{x['cpu_speedup']:.2f}x | {x['cauv_old']:.3f} | {x['cauv_new']:.3f} | "
                     f"{x['change_pct']:+.1f} ± {x['ci95_pct']:.1f} % | "
                     f"{x['wall_old_s']:.0f} / {x['wall_new_s']:.0f} |")
    lines.append(f"\n{r['episodes']} episodes per row in one batch, seeds {r['seed']}.."
                 f"{r['seed'] + r['episodes'] - 1}; COOPNAV_THREADS={r['threads'] or 'default'}; "
                 f"baseline {r['baseline']}; load average {r['load_before']:.2f} before, "
                 f"{r['load_after']:.2f} after; {r['wall_s']:.0f} s in all.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from coopnav_env.tasks import task_ids

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=None, metavar="ID",
                   help="task ids (default: every registered task)")
    p.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    p.add_argument("--episodes", type=int, default=30, help="episodes per row (one batch)")
    p.add_argument("--seed", type=int, default=0,
                   help="first episode seed (default 0: training seeds)")
    p.add_argument("--baseline", default=BASELINE, help=f"commit (default {BASELINE})")
    p.add_argument("--baseline-dir", type=Path, default=None,
                   help="where the baseline tree is (default: a folder in the temp dir; "
                        "a checkout given here is used as it is)")
    p.add_argument("--mission-time", type=float, default=None, metavar="SECONDS",
                   help="shorter episodes (default: each task's own)")
    p.add_argument("--threads", type=int, default=None,
                   help="COOPNAV_THREADS of both trees (default: the environment's)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    tasks = args.tasks or list(task_ids())
    unknown = [t for t in tasks if t not in task_ids()]
    if unknown or args.episodes < 1 or args.seed < 0 or (args.threads is not None and
                                                         args.threads < 1):
        what = (f"unknown task(s) {', '.join(unknown)}; allowed: {', '.join(task_ids())}"
                if unknown else "--episodes and --threads must be >= 1, --seed >= 0")
        print(f"planner_speed: error: {what}", file=sys.stderr)
        return 2
    if args.out is not None and not args.out.parent.is_dir():
        print(f"planner_speed: error: --out {args.out}: no such folder", file=sys.stderr)
        return 2
    try:
        if args.baseline_dir is not None and (args.baseline_dir / "agents").is_dir():
            base = args.baseline_dir
        else:
            base = baseline_tree(args.baseline, args.baseline_dir or Path(
                tempfile.gettempdir()) / f"coopnav-baseline-{args.baseline}")
    except ValueError as e:
        print(f"planner_speed: error: {e}", file=sys.stderr)
        return 2
    r = run(tasks, args.episodes, args.seed, base, args.threads, tuple(args.policies),
            mission_time=args.mission_time)
    print(table(r))
    if args.out is not None:
        from coopnav_env.io import atomic_write_json

        atomic_write_json(args.out, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
