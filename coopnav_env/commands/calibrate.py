"""``coopnav calibrate mrclam PATH --out FILE.toml``: fit a recording's noise and odometry model.

Fits, on one time window of a recorded dataset (default: its first half) and with the
ground truth of that window only, each robot's odometry model (speed scale, turn scale,
gyro bias, crab angle), the odometry noise densities Q, the bias random walks, the
bias filters' prior and the range noise R, with 95 % confidence intervals
(:mod:`coopnav_env.calibration`). It writes them as a TOML that ``coopnav replay
--config FILE`` reads; that TOML's ``[replay] start`` is the end of the fit window, so
the replay scores the data the calibration did not see. No estimator is run: nothing
is chosen from an estimator's error.
"""

from __future__ import annotations

import argparse
import json
import sys

NAME = "calibrate"
OUT_KIND = "file"
USES_KERNELS = False
HELP = "fit Q, R and each robot's odometry biases on one window of a recording (TOML out)"
DESCRIPTION = __doc__.split("\n\n", 1)[1] if __doc__ else HELP


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .replay import number_arg

    p.add_argument("format", choices=("mrclam",), help="dataset format")
    p.add_argument("path", metavar="PATH", help="dataset folder (e.g. MRCLAM_Dataset6)")
    p.add_argument("--out", metavar="FILE", required=True,
                   help="calibration TOML to write (atomic); coopnav replay --config reads it")
    p.add_argument("--fit-start", type=number_arg("--fit-start", lo_open=False), default=0.0,
                   metavar="S", help="fit window start, s after the first common ground-truth "
                                     "time (default: 0)")
    p.add_argument("--fit-duration", type=number_arg("--fit-duration"), default=None,
                   metavar="S",
                   help="fit window length in s (default: half of the common ground truth)")
    p.add_argument("--window", type=number_arg("--window"), default=5.0, metavar="S",
                   help="window of the per-robot odometry fits, s (default: 5)")
    p.add_argument("--density-windows", type=number_arg("--density-windows"), nargs="+",
                   default=[5.0, 10.0, 20.0, 40.0], metavar="S",
                   help="window lengths of the noise-density fit, s (at least 3; default: "
                        "5 10 20 40)")
    p.add_argument("--chunk", type=number_arg("--chunk"), default=60.0, metavar="S",
                   help="piece length for the bias filters' prior, s (default: 60)")
    p.add_argument("--no-odometry-model", action="store_true",
                   help="do not correct the replay's controls with the fitted odometry model "
                        "(the bias filters then start from the robots' bias spread)")
    p.add_argument("--dt", type=number_arg("--dt"), default=0.1,
                   help="grid step in s (default 0.1)")
    p.add_argument("--json", action="store_true", help="print the calibration as JSON")
    p.add_argument("--quiet", action="store_true", help="no warnings")


def format_summary(cal) -> str:
    """The calibration as a short table (what the command prints)."""
    lo, hi = cal.fit_start, cal.fit_start + cal.fit_duration
    q, ci = cal.q_density, cal.q_density_ci95
    lines = [f"{cal.dataset}: fitted on t = [{lo:.1f}, {hi:.1f}] s ({cal.windows_used} windows of "
             f"{cal.window:g} s); the replay scores from t = {cal.score_start:.1f} s",
             "noise densities (95 % interval):"]
    for name, unit, v, c in zip(("vx", "vy", "turn"), ("m^2/s", "m^2/s", "rad^2/s"), q, ci):
        lines.append(f"  q_{name:<5s} {v:.3g} {unit}  [{c[0]:.3g}, {c[1]:.3g}]")
    r = cal.range_std_ci95
    lines.append(f"  range std  {cal.range_std:.3f} m  [{r[0]:.3f}, {r[1]:.3f}] ({cal.ranges_used} "
                 f"ranges, {cal.range_outliers} outliers; robust std {cal.range_robust_std:.3f} m, "
                 f"mean residual {cal.range_bias:+.3f} m)")
    rw, rwc = cal.bias_rw, cal.bias_rw_ci95
    lines.append(f"bias random walks: speed scale {rw[0]:.3g} /s [{rwc[0][0]:.3g}, "
                 f"{rwc[0][1]:.3g}], gyro bias {rw[1]:.3g} rad^2/s^3 [{rwc[1][0]:.3g}, "
                 f"{rwc[1][1]:.3g}]")
    lines.append(f"bias filters' prior std: speed scale {cal.bias_prior_std[0]:.3g}, gyro bias "
                 f"{cal.bias_prior_std[1]:.3g} rad/s")
    lines.append(f"odometry model ({'applied' if cal.apply_odometry else 'not applied'} by "
                 f"coopnav replay --config):")
    lines.append(f"  {'robot':>5s} {'speed scale':>16s} {'turn scale':>16s} "
                 f"{'gyro bias rad/s':>18s} {'crab angle deg':>16s}")
    for k, o in sorted(cal.robots.items()):
        lines.append(f"  {k:>5d} {o.speed_scale:+8.3f} ± {o.speed_scale_se:.3f} "
                     f"{o.turn_scale:+8.3f} ± {o.turn_scale_se:.3f} "
                     f"{o.gyro_bias:+9.4f} ± {o.gyro_bias_se:.4f} "
                     f"{57.29578 * o.crab_angle:+8.2f} ± {57.29578 * o.crab_angle_se:.2f}")
    return "\n".join(lines)


def check(args: argparse.Namespace) -> None:
    """The options that need no data (before any output or work)."""
    if len(args.density_windows) < 3:
        raise ValueError(f"--density-windows must give at least 3 lengths, got "
                         f"{args.density_windows}")


def run(args: argparse.Namespace) -> int:
    from ..calibration import fit_calibration
    from ..io import atomic_write_text, to_jsonable
    from ..replay.driver import ReplaySettings, prepare
    from ..replay.mrclam import load_mrclam

    check(args)
    ds = load_mrclam(args.path)
    if not args.quiet:
        for w in ds.warnings:
            print(f"coopnav calibrate: warning: {w}", file=sys.stderr)
    inp = prepare(ds, ds.subjects[0], ReplaySettings(dt=args.dt))
    cal = fit_calibration(inp, args.fit_start, args.fit_duration, window=args.window,
                          density_windows=tuple(args.density_windows), chunk=args.chunk,
                          apply_odometry=not args.no_odometry_model)
    cal.extra["source"] = str(ds.path)
    atomic_write_text(args.out, cal.to_toml())
    if args.json:
        print(json.dumps(to_jsonable(cal.to_dict()), indent=2))
    else:
        print(format_summary(cal))
        print(f"wrote {args.out}")
    return 0
