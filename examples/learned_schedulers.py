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
import io
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

import coopnav_env  # noqa: F401  (registers the tasks)
from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.evaluation import EvalResult
from agents.learned.artifacts import (
    PRETRAINED,
    PRETRAINED_DIR,
    intended_actions,
    load_policy,
    pretrained_path,
    weights_checksum,
)
from agents.suite import policy_kwargs
from coopnav_env.io import (
    atomic_write_json,
    atomic_write_text,
    check_markers,
    to_jsonable,
    write_between,
)
from coopnav_env.metrics import ci95
from coopnav_env.tasks import get_task, suite_tasks

VALIDATION_SEED = 1_100_000_000
#: the docs page's per-task tables and the README's headline rows: their markers
TABLES_MARKERS = ("<!-- learned-tables -->", "<!-- /learned-tables -->")
HEADLINE_MARKERS = ("<!-- learned-headline -->", "<!-- /learned-headline -->")
#: table's marker-file options: the markers each file must hold, the option's help
MARKER_FILES = {
    "--readme": (TABLES_MARKERS, "also replace these tasks' tables between FILE's {} markers "
                 "(docs/results/learned.md)"),
    "--headline": (HEADLINE_MARKERS, "with --readme, also write one row per task between "
                   "FILE's {} markers (README.md)")}


def _evaluate(name: str, task: str, episodes: int, seed: int, actions: str | None = None,
              path: Path | None = None, cache: Path | None = None) -> EvalResult:
    """``name`` (a registered policy, or the model ``path`` labelled ``name``) on ``task``;
    with ``cache`` (a folder), reused when the same policy (the model's weights checksum
    and actions) ran the same seeds before (``table --fresh`` empties it: do so after a
    change of the code)."""
    kw = {"task": task}
    if path is not None:
        pol = load_policy(path, env=kw, actions=actions)
    else:
        extra = policy_kwargs(name)  # periodic spreads the task's budget, as in the suite
        if actions is not None and name in PRETRAINED:
            extra["actions"] = actions
        pol = make_policy(name, kw, **extra)  # the policy seed is its own (0)
    key = None
    if cache is not None:
        import hashlib

        who = [name, policy_kwargs(name), getattr(pol, "actions", None),
               (getattr(pol, "meta", None) or {}).get("weights_sha256"), task, seed, episodes]
        key = cache / (hashlib.sha256(json.dumps(who).encode()).hexdigest()[:16] + ".json")
        if key.is_file():
            d = json.loads(key.read_text())
            r = EvalResult(policy=name, episodes=episodes, seed=seed, env_kwargs=kw,
                           per_episode={k: np.asarray(v) for k, v in d["per_episode"].items()})
            r.decision_ms, r.task = d["decision_ms"], task
            return r
    r = evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs=kw,
                        n_envs=min(episodes, 100), name=name)
    if key is not None:
        key.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(key, to_jsonable({"per_episode": r.per_episode,
                                            "decision_ms": r.decision_ms}))
    return r


def _from_suite(path: Path, task: str, name: str) -> EvalResult | None:
    """``name``'s episodes on ``task`` from a ``coopnav suite`` output folder: its
    ``chunks/*.json`` (joined where they cover consecutive seeds from the lowest) or an
    older ``TASK.json``; None when it holds none."""
    rows = []
    for f in sorted(path.glob("chunks/*.json")):
        d = json.loads(f.read_text())
        if d.get("task") == task and d.get("policy") == name:
            rows.append(d)
    if rows:
        rows.sort(key=lambda d: d["seed"])
        run = [rows[0]]
        for d in rows[1:]:
            if d["seed"] == run[-1]["seed"] + run[-1]["episodes"]:
                run.append(d)
        per = {k: np.concatenate([np.asarray(d["per_episode"][k], float) for d in run])
               for k in run[0]["per_episode"] if k != "seed"}
        episodes = sum(d["episodes"] for d in run)
        r = EvalResult(policy=name, episodes=episodes, seed=run[0]["seed"], env_kwargs={},
                       per_episode=per)
        r.decision_ms = float(np.average([d["decision_ms"] for d in run],
                                         weights=[d["episodes"] for d in run]))
        return r
    old = path / f"{task.split('/')[1]}.json"
    if not old.is_file():
        return None
    doc = json.loads(old.read_text())
    p = doc.get("policies", {}).get(name)
    if p is None:
        return None
    r = EvalResult(policy=name, episodes=doc["episodes"], seed=doc["seed"], env_kwargs={},
                   per_episode={k: np.asarray(v) for k, v in p["per_episode"].items()})
    r.decision_ms = p["summary"].get("decision_ms", float("nan"))
    return r


