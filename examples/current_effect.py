"""What an ocean current the dead reckoning does not measure does to every estimator.

At the Table I setting (``paper_table1``: 4 AUVs, 300 s, ranging every 5 s, no GPS)
the truth drifts with a uniform current of 0, 0.05 and 0.1 m/s (east; the runs'
random initial headings make the direction relative to each vehicle random), the
odometry does not see it (``ScenarioConfig.current``), and no filter models it.
Prints a markdown table of the mean CAUV eq. 7 error (m) and the average CAUV pose
NEES (3 degrees of freedom; 95 % chi-square bounds for the run count) per
estimator, all on the same runs (seed 0).

    python examples/current_effect.py [--runs 400] [--seed 0] [--currents 0 0.05 0.1]
"""

from __future__ import annotations

import argparse

from scipy.stats import chi2

from coopnav_env import preset, run_monte_carlo
from coopnav_env.reproduce import table1_estimators


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--currents", type=float, nargs="+", default=[0.0, 0.05, 0.1])
    args = ap.parse_args()
    base = preset("paper_table1")
    rows = {}
    for c in args.currents:
        cfg = base.with_(current=(c, 0.0))
        res = run_monte_carlo(cfg, table1_estimators(), runs=args.runs, seed=args.seed,
                              progress=False)
        rows[c] = {n: (res.err[n][:, 0].mean(), res.nees[n][:, 0].mean()) for n in res.names}
    lo = chi2.ppf(0.025, 3 * args.runs) / args.runs
    hi = chi2.ppf(0.975, 3 * args.runs) / args.runs
    names = list(next(iter(rows.values())))
    print("| current (m/s) | " + " | ".join(names) + " |")
    print("| --- |" + " --- |" * len(names))
    for c, r in rows.items():
        print(f"| {c:g}: error (m) | " + " | ".join(f"{r[n][0]:.2f}" for n in names) + " |")
    for c, r in rows.items():
        print(f"| {c:g}: NEES | " + " | ".join(
            f"{r[n][1]:.3g}" for n in names) + " |")
    print(f"\n(average NEES bounds for {args.runs} runs: [{lo:.2f}, {hi:.2f}])")


if __name__ == "__main__":
    main()
