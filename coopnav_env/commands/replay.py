"""``coopnav replay mrclam PATH``: run the estimators on a recorded MRCLAM dataset (ranges only).

Loads an MRCLAM folder, makes robot ``--cauv`` the CAUV and the others FAUVs,
turns robot-to-robot measurements into range events (bearings dropped,
landmarks ignored) and the commanded odometry into unicycle controls, replays
them through each estimator and scores the estimates against the Vicon
ground truth (eq. 7 error per robot, NEES). See
:mod:`coopnav_env.replay.driver` for every modelling choice.

``--config FILE`` reads a calibration TOML (``coopnav calibrate``,
:mod:`coopnav_env.calibration`): its noise densities, range noise, odometry model and
bias model, and its ``start`` (the end of the fit window: the replay then scores the data
the calibration did not see); options given on the command line win over the file.

For every robot and estimator the replay reports the average NEES over the block ends
with its 95 % chi-square bounds and a verdict, as ``coopnav consistency`` does in
simulation; the block ends of one replay are correlated, so the bounds are those for
the *effective* number of independent samples (the count divided by the integrated
autocorrelation time of the NEES sequence).

``--json`` prints ``{"dataset": name, "robots": {"<cauv>": {"dead_reckoning":
{"mean_error_m": x, ...}, "alg2": {...}, ...}}, ...}`` (prediction-only is
reported as ``dead_reckoning``); ``--out DIR`` writes the same document as
``replay.json`` plus the trajectories (``trajectories_cauv<N>.npz``).
"""

from __future__ import annotations

import argparse
import json
import sys

NAME = "replay"
OUT_KIND = "dir"
HELP = "replay a recorded dataset (MRCLAM) through the estimators, ranges only"
DESCRIPTION = __doc__.split("\n\n", 1)[1] if __doc__ else HELP

_ALIASES = {"dead_reckoning": "prediction"}


def number_arg(name: str, lo_open: bool = True):
    """An argparse ``type``: a finite number > 0 (>= 0 with ``lo_open=False``), else an
    error naming ``name``."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (v == v and abs(v) != float("inf")) or (v <= 0 if lo_open else v < 0):
            rng = "> 0" if lo_open else ">= 0"
            raise argparse.ArgumentTypeError(f"{name} must be a finite number {rng}, "
                                             f"got {text!r}")
        return v
    return parse


def _gate(text: str) -> float | None:
    if text.lower() in ("none", "off", "0"):
        return None
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"--gate must be a probability in (0, 1) or 'none', "
                                         f"got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    from ..replay.driver import DIRECTIONS, SCHEDULES, ReplaySettings

    d = ReplaySettings()
    p.add_argument("format", choices=("mrclam",), help="dataset format")
    p.add_argument("path", metavar="PATH", help="dataset folder (e.g. MRCLAM_Dataset6)")
    p.add_argument("--config", metavar="TOML",
                   help="calibration TOML (coopnav calibrate): noise model, odometry model, "
                        "bias model and start; the options below win over it")
    p.add_argument("--cauv", nargs="+", default=["1"], metavar="ROBOT",
                   help="robot(s) to use as the CAUV, one replay each, or 'all' (default: 1)")
    p.add_argument("--estimator", nargs="+", default=None, metavar="NAME",
                   help="estimators to run (default: every registered one that is not a "
                        "variant of another); 'dead_reckoning' = prediction")
    p.add_argument("--slot", type=number_arg("--slot"), default=None, metavar="SECONDS",
                   help="TDMA thinning: at most one range every SECONDS (default: all ranges)")
    p.add_argument("--schedule", choices=SCHEDULES, default=None,
                   help="with --slot: keep the first range of each slot, or the first one "
                        "with the slot's owner when slots go round robin over the FAUVs "
                        f"(default: {d.schedule})")
    p.add_argument("--direction", choices=DIRECTIONS, default=None,
                   help="CAUV-FAUV ranges to use: measured by the CAUV, by the FAUVs, or both "
                        f"(default: {d.direction}); FAUV-FAUV ranges are always dropped")
    p.add_argument("--start", type=number_arg("--start", lo_open=False), default=None,
                   metavar="S", help="start S seconds after the first common ground-truth "
                                     "time (default: 0, or the calibration's start)")
    p.add_argument("--duration", type=number_arg("--duration"), default=None, metavar="S",
                   help="replay S seconds (default: to the last common ground-truth time)")
    p.add_argument("--dt", type=number_arg("--dt"), default=None,
                   help=f"odometry grid step in seconds (default: {d.dt:g})")
    p.add_argument("--range-std", type=number_arg("--range-std"), default=None, metavar="M",
                   help=f"range noise std the filters assume, m (default: {d.range_std:g})")
    qd = " ".join(f"{v:g}" for v in d.q_density)
    p.add_argument("--q", type=number_arg("--q", lo_open=False), nargs=3, default=None,
                   metavar=("VX", "VY", "TURN"),
                   help="odometry noise densities (m^2/s, m^2/s, rad^2/s); per-step Q = "
                        f"density / dt (default: {qd})")
    p.add_argument("--gate", type=_gate, default=_UNSET, metavar="P",
                   help=f"chi-square gate probability for ranges, or 'none' "
                        f"(default: {d.gate_prob:g})")
    p.add_argument("--out", metavar="DIR", help="write replay.json and trajectories here")
    p.add_argument("--json", action="store_true", help="print the JSON document on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no warnings")


#: ``--gate`` not given (None means "no gate")
_UNSET = object()


def settings_from_args(args: argparse.Namespace):
    """The replay settings: ``--config``'s calibration (if any), then the options given."""
    from ..calibration import calibration_settings, load_calibration
    from ..replay.driver import ReplaySettings

    given = {"dt": args.dt, "q_density": None if args.q is None else tuple(args.q),
             "range_std": args.range_std, "slot": args.slot, "schedule": args.schedule,
             "direction": args.direction, "start": args.start, "duration": args.duration}
    gate = {} if args.gate is _UNSET else {"gate_prob": args.gate}
    if args.config:
        cal = load_calibration(args.config)
        s = calibration_settings(cal, **given)
    else:
        s = ReplaySettings(**{k: v for k, v in given.items() if v is not None})
    import dataclasses

    return dataclasses.replace(s, block_steps=max(1, round(5.0 / s.dt)), **gate)