def _common(a: EvalResult, b: EvalResult) -> tuple[np.ndarray, np.ndarray]:
    """The CAUV errors of ``a`` and ``b`` on the seeds both ran (consecutive ranges)."""
    lo, hi = max(a.seed, b.seed), min(a.seed + a.episodes, b.seed + b.episodes)
    if hi <= lo:
        return np.zeros(0), np.zeros(0)
    ea = a.per_episode["cauv_error_m"][lo - a.seed:hi - a.seed]
    eb = b.per_episode["cauv_error_m"][lo - b.seed:hi - b.seed]
    return np.asarray(ea, float), np.asarray(eb, float)


def _points(a: EvalResult, b: EvalResult, span: float | None) -> tuple[float, float, int]:
    """Score of ``a`` minus score of ``b`` (points; paired over their common seeds), its
    95 % CI and the number of seeds; without a score span (``span`` None), the paired
    change of ``a``'s CAUV error against ``b``'s in % of ``b``'s mean (negative: ``a`` is
    better); NaN without common seeds."""
    ea, eb = _common(a, b)
    if ea.size < 2:
        return math.nan, math.nan, int(ea.size)
    d = 100.0 * (eb - ea) / span if span is not None else 100.0 * (ea - eb) / float(eb.mean())
    return float(d.mean()), float(ci95(d)), int(d.size)


def _training_cell(m: dict) -> str:
    """Wall time of the training run (min) and, for a distillation, the planner's share."""
    wall = m.get("wall_seconds")
    if wall is None:
        return ""
    cell = f"{wall / 60:.1f} min"
    if m.get("method") == "distill" and m.get("teacher_share") is not None:
        cell += f" (distill, planner {100 * m['teacher_share']:.0f} %)"
    elif m.get("method", "ppo") == "ppo":
        cell += " (ppo)"
    load = m.get("load_average")
    if load:
        cell += f", load {load[0]:.0f}"
    return cell


