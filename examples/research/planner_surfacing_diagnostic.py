"""What the look-ahead planner's surfacing choices add to greedy's.

The planner plays ``--episodes`` training episodes of a task (seeds from ``--seed``,
batched); in every slot where it weighs surfacing and greedy would start an event
(some FAUV is eligible: greedy then starts the one of highest priority at once), the
planner's own choice is counted as: the same FAUV, another FAUV, or none (it waits).
It also counts the events each started in the episode and the slot of their first
start. The planner decides from the env's belief view only; greedy's choice is the first
of the planner's start options (they are greedy's eligible FAUVs by its priority;
:meth:`agents.planner.LookaheadPlanner.last_decision`).

    python examples/research/planner_surfacing_diagnostic.py --task coopnav/DeepSurfacing-v1

``--hybrid MODEL`` instead plays two mixtures of the planner and a trained model on the
test seeds (from 10**9): the model's range targets with the planner's surfacing, and the
planner's range targets with the model's surfacing (the planner's event holds follow the
events the model's adapter runs), and gives each one's CAUV error change against the
planner alone, paired:

    python examples/research/planner_surfacing_diagnostic.py --task coopnav/DeepSurfacing-v1 \
        --hybrid agents/pretrained/DeepSurfacing-v1/model.zip --episodes 100
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

import coopnav_env  # noqa: F401  (registers the tasks)
from agents.base import Policy
from agents.evaluation import EVAL_SEED, evaluate_policy, make_policy, paired_change
from agents.learned.artifacts import load_policy
from agents.learned.env import TrainingVectorEnv
from agents.learned.teacher import teacher_policy
from coopnav_env.metrics import ci95


def diagnose(task: str, episodes: int, seed: int, batch: int = 32,
             mission_time: float | None = None) -> dict:
    """Counts of the planner's choice where greedy would start an event (module doc)."""
    kw = {"task": task} | ({"mission_time": mission_time} if mission_time else {})
    counts = {"same": 0, "other": 0, "wait": 0}
    per_ep: list[np.ndarray] = []  # per episode: share of greedy's starts the planner waits
    first_planner: list[float] = []
    done = 0
    while done < episodes:
        B = min(batch, episodes - done)
        venv = TrainingVectorEnv(num_envs=B, train_seed=0, shield=False, events=False, **kw)
        planner = teacher_policy("planner", venv.config)
        planner.reset()
        venv.reset(seed=[seed + done + b for b in range(B)])
        waits = np.zeros(B)
        offers = np.zeros(B)
        first = np.full(B, np.nan)
        for _ in range(venv.config.max_steps):
            view = venv.belief_view()
            a = planner.act(view)
            d = planner.last_decision()
            # per copy, the planner's start options are "none" and then the eligible FAUVs
            # by greedy's priority, so its first start after "none" is greedy's own start
            # (0 where no FAUV may start, or in a slot that does not weigh surfacing)
            g = np.zeros(B, np.int64)
            for b in range(B):
                starts = d.start[d.copy == b]
                g[b] = starts[starts > 0][0] if d.weighs_surfacing[b] and \
                    (starts > 0).any() else 0
            chosen = d.start[d.chosen]
            offer = g > 0
            counts["same"] += int((offer & (chosen == g)).sum())
            counts["other"] += int((offer & (chosen > 0) & (chosen != g)).sum())
            counts["wait"] += int((offer & (chosen == 0)).sum())
            waits += offer & (chosen == 0)
            offers += offer
            new = np.isnan(first) & (chosen > 0) & d.weighs_surfacing
            first[new] = view.slot[new]
            venv.step(a)
        per_ep.append(np.where(offers > 0, waits / np.maximum(offers, 1), np.nan))
        first_planner += first.tolist()
        done += B
    w = np.concatenate(per_ep)
    w = w[np.isfinite(w)]
    tot = max(sum(counts.values()), 1)
    f = np.asarray(first_planner, float)
    return {"task": task, "episodes": episodes, "seed": seed, "offers": sum(counts.values()),
            "share": {k: v / tot for k, v in counts.items()},
            "wait_share_per_episode": [float(w.mean()), float(ci95(w))] if w.size > 1 else None,
            "first_start_slot": float(np.nanmean(f)) if np.isfinite(f).any() else None}


class Hybrid(Policy):
    """The planner's and a trained model's decisions mixed: ``surfacing_from`` is
    ``"planner"`` (the model ranges) or ``"model"`` (the planner ranges)."""

    needs_view = True  # the planner's part branches the filters

    def __init__(self, env, model: str, surfacing_from: str, seed: int) -> None:
        super().__init__(env)
        self.planner = make_policy("planner", env, seed=seed)
        self.model = load_policy(model, env=env)
        self.surfacing_from = surfacing_from
        self.name = f"{'model' if surfacing_from == 'planner' else 'planner'} ranges, " \
                    f"{surfacing_from} surfaces"

    def reset(self, seed=None) -> None:
        self.planner.reset(seed)
        self.model.reset(seed)

    def act_view(self, view):
        ap = self.planner.act(view)
        am = self.model.act(view)
        if self.surfacing_from == "planner":
            a = ap.copy()
            a[:, 0] = am[:, 0]
            return a
        a = am.copy()
        a[:, 0] = ap[:, 0]
        if self.model.events is not None:
            self.planner.sync_events(self.model.events)
        return a


def hybrid(task: str, model: str, episodes: int, seed: int = EVAL_SEED,
           mission_time: float | None = None) -> dict:
    """CAUV error of the planner, the model and the two mixtures (module doc)."""
    kw = {"task": task} | ({"mission_time": mission_time} if mission_time else {})
    run = lambda pol: evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs=kw,  # noqa: E731
                                      n_envs=min(episodes, 100))
    base = run(make_policy("planner", kw))
    rows = {"planner": base, "model": run(load_policy(model, env=kw))}
    for src in ("planner", "model"):
        h = Hybrid(kw, model, src, seed=0)
        rows[h.name] = run(h)
    out = {"task": task, "model": model, "episodes": episodes, "seed": seed, "rows": {}}
    for name, r in rows.items():
        d, ci = paired_change(r, base) if r is not base else (0.0, 0.0)
        out["rows"][name] = {"cauv_error_m": r.mean("cauv_error_m"), "vs_planner_pct": d,
                             "ci95_pct": ci, "surfacing_seconds": r.mean("surfacing_seconds")}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="coopnav/DeepSurfacing-v1")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=int, default=90_000_000, help="first episode seed (training "
                   "range)")
    p.add_argument("--hybrid", default=None, metavar="MODEL",
                   help="mix the planner with this trained model (test seeds from 10**9)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    if args.hybrid is not None:
        try:
            out = hybrid(args.task, args.hybrid, args.episodes)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if args.json:
            print(json.dumps(out, indent=1))
        else:
            print(f"{args.task}, {args.episodes} test episodes, model {args.hybrid}")
            for name, r in out["rows"].items():
                print(f"  {name:36s} {r['cauv_error_m']:.3f} m  {r['vs_planner_pct']:+.1f} ± "
                      f"{r['ci95_pct']:.1f} % vs planner")
        return 0
    out = diagnose(args.task, args.episodes, args.seed)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        s = out["share"]
        print(f"{out['task']}: {out['episodes']} planner episodes from seed {out['seed']}, "
              f"{out['offers']} slots where greedy would start an event")
        print(f"planner starts the same FAUV {100 * s['same']:.1f} %, another "
              f"{100 * s['other']:.1f} %, waits {100 * s['wait']:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
