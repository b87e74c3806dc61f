"""The task suite's tables: per task, the planner goal, the headline; and their writers.

:func:`task_table` (one task: every policy's CAUV error, surfacing, decision time, score
and paired changes against the best fixed schedule, greedy and the planner),
:func:`goal_table` (where the planner goal stands), :func:`headline_table` (the README's
row per task), :func:`suite_markdown` (the docs page's sections), :func:`write_between`
(replace what lies between two markers of a file, atomically) and :func:`picture` (a
task's layout and CAUV error). :mod:`agents.suite` runs the suite and re-exports these.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from coopnav_env.io import atomic_write, check_markers, write_between
from coopnav_env.tasks import TaskReferences, get_task

from .registry import make_policy
from .report import paired_change
from .results import EvalResult
from .scores import score_difference, score_of

__all__ = ["DOCS_MARKERS", "README_MARKERS", "GOAL_POINTS", "GOAL_TASKS", "task_table",
           "goal_table", "headline_table", "suite_markdown", "check_markers", "write_between",
           "picture"]

#: marker pairs of the writers
DOCS_MARKERS = ("<!-- suite-tables -->", "<!-- /suite-tables -->")
README_MARKERS = ("<!-- suite-headline -->", "<!-- /suite-headline -->")
#: the goal on the fixed planner (300 or more paired seeds): not behind greedy on any
#: task; at least GOAL_POINTS above greedy, CI excluding 0, on GOAL_TASKS tasks
GOAL_POINTS = 10.0
GOAL_TASKS = 4


def _pm(mean: float, ci: float, fmt: str = ".3f") -> str:
    return f"{mean:{fmt}}" + ("" if not math.isfinite(ci) else f" ± {ci:{fmt}}")


def _change(a: EvalResult, b: EvalResult) -> str:
    d, h = paired_change(a, b)
    return f"{d:+.1f} %" if not math.isfinite(h) else f"{d:+.1f} ± {h:.1f} %"


def task_table(task: str, results: Mapping[str, EvalResult],
               refs: TaskReferences | None) -> str:
    """One task's Markdown table: per policy its CAUV error, surfacing, decision time,
    score with its 95 % CI, and its paired CAUV changes against the best fixed schedule,
    greedy and the planner; then a line on the references."""
    t = get_task(task)
    best = refs.best_fixed if refs is not None else None
    cmp = [n for n in dict.fromkeys((best, "greedy", "planner")) if n in results]
    head = ("| policy | CAUV error (m) | surfacing (veh-s) | decision (ms) | score | "
            + " | ".join(f"vs {n}" + (" (best fixed)" if n == best else "") for n in cmp)
            + " |")
    lines = [head, "|" + "---|" * (5 + len(cmp))]
    for name, r in results.items():
        score = score_of(r, refs).text() if refs is not None else "n/a"
        cells = [name + (" (reference)" if name == "privileged" else ""),
                 _pm(r.mean("cauv_error_m"), r.ci("cauv_error_m")),
                 f"{r.mean('surfacing_seconds'):.0f}", f"{r.decision_ms:.2f}", score]
        cells += ["" if n == name else _change(r, results[n]) for n in cmp]
        lines.append("| " + " | ".join(cells) + " |")
    budget = "unlimited" if math.isinf(t.surfacing_budget) else f"{t.surfacing_budget:g} veh-s"
    first = next(iter(results.values()))
    if refs is None:
        note = "no score: no references apply to this run"
    else:
        pairing = score_of(first, refs).pairing
        note = (f"score 0 = {best} ({refs.e_fixed:.3f} m, the best fixed schedule within the "
                f"budget), 100 = privileged ({refs.e_priv:.3f} m), {pairing} over "
                f"{refs.episodes} episodes from seed {refs.seed}")
    return (f"{t.description}; budget {budget}; {first.episodes} episodes from seed "
            f"{first.seed}; {note}.\n\n" + "\n".join(lines))


def goal_table(results: Mapping[str, Mapping[str, EvalResult]],
               refs: Mapping[str, TaskReferences | None]) -> str | None:
    """Where the planner goal stands per task (planner against greedy: paired CAUV
    change, both scores, their paired difference in points) and a summary line; None
    when no task has greedy, the planner and references."""
    rows, n_not_behind, n_ahead = [], 0, 0
    for tid, res in results.items():
        ref = refs.get(tid)
        if ref is None or not {"greedy", "planner"} <= set(res):
            continue
        g, p = res["greedy"], res["planner"]
        diff = score_difference(p, g, ref)
        if diff.score is None:
            continue
        behind = p.mean("cauv_error_m") > g.mean("cauv_error_m")
        ci = diff.ci95 if diff.ci95 is not None else math.inf
        ahead = diff.score >= GOAL_POINTS and diff.score - ci > 0
        cells = [tid.split("/")[1], _change(p, g), score_of(g, ref).text(),
                 score_of(p, ref).text(), diff.text(), "no" if behind else "yes",
                 "**yes**" if ahead else "no"]
        rows.append("| " + " | ".join(cells) + " |")
        n_not_behind += not behind
        n_ahead += ahead
    if not rows:
        return None
    n = len(rows)
    head = ("| task | planner vs greedy (CAUV) | greedy score | planner score | planner - greedy "
            f"(points) | planner not behind greedy | >= {GOAL_POINTS:g} points, CI > 0 |\n"
            "|---|---|---|---|---|---|---|")
    summary = (f"The planner is not behind greedy on {n_not_behind} of {n} tasks (goal: all) "
               f"and at least {GOAL_POINTS:g} points above it, with a CI that excludes zero, "
               f"on {n_ahead} of {n} (goal: {GOAL_TASKS} of the 6).")
    return head + "\n" + "\n".join(rows) + "\n\n" + summary


def headline_table(results: Mapping[str, Mapping[str, EvalResult]],
                   refs: Mapping[str, TaskReferences | None]) -> str:
    """One row per task: the best fixed schedule, greedy, the planner and the privileged
    reference in metres, and greedy's and the planner's scores with their 95 % CIs."""
    lines = ["| task | best fixed (m) | greedy (m) | planner (m) | privileged (m) | greedy score "
             "| planner score |", "|---|---|---|---|---|---|---|"]
    for tid, res in results.items():
        ref = refs.get(tid)
        cells = [f"{ref.e_fixed:.3f} ({ref.best_fixed})" if ref is not None else "n/a"]
        cells += [f"{res[n].mean('cauv_error_m'):.3f}" if n in res else "n/a"
                  for n in ("greedy", "planner", "privileged")]
        cells += [score_of(res[n], ref).text() if n in res and ref is not None else "n/a"
                  for n in ("greedy", "planner")]
        lines.append(f"| {tid.split('/')[1]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def suite_markdown(results: Mapping[str, Mapping[str, EvalResult]],
                   refs: Mapping[str, TaskReferences | None], figures: Path | None = None,
                   relative_to: Path | None = None) -> str:
    """The goal table and one section per task (its table and, with ``figures``, its
    picture, linked relative to ``relative_to``)."""
    parts = []
    goal = goal_table(results, refs)
    if goal is not None:
        parts.append("### Where the planner goal stands\n\n" + goal + "\n")
    for tid, res in results.items():
        text = f"### {tid}\n\n{task_table(tid, res, refs.get(tid))}\n"
        if figures is not None:
            png = figures / f"task_{get_task(tid).name.lower()}.png"
            link = os.path.relpath(png, relative_to) if relative_to is not None else str(png)
            text += f"\n![{tid}]({Path(link).as_posix()})\n"
        parts.append(text)
    return "\n".join(parts).rstrip()


def picture(task: str, path: str | Path, seed: int, policy_seed: int = 0) -> None:
    """The task's layout (true tracks of one greedy episode) and its CAUV error."""
    from coopnav_env.env import parallel_env
    from coopnav_env.plotting import pyplot

    t = get_task(task)
    plt = pyplot()
    env = parallel_env(task=t.id, render_mode="rgb_array")
    pol = make_policy("greedy", {"task": t.id}, seed=policy_seed)
    obs, infos = env.reset(seed=seed)
    err = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        err.append(env.truth_metrics()["cauv_error_m"])  # truth: evaluation only
    frame = env.render()
    env.close()
    fig, ax = plt.subplots(1, 2, figsize=(14, 5.5), gridspec_kw={"width_ratios": [1.5, 1]})
    ax[0].imshow(frame)
    ax[0].set_axis_off()
    ax[0].set_title(f"{t.id}: one greedy episode (seed {seed})")
    ax[1].plot(t.observation_time * (1 + np.arange(len(err))), err)
    ax[1].set_xlabel("mission time (s)")
    ax[1].set_ylabel("CAUV position error over the slot (m)")
    ax[1].grid(alpha=0.3)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100), suffix=".png")
    plt.close(fig)
