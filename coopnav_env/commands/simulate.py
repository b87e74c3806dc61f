"""``coopnav simulate``: one run of a scenario, trajectories to CSV/NPZ and a Fig. 2 PNG."""

from __future__ import annotations

import argparse

from .common import add_scenario_args, scenario_from_args, show_progress

NAME = "simulate"
OUT_KIND = "dir"
HELP = "simulate a scenario; write true and estimated trajectories and a track plot"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_args(p, default="paper_fig2")
    p.add_argument("--estimator", nargs="+", default=None, metavar="NAME",
                   help="estimators to run (default: prediction and alg2 when available)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--format", choices=("npz", "csv"), default="csv",
                   help="trajectory file format (default: csv)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _estimators(args: argparse.Namespace) -> list[str]:
    from estimators import available
    from estimators.validation import one_of

    reg = available()
    for n in args.estimator or ():
        one_of("--estimator", n, reg, quote=False)
    return list(args.estimator or [n for n in ("prediction", "alg2") if n in reg])


def check(args: argparse.Namespace) -> None:
    """The scenario and the estimator names."""
    scenario_from_args(args)
    _estimators(args)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import __version__
    from ..io import OutputDir
    from ..runner import run_monte_carlo

    cfg = scenario_from_args(args)
    names = _estimators(args)
    res = run_monte_carlo(cfg, names, runs=1, seed=args.seed, record=True,
                          progress=show_progress(args))
    truth = res.truth[0]
    t = res.times
    with OutputDir(args.out) as out:
        if args.format == "npz":
            np.savez_compressed(out.path("trajectories.npz"), time=t, truth=truth,
                                **{f"est_{n}": res.traj[n][0] for n in names})
        else:
            cols = ["time", "vehicle", "x_true", "y_true", "theta_true"]
            for n in names:
                cols += [f"x_{n}", f"y_{n}", f"theta_{n}"]
            rows = []
            N = cfg.n_auvs
            for v in range(N):
                block = [t, np.full_like(t, v), truth[:, v, 0], truth[:, v, 1], truth[:, v, 2]]
                for n in names:
                    e = res.traj[n][0][:, v]
                    block += [e[:, 0], e[:, 1], e[:, 2]]
                rows.append(np.stack(block, 1))
            data = np.concatenate(rows)
            np.savetxt(out.path("trajectories.csv"), data, delimiter=",", header=",".join(cols),
                       comments="", fmt=["%.3f", "%d"] + ["%.6f"] * (len(cols) - 2))
        summary = {n: {"cauv_mean_error_m": float(res.err[n][0, 0]),
                       "fauv_mean_error_m": float(res.err[n][0, 1:].mean()),
                       "mean_error_m_per_vehicle": res.err[n][0].tolist()} for n in names}
        out.write_json("run.json", {"coopnav_version": __version__, "seed": args.seed,
                                    "config": cfg.to_dict(), "estimators": names,
                                    "errors": summary})
        if not args.no_plot:
            from ..plotting import plot_tracks

            plot_tracks(truth, {n: res.traj[n][0] for n in names}, out.path("tracks.png"),
                        title=f"{cfg.name}: {cfg.n_auvs} AUVs, {cfg.duration:g} s, "
                              f"observation time {cfg.observation_time:g} s")
    for n in names:
        print(f"{n:>12s}: CAUV mean error {summary[n]['cauv_mean_error_m']:.2f} m, "
              f"FAUV mean error {summary[n]['fauv_mean_error_m']:.2f} m")
    print(f"wrote {args.out}")
    return 0
