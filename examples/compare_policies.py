"""Every policy in one table and one plot: fixed schedules, the heuristic, trained models.

All policies run the same seeded episodes (seeds 10**9 .. by default, never
used in training) of one env: the env defaults (600 s missions, 5 s slots,
surfacing and diving 10 s each, estimator alg2) with the team's surfacing
budget set to that of the Fig. 8 schedule (``--surfacing-budget fig8``: 125
vehicle-seconds, the bound the budget shield enforces; Fig. 8 itself spends
124.5 s). The fixed schedules run without a budget (Fig. 7 keeps FAUV 1 up
for all 600 s); the heuristic and the trained models are held to it. Writes
``table.md``, ``results.json`` and ``comparison.png`` (CAUV error and time
away from depth, 95 % CIs) to --out::

    PYTHONPATH=$PWD python examples/compare_policies.py --out results/compare \\
        --model runs/ppo/model.zip [--episodes 100]

The "CAUV vs fig8" column is the paired change of the CAUV's mean eq. 7
error (same seeds, so the env's noise cancels in the difference) with its
95 % CI.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from agents import EVAL_SEED, evaluate_policy, make_policy
from agents.budget import Budget
from agents.evaluation import format_table, paired_change
from coopnav_env.io import OutputDir, to_jsonable


def plot(results, path) -> None:
    from coopnav_env.plotting import pyplot

    plt = pyplot()
    names = [r.policy if not r.policy.endswith(".zip") else Path(r.policy).parent.name
             for r in results]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in ((axes[0], "cauv_error_m", "CAUV mean error, eq. 7 (m)"),
                           (axes[1], "surfacing_seconds", "team time away from depth (s)")):
        means = [r.mean(key) for r in results]
        cis = [r.ci(key) for r in results]
        ax.bar(range(len(results)), means, yerr=cis, capsize=4,
               color=["tab:gray" if r.policy in ("round_robin", "fig7", "fig8", "periodic")
                      else "tab:blue" for r in results])
        ax.set_xticks(range(len(results)), names, rotation=30, ha="right")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    base = next((r for r in results if r.policy == "fig8"), None)
    if base is not None:
        axes[0].axhline(0.8 * base.mean("cauv_error_m"), color="tab:red", ls="--",
                        label="goal: 20 % below fig8")
        axes[0].legend(loc="lower left")
    fig.suptitle(f"{results[0].episodes} episodes per policy, seeds {results[0].seed}..")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--model", nargs="*", default=[], help="trained model.zip files")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--estimator", default="alg2")
    ap.add_argument("--surfacing-budget", default="fig8")
    args = ap.parse_args()

    kw = {"estimator": args.estimator}
    kw["surfacing_budget"] = Budget.parse(args.surfacing_budget, "--surfacing-budget").resolve(kw)
    # periodic round-robin surfacing at Fig. 8's rate: one event every 100 s
    per_hour = 36 * 25.0
    policies = [("round_robin", {}), ("fig7", {}), ("fig8", {}),
                ("periodic", {"surfacing_seconds_per_hour": per_hour}), ("greedy", {})]
    results = []
    t0 = time.perf_counter()
    fixed_kw = {"estimator": args.estimator}  # the paper's schedules: no budget (Fig. 7: 600 s)
    for name, extra in policies:
        env_kw = kw if name == "greedy" else fixed_kw
        pol = make_policy(name, env_kw, seed=args.seed, **extra)
        results.append(evaluate_policy(pol, episodes=args.episodes, seed=args.seed,
                                       env_kwargs=env_kw, name=name))
    for path in args.model:
        pol = make_policy(path, kw)
        results.append(evaluate_policy(pol, episodes=args.episodes, seed=args.seed,
                                       env_kwargs=kw, name=path))
    table = format_table(results, baseline="fig8")
    base = results[2]
    summary = {r.policy: {**r.summary(), "cauv_change_vs_fig8_percent":
                          paired_change(r, base)[0] if r is not base else 0.0,
                          "ci95_cauv_change_vs_fig8_percent":
                          paired_change(r, base)[1] if r is not base else 0.0}
               for r in results}
    with OutputDir(args.out) as out:
        out.write_text("table.md", table + "\n")
        out.write_text("results.json", json.dumps(to_jsonable(summary), indent=2) + "\n")
        plot(results, out.path("comparison.png"))
    print(table)
    last = args.seed + args.episodes - 1
    print(f"\n{args.episodes} episodes per policy, seeds {args.seed}..{last}; env {kw}; "
          f"{time.perf_counter() - t0:.1f} s; wrote {args.out}")


if __name__ == "__main__":
    main()