def table(args: argparse.Namespace) -> None:
    """Evaluate every task's shipped models (and ``--candidate`` models) against the best
    fixed schedule, greedy and the planner on the same seeds; write the tables."""
    from coopnav_env.tasks import task_references

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.fresh:
        for f in (out / "cache").glob("*.json"):
            f.unlink()
    tasks = [get_task(t) for t in args.tasks] if args.tasks else \
        [t for t in suite_tasks() if (PRETRAINED_DIR / t.id.split("/")[1]).is_dir()]
    candidates: dict[str, list[tuple[str, Path]]] = {}
    for c in args.candidate or ():
        task, label, path = c.split("=", 2)
        candidates.setdefault(get_task(task).id, []).append((label, Path(path)))
    md = []
    for task in tasks:
        stem = task.id.split("/")[1]
        refs = task_references(task, args.references)
        span = None if refs is None else refs.e_fixed - refs.e_priv
        span = span if span is not None and span > 0 else None
        res: dict[str, EvalResult] = {}
        meta: dict[str, dict] = {}
        fixed = refs.best_fixed if refs is not None else "periodic"
        cache = out / "cache"
        res[fixed] = _evaluate(fixed, task.id, args.episodes, args.seed, cache=cache)
        res["greedy"] = _evaluate("greedy", task.id, args.episodes, args.seed, cache=cache)
        planner = _from_suite(Path(args.suite), task.id, "planner") if args.suite else None
        if planner is None and args.planner:
            planner = _evaluate("planner", task.id, args.planner_episodes or args.episodes,
                                args.seed, cache=cache)
        if planner is not None:
            res["planner"] = planner
        for name, kind in (("pretrained", "central"),
                           ("pretrained-decentralized", "decentralized")):
            try:
                p = pretrained_path(task, kind)
            except ValueError:
                continue
            meta[name] = json.loads(p.with_suffix(".json").read_text())
            res[name] = _evaluate(name, task.id, args.episodes, args.seed, args.actions,
                                  cache=cache)
        for label, path in candidates.get(task.id, ()):
            run_json = path.parent.parent / "model.json"  # a checkpoint: its run's record
            meta[label] = json.loads((run_json if path.name.startswith("step_") and
                                      run_json.is_file() else path.with_suffix(".json"))
                                     .read_text())
            res[label] = _evaluate(label, task.id, args.episodes, args.seed, args.actions,
                                   path=path, cache=cache)
        doc = {"task": task.id, "episodes": args.episodes, "seed": args.seed,
               "references": None if refs is None else {
                   "best_fixed": refs.best_fixed, "e_fixed_m": refs.e_fixed,
                   "e_priv_m": refs.e_priv, "seed": refs.seeds[0], "episodes": len(refs.seeds),
                   "command": refs.command, "commit": refs.commit},
               "policies": {}}
        head = ("| policy | seeds | CAUV error (m) | score | vs greedy | vs planner | "
                "decision (ms) | actions | training |")
        ref_note = "no usable score references: changes in % of the CAUV error" if span is None \
            else (
            f"score 0 = {refs.best_fixed} {refs.e_fixed:.3f} m, 100 = privileged "
            f"{refs.e_priv:.3f} m on {len(refs.seeds)} seeds")
        lines = [f"**{task.id}** (budget {task.surfacing_budget:.0f} veh-s; {ref_note})", "",
                 head, "|" + "---|" * 9]
        for name, r in res.items():
            sc, sh, _ = _points(r, res[fixed], span) if span is not None else (math.nan,) * 3
            cells = [name, f"{r.seed}+{r.episodes}",
                     f"{r.mean('cauv_error_m'):.3f} ± {r.ci('cauv_error_m'):.3f}",
                     "n/a" if math.isnan(sc) else f"{sc:.1f} ± {sh:.1f}"]
            entry = {"seed": r.seed, "episodes": r.episodes, "decision_ms": r.decision_ms,
                     "mean_cauv_error_m": r.mean("cauv_error_m"),
                     "ci95_cauv_error_m": r.ci("cauv_error_m"),
                     "mean_surfacing_seconds": r.mean("surfacing_seconds"),
                     "score": sc, "score_ci95": sh,
                     "per_episode": {k: v.tolist() for k, v in r.per_episode.items()}}
            for ref in ("greedy", "planner"):
                if ref in res and ref != name:
                    d, h, n = _points(r, res[ref], span)
                    cells.append("n/a" if math.isnan(d) else
                                 f"{d:+.1f} ± {h:.1f}{'' if span is not None else ' %'}" +
                                 ("" if n == r.episodes else f" ({n} seeds)"))
                    entry[f"vs_{ref}_{'points' if span is not None else 'pct'}"] = [d, h, n]
                else:
                    cells.append("")
            cells.append(f"{r.decision_ms:.3f}")
            m = meta.get(name)
            if m is not None:
                acts = args.actions or intended_actions(m)
                cells += [acts, _training_cell(m)]
                entry["actions"] = acts
                entry["training"] = {k: m.get(k) for k in (
                    "method", "wall_seconds", "cpu_seconds", "steps_per_second", "env_share",
                    "teacher_share", "env_steps_per_second", "timesteps", "training_seed_range",
                    "command", "load_average", "weights_sha256")}
            else:
                cells += ["", ""]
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
    check_markers(readme, TABLES_MARKERS, "--readme")
    begin, end = TABLES_MARKERS[0] + "\n", TABLES_MARKERS[1]
    head, rest = readme.read_text().split(begin, 1)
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


HEADLINE_HEAD = ("| task | central scheduler: score | vs greedy | vs planner | decision (ms) | "
                 "training | decentralized: score |\n|---|---|---|---|---|---|---|")