def _cauvs(values: list[str], subjects: list[int], skipped: list[int]) -> list[int]:
    if any(v.lower() == "all" for v in values):
        if len(values) > 1:
            raise ValueError(f"--cauv must be robot numbers or 'all' alone, got {values}")
        return list(subjects)
    out = []
    extra = f" (robot(s) {skipped} skipped: see the warnings)" if skipped else ""
    for v in values:
        try:
            c = int(v)
        except ValueError:
            c = None
        if c not in subjects:
            raise ValueError(f"--cauv must be robot numbers among {subjects}{extra} or 'all', "
                             f"got {v!r}")
        out.append(c)
    return list(dict.fromkeys(out))


def _estimators_and_settings(args: argparse.Namespace):
    """The estimator names and the :class:`~coopnav_env.replay.driver.ReplaySettings`
    (``--config`` read and checked here: before any output or data)."""
    from estimators import available

    from ..replay.driver import default_estimators

    settings = settings_from_args(args)
    reg = available()
    if args.estimator is None:
        names = default_estimators()
    else:
        names = [_ALIASES.get(n, n) for n in args.estimator]
        for n in names:
            if n not in reg:
                raise ValueError(f"--estimator must be among {', '.join(reg)} "
                                 f"(or dead_reckoning), got {n!r}")
        names = list(dict.fromkeys(names))
    return names, settings


def check(args: argparse.Namespace) -> None:
    """The estimator names and the replay settings (the dataset is read by ``run``)."""
    _estimators_and_settings(args)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import __version__
    from ..io import OutputDir
    from ..replay.driver import replay_dataset
    from ..replay.mrclam import load_mrclam
    from .common import show_progress

    names, settings = _estimators_and_settings(args)
    ds = load_mrclam(args.path)
    if not args.quiet:
        for w in ds.warnings:
            print(f"coopnav replay: warning: {w}", file=sys.stderr)
    cauvs = _cauvs(args.cauv, ds.subjects, ds.skipped)
    doc, results = replay_dataset(ds, cauvs, names, settings, progress=show_progress(args))
    doc = {"dataset": doc.pop("dataset"), "robots": doc.pop("robots"),
           "coopnav_version": __version__, "path": str(ds.path), **doc}
    if args.out:
        with OutputDir(args.out) as out:
            out.write_json("replay.json", doc)
            for c, res in results.items():
                inp = res.input
                np.savez_compressed(
                    out.path(f"trajectories_cauv{c}.npz"), time=inp.times, t0=inp.t0,
                    subjects=np.array(inp.subjects), truth=inp.truth, truth_ok=inp.truth_ok,
                    **{f"est_{sc.key}": sc.traj for sc in res.scores.values()})
    if args.json:
        from ..io import to_jsonable

        print(json.dumps(to_jsonable(doc), indent=2))
    else:
        for c, res in results.items():
            info = doc["cauv_info"][str(c)]
            print(f"{ds.name}: CAUV robot {c}, FAUVs {info['fauvs']}, "
                  f"{info['replay_seconds']:.1f} s, {info['ranges']['used']} ranges used")
            print(f"  {'estimator':<16s} {'CAUV err [m]':>12s} {'CAUV NEES':>10s} "
                  f"{'95% bounds':>13s} {'verdict':<14s} {'FAUV err [m]':>12s}")
            for sc in res.scores.values():
                lo, hi = sc.nees_bounds[0]
                print(f"  {sc.key:<16s} {sc.mean_error[0]:12.3f} {sc.nees[0]:10.2f} "
                      f"  [{lo:4.2f}, {hi:4.2f}] {sc.nees_verdict[0]:<14s} "
                      f"{np.mean(sc.mean_error[1:]):12.3f}")
            print("  NEES: pose (3 dof) averaged over the block ends; bounds for the effective "
                  "number of independent block ends (per robot in the JSON)")
        if args.out:
            print(f"wrote {args.out}")
    return 0
