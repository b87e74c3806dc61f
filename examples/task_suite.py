"""Every reference policy on every task: the suite table of the README and one picture a task.

For each registered task (``coopnav tasks``) the policies round robin (no
surfacing), Fig. 8 (a random FAUV every 100 s, at its own rate), periodic
surfacing at the task budget, the geometric greedy heuristic, the look-ahead
planner (causal: beliefs only) and the privileged reference (the true state
now, its own futures) run the same seeded episodes (seeds 10**9 .., never used
in training). Per task it writes ``OUT/TASK.json`` (per-episode metrics and the
summary) as soon as the task is done, so an interrupted run resumes where it
stopped; then ``OUT/suite.md`` with one table per task: each policy's CAUV
error and surfacing time, and its paired change (same seeds: the env's noise
cancels) against Fig. 8, greedy and the planner, with 95 % CIs. With
``--figures DIR`` it also draws each task's layout and one greedy episode::

    python examples/task_suite.py --out results/task_suite --figures docs/figures
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

import coopnav_env  # noqa: F401  (registers the tasks)
from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.evaluation import EvalResult, paired_change
from coopnav_env.io import atomic_write_json, atomic_write_text, to_jsonable
from coopnav_env.tasks import get_task, suite_tasks

POLICIES = ("round_robin", "fig8", "periodic", "greedy", "planner", "privileged")
#: fixed schedules: the "best fixed schedule" is the best of those within the budget
FIXED = ("round_robin", "fig8", "periodic")


def run_task(task, policies, episodes: int, seed: int) -> dict:
    kw = {"task": task.id}
    out = {"task": task.id, "episodes": episodes, "seed": seed, "policies": {}}
    for name in policies:
        extra = {"surfacing_seconds_per_hour": "budget"} if name == "periodic" else {}
        pol = make_policy(name, kw, seed=seed, **extra)
        r = evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs=kw,
                            n_envs=min(episodes, 100), name=name, progress=sys.stderr.isatty())
        out["policies"][name] = {"summary": r.summary(),
                                 "per_episode": {k: v.tolist()
                                                 for k, v in r.per_episode.items()}}
        print(f"{task.id:28s} {name:12s} CAUV {r.mean('cauv_error_m'):7.3f} m  surfacing "
              f"{r.mean('surfacing_seconds'):7.1f} veh-s  {r.decision_ms:7.2f} ms/decision  "
              f"{r.seconds:6.1f} s", flush=True)
    return out


def _result(doc: dict, name: str) -> EvalResult:
    p = doc["policies"][name]
    return EvalResult(policy=name, episodes=doc["episodes"], seed=doc["seed"], env_kwargs={},
                      per_episode={k: np.asarray(v) for k, v in p["per_episode"].items()})


def table(doc: dict, budget: float) -> str:
    names = list(doc["policies"])
    res = {n: _result(doc, n) for n in names}
    within = [n for n in FIXED if n in res and
              res[n].per_episode["surfacing_seconds"].max() <= budget + 1e-6]
    best_fixed = min(within, key=lambda n: res[n].mean("cauv_error_m")) if within else None
    refs = [r for r in ("fig8", "greedy", "planner") if r in res]
    if best_fixed is not None and best_fixed not in refs:
        refs.insert(0, best_fixed)
    head = "| policy | CAUV error (m) | surfacing (veh-s) | decision (ms) | " + " | ".join(
        f"vs {r}" + (" (best fixed)" if r == best_fixed else "") for r in refs) + " |"
    lines = [head, "|" + "---|" * (4 + len(refs))]
    for n in names:
        r = res[n]
        s = doc["policies"][n]["summary"]
        cells = [n + (" (reference)" if n == "privileged" else ""),
                 f"{r.mean('cauv_error_m'):.3f} ± {r.ci('cauv_error_m'):.3f}",
                 f"{r.mean('surfacing_seconds'):.0f}", f"{s['decision_ms']:.2f}"]
        for ref in refs:
            if ref == n:
                cells.append("")
            else:
                d, h = paired_change(r, res[ref])
                cells.append(f"{d:+.1f} ± {h:.1f} %")
        lines.append("| " + " | ".join(cells) + " |")
    if "planner" in res:
        goal = []
        for ref, want in ((best_fixed, -15.0), ("greedy", -5.0)):
            if ref in res:
                d, h = paired_change(res["planner"], res[ref])
                ok = d <= want and d + h < 0  # as large a drop, and a CI that excludes 0
                goal.append(f"planner vs {ref} {d:+.1f} ± {h:.1f} % (goal {want:+.0f} %: "
                            f"{'met' if ok else 'not met'})")
        lines.append("\n" + "; ".join(goal) + ".")
    return "\n".join(lines), best_fixed


def picture(task, path: Path, seed: int) -> None:
    """The task's layout (true tracks of one episode under greedy) and its CAUV error."""
    from coopnav_env.env import parallel_env
    from coopnav_env.plotting import pyplot

    plt = pyplot()
    env = parallel_env(task=task.id, render_mode="rgb_array")
    pol = make_policy("greedy", {"task": task.id}, seed=seed)
    obs, infos = env.reset(seed=seed)
    err = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        err.append(infos["cauv"]["cauv_error_m"])
    frame = env.render()
    env.close()
    fig, ax = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [1.5, 1]})
    ax[0].imshow(frame)
    ax[0].set_axis_off()
    ax[0].set_title(f"{task.id}: one greedy episode (seed {seed})")
    t = task.observation_time * (1 + np.arange(len(err)))
    ax[1].plot(t, err)
    ax[1].set_xlabel("mission time (s)")
    ax[1].set_ylabel("CAUV position error over the slot (m)")
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="results/task_suite", help="output folder")
    p.add_argument("--tasks", nargs="+", default=None, metavar="ID",
                   help="task ids (default: every registered task)")
    p.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=EVAL_SEED)
    p.add_argument("--figures", default=None, metavar="DIR",
                   help="also draw task_<name>.png for each task here")
    p.add_argument("--redo", action="store_true",
                   help="recompute --policies of tasks already done (the others keep theirs)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be a positive integer, got {args.episodes}")
    tasks = [get_task(t) for t in args.tasks] if args.tasks else suite_tasks()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    parts = []
    for task in tasks:
        f = out / f"{task.name}-v{task.version}.json"
        old = json.loads(f.read_text()) if f.exists() else None
        if old is not None and not args.redo:
            doc = old
        else:
            doc = run_task(task, args.policies, args.episodes, args.seed)
            if old is not None and (old["episodes"], old["seed"]) == (doc["episodes"],
                                                                      doc["seed"]):
                # --redo with some policies: the others keep their results (same seeds)
                doc["policies"] = {**old["policies"], **doc["policies"]}
                doc["policies"] = {n: doc["policies"][n] for n in POLICIES
                                   if n in doc["policies"]}
            atomic_write_json(f, to_jsonable(doc))
        tab, best = table(doc, task.surfacing_budget)
        budget = "unlimited" if math.isinf(task.surfacing_budget) else \
            f"{task.surfacing_budget:g} veh-s"
        parts.append(f"### {task.id}\n\n{task.description}; budget {budget}; "
                     f"{doc['episodes']} episodes from seed {doc['seed']}; best fixed schedule "
                     f"within the budget: {best}.\n\n{tab}\n")
        if args.figures:
            Path(args.figures).mkdir(parents=True, exist_ok=True)
            picture(task, Path(args.figures) / f"task_{task.name.lower()}.png", args.seed)
    atomic_write_text(out / "suite.md", "\n".join(parts))
    print("\n".join(parts))
    print(f"{len(tasks)} tasks in {time.perf_counter() - t0:.0f} s; tables in {out / 'suite.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
