"""``coopnav reproduce``: the paper's Table I and Figures 2-8, one command each."""

from __future__ import annotations

import argparse
import json

from .common import positive_int, show_progress

NAME = "reproduce"
HELP = "reproduce the paper's Table I and Figures 2-8 (table1, fig2 .. fig8, all)"
DESCRIPTION = """Reproduce an experiment of the paper and write JSON, CSV and PNG files
(atomically) into --out (default: results/<experiment>). Defaults follow the
paper: Table I uses 400 runs; the observation-time sweeps (fig3, fig4) 200 runs
per point; figures 5-8 one run (and 20 more to measure how often the error
stays inside the 3-sigma bound). Table I's rows are the paper's, the references and the
simulation's consistency variants; --estimators all adds the filters built for real data
(odometry-bias states, invariant EKF), --estimators a,b runs those rows."""

CHOICES = ("table1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "all")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", choices=CHOICES, help="what to reproduce")
    p.add_argument("--runs", type=positive_int, default=None,
                   help="Monte Carlo runs (table1: 400, fig3/fig4: 200 per point; "
                        "fig5-8: runs used for the 3-sigma coverage, 20)")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default 0)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default results/<experiment>)")
    p.add_argument("--estimators", nargs="+", default=None, metavar="NAME",
                   help="table1's rows: 'all' (every registered estimator, the real-data "
                        "filters included) or names, comma- or space-separated (default: "
                        "the paper's, the references and the consistency variants)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _summary(name: str, r: dict) -> str:
    from ..reproduce import format_table1

    if name == "table1":
        return format_table1(r) + f"\n({r['wall_seconds']:.2f} s)"
    if name == "fig3":
        lines = ["Fig. 3: mean CAUV error (m) vs observation time (s)"]
        t = r["observation_times"]
        lines.append(f"{'obs time':>10s} " + " ".join(f"{n:>10s}" for n in r["curves"]))
        for i, ti in enumerate(t):
            lines.append(f"{ti:10.0f} " + " ".join(f"{c['cauv'][i]:10.2f}"
                                                  for c in r["curves"].values()))
        c = r.get("claims", {})
        if c:
            lines.append(f"paper: Alg2 better below 10 s -> "
                         f"{'appears' if c['alg2_better_below_10s'] else 'does NOT appear'}; "
                         f"Alg1 better above 25 s -> "
                         f"{'appears' if c['alg1_better_above_25s'] else 'does NOT appear'}")
        return "\n".join(lines)
    if name == "fig4":
        lines = ["Fig. 4: mean CAUV / FAUV error (m) vs observation time (s)"]
        for n, c in r["curves"].items():
            lines.append(f"{n}: " + ", ".join(f"{t:g}s {a:.2f}/{b:.2f}" for t, a, b in zip(
                r["observation_times"], c["cauv"], c["fauv"])))
            s = r["shift"][n]
            lines.append(f"  best shift of the FAUV curve: x{s['best_shift_factor']:.2f} "
                         f"(paper: x{s['paper_shift_factor']:.0f}), rms {s['rms_m']:.2f} m")
        return "\n".join(lines)
    if name in ("fig5", "fig6", "fig7", "fig8"):
        lines = [f"{name}: {r['estimator']}, seed {r['seed']}"]
        for key in (k for k in r if k.startswith("vehicle_")):
            d = r[key]
            who = "CAUV" if key == "vehicle_0" else f"FAUV{key.split('_')[1]}"
            lines.append(f"  {who}: mean position error {d['mean_position_error_m']:.2f} m; "
                         f"{100 * d['inside_3sigma_fraction']:.0f}% of steps inside 3 sigma"
                         + (f" ({100 * d['inside_3sigma_fraction_over_runs']:.0f}% over "
                            f"{d['bound_runs']} runs)" if "bound_runs" in d else ""))
            lines.append("  this run, rms x error per 100 s: " + ", ".join(
                f"{w['rms_error_m']:.2f}" for w in d["windows"]))
            for n, w in d.get("window_mean_error_over_runs_m", {}).items():
                lines.append(f"  {n}, mean position error per 100 s over {d['bound_runs']} "
                             "runs: " + ", ".join(f"{x:.2f}" for x in w))
        return "\n".join(lines)
    if name == "fig2":
        return "fig2: CAUV mean error " + ", ".join(
            f"{n} {v[0]:.2f} m" for n, v in r["mean_error_m"].items())
    return json.dumps(r)[:400]


def _outputs(args: argparse.Namespace) -> dict[str, str]:
    """Experiment -> its output folder."""
    from ..reproduce import EXPERIMENTS

    names = list(EXPERIMENTS) if args.experiment == "all" else [args.experiment]
    return {name: args.out if (args.out and len(names) == 1) else (
        f"{args.out}/{name}" if args.out else f"results/{name}") for name in names}


def table1_rows(args: argparse.Namespace) -> list[str] | None:
    """``--estimators`` as Table I's rows (None: the default rows); a ``ValueError`` naming
    the flag and the allowed names for an unknown or repeated name, or another experiment."""
    if args.estimators is None:
        return None
    from estimators import available

    from ..config import preset
    from ..reproduce import table1_estimators
    from ..runner import estimator_from_config

    if args.experiment not in ("table1", "all"):
        raise ValueError(f"--estimators chooses Table I's rows: use it with table1 or all, "
                         f"not {args.experiment}")
    names = [n for item in args.estimators for n in item.split(",") if n]
    if names == ["all"]:
        return table1_estimators(variants=True)
    if not names:
        raise ValueError(f"--estimators needs 'all' or names among "
                         f"{', '.join(available(aliases=False))}")
    cfg = preset("paper_table1")
    for n in names:
        try:
            estimator_from_config(n, cfg)  # a name the registry knows, options it accepts
        except ValueError as e:
            raise ValueError(f"--estimators ('all' or names): {e}") from None
    if len(set(names)) < len(names):
        raise ValueError(f"--estimators names a row twice: {', '.join(names)}")
    return names


def check(args: argparse.Namespace) -> None:
    """Table I's rows and every output folder, before the first experiment runs; for the
    warming process (:func:`coopnav_env.warm.plan`), whether this is the run whose kernels
    it knows (Table I's default rows)."""
    from .. import warm
    from ..io import check_output_dir

    table1_rows(args)
    default = args.experiment == "table1" and args.estimators is None
    warm.plan(NAME, "reproduce table1" if default else None)
    for out in _outputs(args).values():
        check_output_dir(out, "--out" if args.out else "output folder")


def run(args: argparse.Namespace) -> int:
    from ..io import to_jsonable
    from ..reproduce import EXPERIMENTS

    outs = _outputs(args)
    names = list(outs)
    results = {}
    for name in names:
        fn = EXPERIMENTS[name]
        out = outs[name]
        kw = {"seed": args.seed, "out": out, "progress": show_progress(args)}
        if args.runs is not None:
            kw["runs" if name in ("table1", "fig3", "fig4") else "bound_runs"] = args.runs
        if name in ("fig2",):
            kw.pop("bound_runs", None)
        if name == "table1":
            kw["estimators"] = table1_rows(args)
        r = fn(**kw)
        results[name] = r
        if not args.json:
            print(_summary(name, r))
            print(f"wrote {out}")
    if args.json:
        print(json.dumps(to_jsonable(results if len(names) > 1 else results[names[0]])))
    return 0
