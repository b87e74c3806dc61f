"""The learned schedulers on the task suite: evaluation table and learning curves.

``table``: for each task, the shipped central and decentralized models
(``coopnav evaluate --task ID --policy pretrained[-decentralized]``), greedy
and, where a suite result holds it, the planner, on the same 100 seeds from
10**9 (never used in training), with paired changes (same seeds: the env's
noise cancels) and their 95 % CIs; plus each model's training wall time,
PPO steps/s and the env's share of it (from its ``model.json``). Writes
``OUT/TASK.json`` per task and ``OUT/learned.md``::

    python examples/learned_schedulers.py table --out results/learned \\
        --suite results/task_suite          # planner rows from the suite's TASK.json

``--readme docs/results/learned.md --headline README.md`` also writes the tables into the
docs' page and one row per task into the README (between their markers).

``ship``: copy the checkpoint of a run with the lowest validation error (from
its ``curve`` CSV) to ``agents/pretrained/<task>/`` with its config.

``curve``: the learning curve of a training run: every checkpoint evaluated on
held-out validation seeds (``--seed``, default 1.1 * 10**9: neither training
nor the table's test seeds), CAUV error against env steps and against wall
time, greedy's level on the same seeds for reference; PNG and CSV::

    python examples/learned_schedulers.py curve runs/spread --task coopnav/Spread-v1 \\
        --out docs/figures/learning_Spread-v1.png
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
from pathlib import Path

import numpy as np

import coopnav_env  # noqa: F401  (registers the tasks)
from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.evaluation import EvalResult, paired_change
from agents.learned.artifacts import (
    PRETRAINED_DIR,
    load_policy,
    pretrained_path,
    weights_checksum,
)
from coopnav_env.io import atomic_write_json, atomic_write_text, to_jsonable
from coopnav_env.metrics import ci95
from coopnav_env.tasks import get_task, suite_tasks

VALIDATION_SEED = 1_100_000_000


def _evaluate(name: str, task: str, episodes: int, seed: int) -> EvalResult:
    kw = {"task": task}
    pol = make_policy(name, kw, seed=seed)
    return evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs=kw,
                           n_envs=min(episodes, 100), name=name)


def _from_suite(path: Path, name: str) -> EvalResult | None:
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    p = doc.get("policies", {}).get(name)
    if p is None:
        return None
    r = EvalResult(policy=name, episodes=doc["episodes"], seed=doc["seed"], env_kwargs={},
                   per_episode={k: np.asarray(v) for k, v in p["per_episode"].items()})
    r.decision_ms = p["summary"].get("decision_ms", float("nan"))
    return r


def table(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = [get_task(t) for t in args.tasks] if args.tasks else \
        [t for t in suite_tasks() if (PRETRAINED_DIR / t.id.split("/")[1]).is_dir()]
    md = []
    for task in tasks:
        stem = task.id.split("/")[1]
        res: dict[str, EvalResult] = {}
        meta: dict[str, dict] = {}
        for name, kind in (("pretrained", "central"),
                           ("pretrained-decentralized", "decentralized")):
            try:
                p = pretrained_path(task, kind)
            except ValueError:
                continue
            meta[name] = json.loads(p.with_suffix(".json").read_text())
            res[name] = _evaluate(name, task.id, args.episodes, args.seed)
        res["greedy"] = _evaluate("greedy", task.id, args.episodes, args.seed)
        planner = _from_suite(Path(args.suite) / f"{stem}.json", "planner") if args.suite \
            else None
        if planner is not None and planner.seed == args.seed and \
                planner.episodes == args.episodes:
            res["planner"] = planner
        elif args.planner:
            res["planner"] = _evaluate("planner", task.id, args.episodes, args.seed)
        doc = {"task": task.id, "episodes": args.episodes, "seed": args.seed, "policies": {}}
        head = ("| policy | CAUV error (m) | surfacing (veh-s) | decision (ms) | vs greedy | "
                "vs planner | training |")
        lines = [f"**{task.id}** (budget {task.surfacing_budget:.0f} veh-s)", "", head,
                 "|" + "---|" * 7]
        for name, r in res.items():
            cells = [name, f"{r.mean('cauv_error_m'):.3f} ± {r.ci('cauv_error_m'):.3f}",
                     f"{r.mean('surfacing_seconds'):.0f}", f"{r.decision_ms:.3f}"]
            entry = {"summary": r.summary() if name != "planner" or "reward" in r.per_episode
                     else {}, "per_episode": {k: v.tolist() for k, v in r.per_episode.items()}}
            for ref in ("greedy", "planner"):
                if ref in res and ref != name:
                    d, h = paired_change(r, res[ref])
                    cells.append(f"{d:+.1f} ± {h:.1f} %")
                    entry[f"vs_{ref}_pct"] = [d, h]
                else:
                    cells.append("")
            m = meta.get(name)
            if m is not None:
                if m.get("method") == "distill":  # the planner's labels: most of the time
                    cells.append(f"distill: {m['wall_seconds'] / 60:.1f} min (CPU "
                                 f"{m['cpu_seconds'] / 60:.1f}), {m['steps_per_second']:.0f} "
                                 f"steps/s, env {100 * m['env_share']:.0f} %, planner "
                                 f"{100 * m['teacher_share']:.0f} %")
                else:
                    cells.append(f"{m['wall_seconds'] / 60:.1f} min, "
                                 f"{m['steps_per_second']:.0f} steps/s, env "
                                 f"{100 * m['env_share']:.0f} %")
                entry["training"] = {k: m.get(k) for k in (
                    "method", "wall_seconds", "cpu_seconds", "steps_per_second", "env_share",
                    "teacher_share", "env_steps_per_second", "timesteps", "training_seed_range",
                    "command", "load_average")}
            else:
                cells.append("")
            doc["policies"][name] = entry
            lines.append("| " + " | ".join(cells) + " |")
            print(lines[-1], flush=True)
        atomic_write_json(out / f"{stem}.json", to_jsonable(doc))
        md += lines + [""]
    atomic_write_text(out / "learned.md", "\n".join(md))
    print("\n".join(md))
    if args.readme:
        write_readme_tables(Path(args.readme), "\n".join(md).rstrip("\n") + "\n", tasks,
                            Path(args.headline) if args.headline else None)


def write_readme_tables(readme: Path, md: str, tasks, headline: Path | None = None) -> None:
    """Put the tables of ``tasks`` between the ``<!-- learned-tables -->`` markers of
    ``readme`` (the docs' page ``docs/results/learned.md``): a task's block (from its
    ``**id**`` line to the next) is replaced, other tasks' kept; then, with ``headline``
    (the README), one row per task between its ``<!-- learned-headline -->`` markers."""
    begin, end = "<!-- learned-tables -->\n", "<!-- /learned-tables -->"
    text = readme.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{readme} has no {begin.strip()} ... {end} markers")
    head, rest = text.split(begin, 1)
    body, tail = rest.split(end, 1)

    def blocks(s: str) -> dict[str, str]:
        out: dict[str, str] = {}
        for chunk in re.split(r"(?m)^(?=\*\*coopnav/)", s):
            m = re.match(r"\*\*(\S+)\*\*", chunk)
            if m:
                out[m.group(1)] = chunk.rstrip("\n") + "\n\n"
        return out

    old, new = blocks(body), blocks(md)
    merged = {**old, **new}
    order = sorted(merged)
    atomic_write_text(readme, head + begin + "".join(merged[k] for k in order).rstrip("\n")
                      + "\n" + end + tail)
    print(f"updated {', '.join(t.id for t in tasks)} in {readme}")
    if headline is not None:
        write_headline(headline, [merged[k] for k in order])


HEADLINE_HEAD = ("| task | shipped central scheduler: CAUV error (m) | vs greedy | vs planner |\n"
                 "|---|---|---|---|")


def write_headline(readme: Path, task_blocks: list[str]) -> None:
    """One row per task (its shipped central scheduler's row of the tables) between the
    README's ``<!-- learned-headline -->`` markers."""
    begin, end = "<!-- learned-headline -->\n", "<!-- /learned-headline -->"
    text = readme.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{readme} has no {begin.strip()} ... {end} markers")
    rows = []
    for block in task_blocks:
        task = re.match(r"\*\*(\S+)\*\*", block).group(1)
        row = next((r for r in block.splitlines() if r.startswith("| pretrained |")), None)
        if row is not None:
            cells = [c.strip() for c in row.strip("|").split("|")]
            rows.append(f"| {task} | {cells[1]} | {cells[4]} | {cells[5]} |")
    head, rest = text.split(begin, 1)
    atomic_write_text(readme, head + begin + HEADLINE_HEAD + "\n" + "\n".join(rows) + "\n"
                      + end + rest.split(end, 1)[1])


def curve(args: argparse.Namespace) -> None:
    run = Path(args.run)
    task = get_task(args.task).id
    ckpts = []
    for p in (run / "checkpoints").glob("step_*.zip"):
        m = re.fullmatch(r"step_(\d+)\.zip", p.name)
        if m:
            ckpts.append((int(m.group(1)), p))
    ckpts.sort()
    if args.every > 1:
        ckpts = ckpts[::args.every] if ckpts[-1] in ckpts[::args.every] else \
            ckpts[::args.every] + [ckpts[-1]]
    kw = {"task": task}
    greedy = evaluate_policy(make_policy("greedy", kw), episodes=args.episodes, seed=args.seed,
                             env_kwargs=kw, n_envs=args.episodes)
    rows = []
    for steps, p in ckpts:
        state = json.loads(p.with_suffix(".json").read_text())
        r = evaluate_policy(load_policy(p, env=kw), episodes=args.episodes, seed=args.seed,
                            env_kwargs=kw, n_envs=args.episodes)
        d = r.per_episode["cauv_error_m"] - greedy.per_episode["cauv_error_m"]
        rows.append({"timesteps": steps, "wall_seconds": state["wall_seconds"],
                     "cauv_error_m": r.mean("cauv_error_m"),
                     "ci95_cauv_error_m": r.ci("cauv_error_m"),
                     "vs_greedy_pct": 100 * float(d.mean()) / greedy.mean("cauv_error_m"),
                     "ci95_vs_greedy_pct": 100 * ci95(d) / greedy.mean("cauv_error_m"),
                     "greedy_cauv_error_m": greedy.mean("cauv_error_m"),
                     "surfacing_seconds": r.mean("surfacing_seconds")})
        print(json.dumps(rows[-1]), flush=True)
    png = Path(args.out)
    png.parent.mkdir(parents=True, exist_ok=True)
    with open(png.with_suffix(".csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, task, args.episodes, args.seed, png)
    print(f"wrote {png} and {png.with_suffix('.csv')}")


def plot(rows: list[dict], task: str, episodes: int, seed: int, png: Path) -> None:
    """Two panels: the paired CAUV error change against greedy (validation seeds, 95 % CI)
    against env steps and against training wall time (the first point is the warm start,
    or a distillation's first iteration)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    y = np.array([float(r["vs_greedy_pct"]) for r in rows])
    e = np.array([float(r["ci95_vs_greedy_pct"]) for r in rows])
    g = float(rows[0]["greedy_cauv_error_m"])
    for ax, key, label in ((axes[0], "timesteps", "training env steps (slots)"),
                           (axes[1], "wall_seconds", "training wall time (s)")):
        x = np.array([float(r[key]) for r in rows])
        ax.plot(x, y, "o-", label="checkpoint")
        ax.fill_between(x, y - e, y + e, alpha=0.2, label="95 % CI (paired)")
        ax.axhline(0.0, color="k", ls="--", label=f"greedy ({g:.3f} m)")
        ax.set_xlabel(label)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("CAUV error vs greedy (%)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{task}: CAUV error on {episodes} held-out seeds ({seed}..)")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def replot(args: argparse.Namespace) -> None:
    """Redraw a curve's PNG from its CSV."""
    png = Path(args.csv).with_suffix(".png")
    with open(args.csv) as f:
        rows = list(csv.DictReader(f))
    plot(rows, get_task(args.task).id, args.episodes, args.seed, png)
    print(f"wrote {png}")


def ship(args: argparse.Namespace) -> None:
    """Copy a run's checkpoint with the lowest validation CAUV error (the ``curve`` CSV) to
    ``agents/pretrained/<task>/`` with the run's config and the selection recorded."""
    import shutil

    run = Path(args.run)
    task = get_task(args.task).id
    with open(args.curve) as f:
        rows = list(csv.DictReader(f))
    best = min(rows, key=lambda r: float(r["cauv_error_m"]))
    steps = int(best["timesteps"])
    src = run / "checkpoints" / f"step_{steps:010d}.zip"
    meta = json.loads((run / "model.json").read_text())
    if meta.get("task") != task or meta.get("scheduler") != args.scheduler:
        raise SystemExit(f"{run} trained {meta.get('scheduler')} on {meta.get('task')}, not "
                         f"{args.scheduler} on {task}")
    meta["selected"] = {
        "criterion": "lowest mean CAUV error of the run's checkpoints on the validation seeds "
                     "(never training or test seeds)",
        "timesteps": steps, "validation_seed": args.validation_seed,
        "validation_episodes": args.validation_episodes,
        "validation_cauv_error_m": float(best["cauv_error_m"]),
        "validation_vs_greedy_pct": float(best["vs_greedy_pct"]),
        "trained_timesteps": meta["timesteps"]}
    meta["weights_sha256"] = weights_checksum(src)  # the checkpoint's weights, not model.zip's
    name = "model" if args.scheduler == "central" else "decentralized"
    dst = PRETRAINED_DIR / task.split("/")[1]
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst / f"{name}.zip")
    atomic_write_json(dst / f"{name}.json", to_jsonable(meta))
    print(f"shipped {src} as {dst / (name + '.zip')} (validation {best['cauv_error_m']} m, "
          f"{float(best['vs_greedy_pct']):+.1f} % vs greedy)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("table", help="evaluate the shipped models against greedy/planner")
    t.add_argument("--tasks", nargs="*", default=None, help="task ids (default: shipped)")
    t.add_argument("--episodes", type=int, default=100)
    t.add_argument("--seed", type=int, default=EVAL_SEED)
    t.add_argument("--suite", default=None, help="task-suite result folder (planner rows)")
    t.add_argument("--planner", action="store_true",
                   help="evaluate the planner where the suite has no result (slow)")
    t.add_argument("--out", default="results/learned")
    t.add_argument("--readme", default=None, metavar="FILE",
                   help="also replace these tasks' tables between FILE's "
                        "<!-- learned-tables --> markers (docs/results/learned.md)")
    t.add_argument("--headline", default=None, metavar="FILE",
                   help="with --readme, also write one row per task between FILE's "
                        "<!-- learned-headline --> markers (README.md)")
    c = sub.add_parser("curve", help="learning curve of a training run's checkpoints")
    c.add_argument("run", help="the training run folder (coopnav train --out)")
    c.add_argument("--task", required=True)
    c.add_argument("--episodes", type=int, default=50)
    c.add_argument("--seed", type=int, default=VALIDATION_SEED)
    c.add_argument("--every", type=int, default=1, help="every k-th checkpoint (and the last)")
    c.add_argument("--out", required=True, help="PNG path (the CSV goes beside it)")
    rp = sub.add_parser("replot", help="redraw a learning curve from its CSV")
    rp.add_argument("csv")
    rp.add_argument("--task", required=True)
    rp.add_argument("--episodes", type=int, default=50)
    rp.add_argument("--seed", type=int, default=VALIDATION_SEED)
    h = sub.add_parser("ship", help="copy a run's best validation checkpoint to "
                                    "agents/pretrained/<task>/")
    h.add_argument("run")
    h.add_argument("--task", required=True)
    h.add_argument("--scheduler", choices=("central", "decentralized"), default="central")
    h.add_argument("--curve", required=True, help="the run's curve CSV")
    h.add_argument("--validation-seed", type=int, default=VALIDATION_SEED)
    h.add_argument("--validation-episodes", type=int, default=50)
    args = ap.parse_args()
    if getattr(args, "headline", None) and not args.readme:
        ap.error("--headline needs --readme (its rows come from the tables --readme writes)")
    for flag, name in (("readme", "learned-tables"), ("headline", "learned-headline")):
        f = getattr(args, flag, None)  # checked before any evaluation runs
        if f and (not Path(f).is_file() or f"<!-- {name} -->" not in Path(f).read_text()):
            ap.error(f"--{flag} {f}: no <!-- {name} --> markers in it")
    if getattr(args, "episodes", 1) < 1 or math.isnan(float(getattr(args, "episodes", 1))):
        raise SystemExit("--episodes must be a positive integer")
    {"table": table, "curve": curve, "ship": ship, "replot": replot}[args.cmd](args)


if __name__ == "__main__":
    main()