def write_headline(readme: Path, task_blocks: list[str]) -> None:
    """One row per task (its shipped central scheduler's row of the tables) between the
    README's ``<!-- learned-headline -->`` markers."""
    rows = []
    for block in task_blocks:
        task = re.match(r"\*\*(\S+)\*\*", block).group(1)
        cells = {}
        for r in block.splitlines():
            c = [x.strip() for x in r.strip().strip("|").split("|")]
            if len(c) == 9:
                cells[c[0]] = c
        c = cells.get("pretrained")
        if c is not None:
            planner = cells.get("planner")
            ms = c[6] + (f" (planner {planner[6]})" if planner else "")
            dec = cells.get("pretrained-decentralized")
            rows.append(f"| {task} | {c[3]} | {c[4]} | {c[5]} | {ms} | {c[8]} | "
                        f"{dec[3] if dec else 'none'} |")
    write_between(readme, HEADLINE_MARKERS, HEADLINE_HEAD + "\n" + "\n".join(rows))


def curve(args: argparse.Namespace) -> None:
    """Every checkpoint of a run on the validation seeds, as it is meant to act (its run's
    ``actions``, or ``--actions``), paired against the best fixed schedule on those seeds;
    greedy, the best fixed schedule and the planner as horizontal lines. The CSV holds
    metres; the picture is on the normalized score (:func:`plot`)."""
    from agents.scores import FIXED_SCHEDULES, best_fixed

    run = Path(args.run)
    task = get_task(args.task)
    ckpts = []
    for p in (run / "checkpoints").glob("step_*.zip"):
        m = re.fullmatch(r"step_(\d+)\.zip", p.name)
        if m:
            ckpts.append((int(m.group(1)), p))
    ckpts.sort()
    if not ckpts:
        raise SystemExit(f"{run}: no checkpoints")
    if args.every > 1:
        ckpts = ckpts[::args.every] if ckpts[-1] in ckpts[::args.every] else \
            ckpts[::args.every] + [ckpts[-1]]
    kw = {"task": task.id}

    def ev(pol: Any, name: str) -> EvalResult:
        return evaluate_policy(pol, episodes=args.episodes, seed=args.seed, env_kwargs=kw,
                               n_envs=args.episodes, name=name)

    fixed_runs = {n: ev(make_policy(n, kw, **policy_kwargs(n)), n) for n in FIXED_SCHEDULES}
    best = best_fixed(fixed_runs, task.surfacing_budget) or "periodic"
    fixed = fixed_runs[best].per_episode["cauv_error_m"]
    lines = {f"best fixed ({best})": fixed_runs[best], "greedy": ev(make_policy("greedy", kw),
                                                                     "greedy")}
    if args.planner:
        lines["planner"] = ev(make_policy("planner", kw), "planner")
    levels = {k: r.mean("cauv_error_m") for k, r in lines.items()}
    rows = []
    for steps, p in ckpts:
        state = json.loads(p.with_suffix(".json").read_text())
        pol = load_policy(p, env=kw, actions=args.actions)
        r = ev(pol, p.name)
        d = fixed - r.per_episode["cauv_error_m"]
        rows.append({"timesteps": steps, "wall_seconds": state["wall_seconds"],
                     "actions": pol.actions, "cauv_error_m": r.mean("cauv_error_m"),
                     "ci95_cauv_error_m": r.ci("cauv_error_m"),
                     "fixed_minus_m": float(d.mean()), "ci95_fixed_minus_m": float(ci95(d)),
                     "surfacing_seconds": r.mean("surfacing_seconds"),
                     **{f"level_{k}": v for k, v in levels.items()}})
        print(json.dumps(rows[-1]), flush=True)
    png = Path(args.out)
    png.parent.mkdir(parents=True, exist_ok=True)
    _write_csv(png.with_suffix(".csv"), rows)
    plot(rows, task.id, args.episodes, args.seed, png, args.references,
         None if args.planner else args.suite)
    print(f"wrote {png} and {png.with_suffix('.csv')}")


