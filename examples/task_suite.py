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
cancels) against Fig. 8, greedy and the planner, with 95 % CIs, and a table
of where the planner goal stands on each task. With ``--figures DIR`` it also
draws each task's layout and one greedy episode; with ``--readme FILE`` it
writes the tables and pictures into FILE between its ``<!-- suite-tables -->``
markers (the README's suite section)::

    python examples/task_suite.py --out results/task_suite --figures docs/figures --readme README.md
"""

from __future__ import annotations

import argparse
import json
import math
import re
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
        pol = make_policy(name, kw, **extra)  # the policy's own seed (0), not the episodes'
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


GOAL = {"best fixed": -15.0, "greedy": -5.0}  # % the planner should be below each


def goal_row(task, doc: dict, best_fixed: str | None) -> str | None:
    """One row of the goal table: the planner's and the privileged reference's paired
    changes against the best fixed schedule and greedy, and the share of the privileged
    reference's gain that the goal asks of a causal planner."""
    res = {n: _result(doc, n) for n in doc["policies"]}
    if not {"planner", "privileged", "greedy"} <= set(res) or best_fixed is None:
        return None
    cells, ok, shares = [f"{task.name}-v{task.version}"], True, []
    for label, ref in (("best fixed", best_fixed), ("greedy", "greedy")):
        d, h = paired_change(res["planner"], res[ref])
        pd, ph = paired_change(res["privileged"], res[ref])
        ok &= d <= GOAL[label] and d + h < 0
        cells += [f"{d:+.1f} ± {h:.1f} %", f"{pd:+.1f} ± {ph:.1f} %"]
        shares.append(f"{100 * GOAL[label] / pd:.0f} %" if pd < 0 else "n/a")
    return "| " + " | ".join(cells + [" / ".join(shares), "**yes**" if ok else "no"]) + " |"


GOAL_HEAD = ("| task | planner vs best fixed | privileged vs best fixed | planner vs greedy | "
             "privileged vs greedy | share of the privileged gain the goal needs (fixed / "
             "greedy) | goal met |\n|---|---|---|---|---|---|---|")


def write_readme(path: Path, parts: list[tuple], rows: list[str]) -> None:
    """Replace the text between ``<!-- suite-tables -->`` and ``<!-- /suite-tables -->``
    in ``path`` with the goal table and the per-task tables and pictures."""
    start, end = "<!-- suite-tables -->", "<!-- /suite-tables -->"
    text = path.read_text()
    if start not in text or end not in text:
        raise SystemExit(f"--readme: {path} has no {start} ... {end} markers")
    blocks = [GOAL_HEAD + "\n" + "\n".join(rows) + "\n"] if rows else []
    for task, head, tab in parts:
        blocks.append(f"#### {task.id}\n{head}\n\n{tab}\n\n"
                      f"![{task.id}](docs/figures/task_{task.name.lower()}.png)\n")
    body = start + "\n" + "\n".join(blocks) + end
    atomic_write_text(path, re.sub(re.escape(start) + ".*?" + re.escape(end),
                                   lambda m: body, text, flags=re.S))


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
    p.add_argument("--readme", default=None, metavar="FILE",
                   help="write the tables into FILE between its suite-tables markers")
    p.add_argument("--redo", action="store_true",
                   help="recompute --policies of tasks already done (the others keep theirs)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be a positive integer, got {args.episodes}")
    tasks = [get_task(t) for t in args.tasks] if args.tasks else suite_tasks()
    if args.readme and "suite-tables -->" not in Path(args.readme).read_text():
        p.error(f"--readme {args.readme}: no <!-- suite-tables --> markers in it")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    parts, rows, readme = [], [], []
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
        head = (f"{task.description}; budget {budget}; {doc['episodes']} episodes from seed "
                f"{doc['seed']}; best fixed schedule within the budget: {best}.")
        parts.append(f"### {task.id}\n\n{head}\n\n{tab}\n")
        readme.append((task, head, tab))
        row = goal_row(task, doc, best)
        if row is not None:
            rows.append(row)
        if args.figures:
            Path(args.figures).mkdir(parents=True, exist_ok=True)
            picture(task, Path(args.figures) / f"task_{task.name.lower()}.png", args.seed)
    if rows:
        parts.insert(0, "### Where the planner goal stands\n\n" + GOAL_HEAD + "\n"
                     + "\n".join(rows) + "\n")
    atomic_write_text(out / "suite.md", "\n".join(parts))
    if args.readme:
        write_readme(Path(args.readme), readme, rows)
    print("\n".join(parts))
    print(f"{len(tasks)} tasks in {time.perf_counter() - t0:.0f} s; tables in {out / 'suite.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
