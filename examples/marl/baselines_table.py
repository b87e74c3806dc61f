"""Summarize MARL baseline runs (``benchmarl_train.py`` outputs): one table, one figure.

    PYTHONPATH=$PWD python examples/marl/baselines_table.py benchmarks/marl_baselines \\
        --figure docs/figures/marl_learning_curves.png --json summary.json \\
        --suite results/task_suite --readme README.md

For each run's ``eval.json``: the test CAUV error (100 held-out seeds from 10**9) beside
greedy's on the same seeds, the paired change, and the normalized task score
(:mod:`agents.scores`: 0 = the best fixed schedule, 100 = the privileged reference; from
the references that ship with the task, paired when they were measured on the same seeds)
of the policy and of greedy. The figure has one panel per task: the learning curves
(evaluation episodes' CAUV error against training frames) with greedy's test mean.
``--readme`` writes one row per task (greedy's, the planner's and each algorithm's score)
between the file's ``<!-- marl-headline -->`` markers; the planner's score comes from a
``coopnav suite`` output folder (``--suite``) on the same seeds.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from agents.evaluation import EvalResult
from agents.scores import score_fields


def _result(doc: dict, task: str) -> EvalResult:
    return EvalResult(policy=doc["policy"], episodes=doc["episodes"], seed=doc["seed"],
                      env_kwargs={"task": task}, task=task,
                      per_episode={k: np.asarray(v) for k, v in doc["per_episode"].items()})


def summarize(folder: Path) -> list[dict]:
    rows = []
    for f in sorted(folder.glob("*/eval.json")):
        d = json.loads(f.read_text())
        task = d["task"]
        pol, greedy = _result(d["test"], task), _result(d["greedy"], task)
        sp, sg = score_fields(pol), score_fields(greedy)
        rows.append({"run": f.parent.name, "task": task, "algorithm": d["algorithm"],
                     "frames": d["frames"], "train_min": d["train_wall_s"] / 60,
                     "load": d["load_average_1min"],
                     "cauv_error_m": pol.mean("cauv_error_m"),
                     "ci95_m": pol.ci("cauv_error_m"),
                     "greedy_cauv_error_m": greedy.mean("cauv_error_m"),
                     "vs_greedy_pct": d["vs_greedy"]["pct"],
                     "vs_greedy_ci95_pct": d["vs_greedy"]["ci95_pct"],
                     "score": sp["score"], "score_ci95": sp["score_ci95"],
                     "score_pairing": sp["score_pairing"], "greedy_score": sg["score"],
                     "curve": d["curve"]})
    return rows


def table(rows: list[dict]) -> str:
    def sc(v, ci):
        return "n/a" if v is None else f"{v:.0f}" + ("" if ci is None else f" ± {ci:.0f}")

    out = ["| task | algorithm | frames | training (min, load) | CAUV error (m) | greedy (m) "
           "| vs greedy (paired) | score | greedy's score |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        out.append(f"| {r['task']} | {r['algorithm'].upper()} | {r['frames']:,} | "
                   f"{r['train_min']:.1f} ({r['load']['start']:.0f}-{r['load']['end']:.0f}) | "
                   f"{r['cauv_error_m']:.3f} ± {r['ci95_m']:.3f} | "
                   f"{r['greedy_cauv_error_m']:.3f} | "
                   f"{r['vs_greedy_pct']:+.1f} ± {r['vs_greedy_ci95_pct']:.1f} % | "
                   f"{sc(r['score'], r['score_ci95'])} | {sc(r['greedy_score'], None)} |")
    return "\n".join(out)


MARKERS = ("<!-- marl-headline -->", "<!-- /marl-headline -->")


def planner_scores(suite: Path) -> dict[str, tuple[float, float]]:
    """``{task id: (score, ci95)}`` of the planner in a ``coopnav suite`` output folder
    (its ``<Name>-v<version>.json`` files)."""
    out = {}
    for f in sorted(suite.glob("*-v*.json")):
        d = json.loads(f.read_text())
        s = d.get("policies", {}).get("planner", {}).get("summary", {})
        if s.get("score") is not None:
            out[d["task"]] = (s["score"], s["score_ci95"])
    return out


def headline(rows: list[dict], planner: dict[str, tuple[float, float]]) -> str:
    """One row per task: greedy's score, the planner's, and each algorithm's (in brackets:
    its paired change of CAUV error against greedy, and its training time)."""
    algos = sorted({r["algorithm"] for r in rows})
    out = ["| task | greedy score | planner score | "
           + " | ".join(f"{a.upper()} score (vs greedy, training)" for a in algos) + " |",
           "|---" * (3 + len(algos)) + "|"]
    for task in sorted({r["task"] for r in rows}):
        mine = {r["algorithm"]: r for r in rows if r["task"] == task}
        g = next(iter(mine.values()))["greedy_score"]
        p = planner.get(task)
        cells = [task, "n/a" if g is None else f"{g:.1f}",
                 "n/a" if p is None else f"{p[0]:.1f} ± {p[1]:.1f}"]
        for a in algos:
            r = mine.get(a)
            cells.append("not run" if r is None else
                         f"{r['score']:.1f} ± {r['score_ci95']:.1f} "
                         f"({r['vs_greedy_pct']:+.0f} ± {r['vs_greedy_ci95_pct']:.0f} %, "
                         f"{r['train_min']:.0f} min)")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def figure(rows: list[dict], path: Path) -> None:
    from coopnav_env.plotting import pyplot

    plt = pyplot()
    tasks = sorted({r["task"] for r in rows})
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.8), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for r in (r for r in rows if r["task"] == task):
            c = r["curve"]
            ax.plot([p["frames"] for p in c], [p["eval_cauv_error_m"] for p in c], "o-", ms=2,
                    label=f"{r['algorithm'].upper()} (evaluation episodes)")
        g = next(r["greedy_cauv_error_m"] for r in rows if r["task"] == task)
        ax.axhline(g, color="k", ls="--", lw=1, label="greedy (test seeds)")
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("training frames (team steps)")
        ax.set_ylabel("CAUV eq. 7 error (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", type=Path, help="the --out folder of benchmarl_train.py")
    ap.add_argument("--figure", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--suite", type=Path, default=None,
                    help="a coopnav suite output folder: the planner's score per task")
    ap.add_argument("--readme", type=Path, default=None,
                    help="write the per-task headline between this file's "
                         "<!-- marl-headline --> markers")
    args = ap.parse_args(argv)
    if not args.runs.is_dir():
        ap.error(f"runs must be a folder with <run>/eval.json files, got {args.runs}")
    if args.suite is not None and not args.suite.is_dir():
        ap.error(f"--suite {args.suite}: not a coopnav suite output folder")
    if args.readme is not None:
        from coopnav_env.io import check_markers

        try:
            check_markers(args.readme, MARKERS, "--readme")
        except ValueError as e:
            ap.error(str(e))
    rows = summarize(args.runs)
    if not rows:
        ap.error(f"no <run>/eval.json under {args.runs}")
    print(table(rows))
    if args.figure:
        figure(rows, args.figure)
    if args.json:
        from coopnav_env.io import atomic_write_json

        atomic_write_json(args.json, [{k: v for k, v in r.items() if k != "curve"}
                                      for r in rows])
    if args.readme:
        from coopnav_env.io import write_between

        write_between(args.readme, MARKERS,
                      headline(rows, planner_scores(args.suite) if args.suite else {}))
    return rows


if __name__ == "__main__":
    main()