def plot(rows: list[dict], task: str, episodes: int, seed: int, png: Path,
         references: str | None = None, suite: str | None = None) -> None:
    """Two panels: each checkpoint's normalized score (validation seeds, paired against the
    best fixed schedule there, 95 % CI) against env steps and against training wall time
    (the first point is the warm start, or a distillation's first iteration), with the
    reference policies as horizontal lines. The span ``e_fixed - e_priv`` is the task's
    score references'; without usable references the panels show the CAUV error (m).
    ``suite``: a ``coopnav suite`` folder whose planner episodes give the planner's line
    (its paired gain over the best fixed schedule on the suite's seeds, placed on these)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from coopnav_env.tasks import task_references

    refs = task_references(task, references)
    span = refs.e_fixed - refs.e_priv if refs is not None else math.nan
    err = np.array([float(r["cauv_error_m"]) for r in rows])
    gain = np.array([float(r["fixed_minus_m"]) for r in rows])
    ci = np.array([float(r["ci95_fixed_minus_m"]) for r in rows])
    levels = {k[len("level_"):]: float(v) for k, v in rows[0].items() if k.startswith("level_")}
    fixed_m = err + gain  # the best fixed schedule's mean on the validation seeds
    best = next((k[len("best fixed ("):-1] for k in levels if k.startswith("best fixed (")),
                None)
    planner = _from_suite(Path(suite), task, "planner") if suite else None
    f_suite = _from_suite(Path(suite), task, best) if suite and best else None
    if planner is not None and f_suite is not None:
        fp, pp = _common(f_suite, planner)
        if fp.size:
            levels[f"planner ({fp.size} suite seeds)"] = float(fixed_m[0]) - float(
                np.mean(fp - pp))
    if span > 0:
        y, e = 100 * gain / span, 100 * ci / span
        levels = {k: 100 * (float(fixed_m[0]) - v) / span for k, v in levels.items()}
        ylabel, unit = "normalized score (0: best fixed, 100: privileged)", ""
    else:
        y, e, ylabel, unit = err, ci, "CAUV error (m)", " m"
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    styles = [("k", "--"), ("C2", ":"), ("C3", "-."), ("C4", "--")]
    for ax, key, label in ((axes[0], "timesteps", "training env steps (slots)"),
                           (axes[1], "wall_seconds", "training wall time (s)")):
        x = np.array([float(r[key]) for r in rows])
        ax.plot(x, y, "o-", label=f"checkpoint ({rows[0].get('actions', 'mode')} actions)")
        ax.fill_between(x, y - e, y + e, alpha=0.2, label="95 % CI (paired" + (
            "; a bound, re-based)" if rows[0].get("ci95_bound") else ")"))
        for (name, v), (color, ls) in zip(levels.items(), styles):
            ax.axhline(v, color=color, ls=ls, label=f"{name} ({v:.{0 if span > 0 else 3}f}"
                       f"{unit})")
        ax.set_xlabel(label)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(ylabel, fontsize=8)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{task}: {episodes} validation seeds ({seed}..)")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def _write_csv(path: Path, rows: list[dict]) -> None:
    w = io.StringIO()
    writer = csv.DictWriter(w, fieldnames=list(rows[0]), lineterminator="\r\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, w.getvalue())


def rebase(rows: list[dict], task: str, episodes: int, seed: int) -> list[dict]:
    """A curve's rows re-based on the best fixed schedule as the table runs it now.

    The fixed schedules are evaluated again on the curve's validation seeds; the schedule
    its ``level_best fixed (NAME)`` column was measured with is re-run by NAME (as the
    suite runs it, else with its defaults) and must give that level to the last digit,
    else the CSV is refused. Each checkpoint's gain over the new best fixed schedule is
    exact in the mean (``new - old`` fixed per episode, plus the recorded gain); its paired
    CI is bounded by the recorded half-width plus that of ``new - old`` (the standard
    deviation of a sum is at most the sum of theirs): ``ci95_bound`` says so."""
    from agents.scores import FIXED_SCHEDULES, best_fixed

    kw = {"task": task}
    old_key = next((k for k in rows[0] if k.startswith("level_best fixed (")), None)
    if old_key is None:
        raise SystemExit("--rebase: the CSV has no level_best fixed (NAME) column (a curve "
                         "in an older format: draw it again with curve)")
    old_name, old_level = old_key[len("level_best fixed ("):-1], float(rows[0][old_key])

    def ev(name: str, **extra: Any) -> EvalResult:
        return evaluate_policy(make_policy(name, kw, **extra), episodes=episodes, seed=seed,
                               env_kwargs=kw, n_envs=episodes, name=name)

    runs = {n: ev(n, **policy_kwargs(n)) for n in FIXED_SCHEDULES}
    best = best_fixed(runs, get_task(task).surfacing_budget) or "periodic"
    old = next((r for r in (runs.get(old_name), ev(old_name))
                if r is not None and r.mean("cauv_error_m") == old_level), None)
    if old is None:
        raise SystemExit(f"--rebase: {old_name} does not give the CSV's level {old_level} m on "
                         f"{episodes} seeds from {seed} (other seeds, or other code)")
    shift = runs[best].per_episode["cauv_error_m"] - old.per_episode["cauv_error_m"]
    out = []
    for r in rows:
        r = {(f"level_best fixed ({best})" if k == old_key else k): v for k, v in r.items()}
        r[f"level_best fixed ({best})"] = runs[best].mean("cauv_error_m")
        r["fixed_minus_m"] = float(r["fixed_minus_m"]) + float(shift.mean())
        if np.any(shift):
            r["ci95_fixed_minus_m"] = float(r["ci95_fixed_minus_m"]) + ci95(shift)
            r["ci95_bound"] = r.get("ci95_bound") or f"rebased from {old_name} ({old_level} m)"
        out.append(r)
    print(f"{task}: best fixed {old_name} {old_level:.4f} m -> {best} "
          f"{runs[best].mean('cauv_error_m'):.4f} m on the validation seeds")
    return out


def replot(args: argparse.Namespace) -> None:
    """Redraw a curve's PNG from its CSV (``--rebase``: on the best fixed schedule as the
    table runs it now, the CSV rewritten; :func:`rebase`)."""
    png = Path(args.csv).with_suffix(".png")
    with open(args.csv) as f:
        rows = list(csv.DictReader(f))
    task = get_task(args.task).id
    if args.rebase:
        rows = rebase(rows, task, args.episodes, args.seed)
        _write_csv(Path(args.csv), rows)
    plot(rows, task, args.episodes, args.seed, png, args.references, args.suite)
    print(f"wrote {png}" + (f" and {args.csv}" if args.rebase else ""))


def ship(args: argparse.Namespace) -> None:
    """Copy a run's checkpoint with the lowest validation CAUV error (the ``curve`` CSV) to
    ``agents/pretrained/<task>/`` with the run's config and the selection recorded."""
    import shutil

    run = Path(args.run)
    task = get_task(args.task).id
    with open(args.curve) as f:
        rows = list(csv.DictReader(f))
    best = min(rows, key=lambda r: float(r["cauv_error_m"]))  # = the highest score
    steps = int(best["timesteps"])
    src = run / "checkpoints" / f"step_{steps:010d}.zip"
    meta = json.loads((run / "model.json").read_text())
    if meta.get("task") != task or meta.get("scheduler") != args.scheduler:
        raise SystemExit(f"{run} trained {meta.get('scheduler')} on {meta.get('task')}, not "
                         f"{args.scheduler} on {task}")
    meta["selected"] = {
        "criterion": "lowest mean CAUV error (highest score) of the run's checkpoints on the "
                     "validation seeds (never training or test seeds), acting as the model is "
                     "meant to",
        "timesteps": steps, "validation_seed": args.validation_seed,
        "validation_episodes": args.validation_episodes,
        "validation_cauv_error_m": float(best["cauv_error_m"]),
        "validation_vs_best_fixed_m": [float(best["fixed_minus_m"]),
                                       float(best["ci95_fixed_minus_m"])],
        "validation_greedy_cauv_error_m": float(best.get("level_greedy", "nan")),
        "actions": best.get("actions", "mode"),
        "trained_timesteps": meta["timesteps"]}
    meta["actions"] = meta["selected"]["actions"]  # how it was selected is how it acts
    meta["weights_sha256"] = weights_checksum(src)  # the checkpoint's weights, not model.zip's
    name = "model" if args.scheduler == "central" else "decentralized"
    dst = PRETRAINED_DIR / task.split("/")[1]
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst / f"{name}.zip")
    atomic_write_json(dst / f"{name}.json", to_jsonable(meta))
    print(f"shipped {src} as {dst / (name + '.zip')} (validation {best['cauv_error_m']} m, "
          f"greedy {float(best.get('level_greedy', 'nan')):.3f} m)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("table", help="evaluate the shipped models against greedy/planner")
    t.add_argument("--tasks", nargs="*", default=None, help="task ids (default: shipped)")
    t.add_argument("--episodes", type=int, default=100)
    t.add_argument("--seed", type=int, default=EVAL_SEED)
    t.add_argument("--suite", default=None, help="a coopnav suite output folder: the "
                   "planner's episodes (paired over the seeds both ran)")
    t.add_argument("--planner", action="store_true",
                   help="evaluate the planner where the suite has no result (slow)")
    t.add_argument("--planner-episodes", type=int, default=0,
                   help="with --planner: its episodes (default: --episodes)")
    t.add_argument("--references", default=None, metavar="DIR",
                   help="score references folder (default: the ones that ship with the tasks)")
    t.add_argument("--actions", choices=("mode", "sample"), default=None,
                   help="how the models act (default: what each model.json says)")
    t.add_argument("--fresh", action="store_true",
                   help="forget the evaluations cached in OUT/cache (after a code change)")
    t.add_argument("--candidate", action="append", metavar="TASK=LABEL=PATH",
                   help="also evaluate a model that is not shipped (a retrained one), as "
                        "row LABEL of TASK's table")
    t.add_argument("--out", default="results/learned")
    for flag, (markers, what) in MARKER_FILES.items():
        t.add_argument(flag, default=None, metavar="FILE", help=what.format(markers[0]))
    c = sub.add_parser("curve", help="learning curve of a training run's checkpoints")
    c.add_argument("run", help="the training run folder (coopnav train --out)")
    c.add_argument("--task", required=True)
    c.add_argument("--episodes", type=int, default=50)
    c.add_argument("--seed", type=int, default=VALIDATION_SEED)
    c.add_argument("--every", type=int, default=1, help="every k-th checkpoint (and the last)")
    c.add_argument("--actions", choices=("mode", "sample"), default=None,
                   help="how the checkpoints act (default: what the run is meant for)")
    c.add_argument("--references", default=None, metavar="DIR",
                   help="score references folder (default: the ones that ship with the tasks)")
    c.add_argument("--planner", action="store_true",
                   help="evaluate the planner on the validation seeds too (slow)")
    c.add_argument("--suite", default=None,
                   help="else: the planner's level from this coopnav suite folder (its seeds)")
    c.add_argument("--out", required=True, help="PNG path (the CSV goes beside it)")
    rp = sub.add_parser("replot", help="redraw a learning curve from its CSV")
    rp.add_argument("csv")
    rp.add_argument("--task", required=True)
    rp.add_argument("--episodes", type=int, default=50)
    rp.add_argument("--seed", type=int, default=VALIDATION_SEED)
    rp.add_argument("--references", default=None, metavar="DIR")
    rp.add_argument("--suite", default=None, help="the planner's line from this coopnav "
                    "suite folder")
    rp.add_argument("--rebase", action="store_true", help="evaluate the fixed schedules "
                    "again on the validation seeds and re-base the curve on the best of them "
                    "as the table runs it (for a CSV measured with another fixed schedule); "
                    "rewrites the CSV")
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
    for flag, (markers, _) in MARKER_FILES.items():
        f = getattr(args, flag[2:], None)  # checked before any evaluation runs
        try:
            if f:
                check_markers(f, markers, flag)
        except ValueError as e:
            ap.error(str(e))
    if getattr(args, "episodes", 1) < 1 or math.isnan(float(getattr(args, "episodes", 1))):
        raise SystemExit("--episodes must be a positive integer")
    {"table": table, "curve": curve, "ship": ship, "replot": replot}[args.cmd](args)


if __name__ == "__main__":
    main()
