r"""``coopnav consistency``: average NEES of every estimator with 95 % chi-square bounds.

For each estimator and each slot end k (after the slot's range was processed)
the command averages the pose NEES (3 dof; heading error wrapped) and the
position NEES (2 dof) of the CAUV over the M Monte Carlo runs: ANEES_k. For a
consistent filter M * ANEES_k ~ chi2(M * dof), so ANEES_k lies within
``metrics.nees_bounds(dof, M)`` 95 % of the time. The command reports

* the time average of ANEES_k over the slots and the bounds for M runs
  (the runs are independent; the slots of one run are not, so these bounds,
  not the much narrower ones for M x slots samples, are the fair ones),
* the fraction of slots whose ANEES_k falls inside the bounds,
* a verdict from the time average: ``consistent`` (inside), ``overconfident``
  (above: covariance too small) or ``conservative`` (below),
* the same pose ANEES for the FAUVs (pooled) and the eq. 7 CAUV error,
* the NEES of the team's error along the unobservable directions (global
  translation and rotation, 3 dof; and the rotation alone, 1 dof), for the
  estimators that keep a joint covariance of the team (see
  :func:`joint_belief`): with ranges only these directions are never
  observed, so an estimator that gains spurious information along them (the
  standard EKFs; FEJ does not) is overconfident there first,
* with ``--plot FILE``, a PNG of the per-slot CAUV pose ANEES of every
  estimator with the 95 % bounds.

Unobservable directions: with :math:`W = N(\hat X)` (3N x 3: translation along x
and y, rotation about the team's estimated centroid;
:func:`estimators.centralized_fej.team_nullspace`) and the team's error
:math:`e = X - \hat X` (headings wrapped), :math:`z = W^T e` has covariance
:math:`W^T P W` and :math:`z^T (W^T P W)^{-1} z \sim \chi^2(3)` for a consistent
filter (the value does not depend on the basis chosen for the span of W).

Runs are those of :func:`coopnav_env.runner.run_monte_carlo` (its per-slot callback).

Reading the result at ``paper_table1``: its turn-rate noise (3.5 deg/s) makes
the heading error large (about 19 deg after 300 s), and the first-order EKF
covariance then misses the along-track "banana" of the dead-reckoning error,
so even prediction-only is overconfident there (ANEES about 4 instead of 3).
Compare an estimator with prediction and the centralized EKF (the best an EKF
does with all the information), and with ``--preset paper_table1_literal``
(small heading noise), where the EKFs are consistent. The ``*_som`` variants
(exact second-moment windows, :mod:`estimators.second_order`) remove the
banana from dead reckoning, the ``*_fej`` variants the spurious information
along the global rotation (:mod:`estimators.centralized_fej`), and the ``*_so``
variants add second-order range updates (:mod:`estimators.range_second_order`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .common import add_scenario_args, positive_int, scenario_from_args, show_progress

if TYPE_CHECKING:
    from ..config import ScenarioConfig

NAME = "consistency"
OUT_KIND = "file"
HELP = "average NEES of each estimator with 95% chi-square bounds (which are consistent)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_scenario_args(p, default="paper_table1")
    p.add_argument("--runs", type=positive_int, default=200, help="Monte Carlo runs (default 200)")
    p.add_argument("--estimators", nargs="+", default=None, metavar="NAME",
                   help="estimators to test (default: all registered)")
    p.add_argument("--batch", type=positive_int, default=500,
                   help="runs simulated at once (default 500; does not change results)")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--out", metavar="FILE", help="also write the JSON result to FILE (atomic)")
    p.add_argument("--plot", metavar="FILE",
                   help="also write a PNG of the per-slot CAUV pose ANEES with the 95%% bounds")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def joint_belief(est, truth_entries: np.ndarray | None, truth_end: np.ndarray):
    """The team's joint belief, where the estimator keeps one: ``(x, P, truth)`` or None.

    * centralized EKFs: the joint mean and covariance, at the current time;
    * Alg2 and its variants: the CAUV's SEKF, whose FAUV entries refer to their
      last transmit instants and its CAUV entry to its last SEKF step
      (``truth_entries`` (B, N, 3): the true poses at those instants, kept by
      :func:`nees_over_time`);
    * estimators without messages (prediction): the local filters, independent;
    * others (Alg1, CI, CONA): None (no joint covariance).
    """
    from estimators.alg2_slam_ekf import Alg2SlamEKF
    from estimators.centralized_ekf import CentralizedEKF

    B = truth_end.shape[0]
    if isinstance(est, CentralizedEKF):
        return est.mean.reshape(B, -1), est.P, truth_end.reshape(B, -1)
    if isinstance(est, Alg2SlamEKF):
        return est.x, est.P, truth_entries.reshape(B, -1)
    if est.uplink is None and not hasattr(est, "P"):
        mean, cov = est.beliefs()
        N = mean.shape[1]
        P = np.zeros((B, 3 * N, 3 * N))
        for n in range(N):
            P[:, 3 * n:3 * n + 3, 3 * n:3 * n + 3] = cov[:, n]
        return mean.reshape(B, -1), P, truth_end.reshape(B, -1)
    return None


def unobservable_nees(x: np.ndarray, P: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """NEES along the global translation + rotation (B,) (3 dof) and the rotation (B,) (1 dof).

    ``x``, ``truth`` (B, 3N) poses, ``P`` (B, 3N, 3N); rotation about the estimated centroid.
    """
    from estimators.centralized_fej import team_nullspace
    from estimators.ekf import nees
    from estimators.models import wrap

    B = x.shape[0]
    poses = x.reshape(B, -1, 3).copy()
    poses[..., :2] -= poses[..., :2].mean(axis=1, keepdims=True)
    W = team_nullspace(poses)
    e = (truth - x).reshape(B, -1, 3)
    e[..., 2] = wrap(e[..., 2])
    z = np.einsum("bnr,bn->br", W, e.reshape(B, -1))
    C = np.einsum("bnr,bnm,bms->brs", W, P, W)
    return nees(z, C), nees(z[:, 2:], C[:, 2:, 2:])


def nees_over_time(cfg: ScenarioConfig, names: Sequence[str], runs: int, seed: int,
                   batch: int = 500, progress: bool = False) -> tuple[dict, int, dict]:
    """Per-slot sums over runs of the NEES of every estimator.

    Returns ``(sums, n_slots, err)`` where ``sums[name]`` is a dict of arrays
    (n_slots, N): ``pose`` and ``pos`` NEES summed over runs, (runs,)
    ``cauv_pose_run``: each run's CAUV pose NEES averaged over the slots, and (n_slots,)
    ``unobs`` / ``rot``: the NEES along the unobservable directions summed over
    runs (NaN for estimators without a joint belief, :func:`joint_belief`);
    ``err[name]`` (runs, N) is the eq. 7 error. The runs are those of
    :func:`coopnav_env.runner.run_monte_carlo`, which computes the sums per slot
    through its ``on_slot`` callback.
    """
    from estimators.alg2_slam_ekf import Alg2SlamEKF
    from estimators.events import RangeEvent

    from ..metrics import pose_nees
    from ..runner import run_monte_carlo

    N, S = cfg.n_auvs, cfg.n_slots
    sums = {n: {"pose": np.zeros((S, N)), "pos": np.zeros((S, N)), "unobs": np.zeros(S),
                "rot": np.zeros(S), "cauv_pose_run": np.zeros(runs)} for n in names}
    entries = {}  # Alg2: true poses at the instants the SEKF entries refer to
    updates = {}  # Alg2: its update counters after the previous slot

    def on_slot(k: int, chunk: slice, block, ests: dict) -> None:
        truth_end = block.truth[:, -1]
        bidx = np.arange(truth_end.shape[0])
        for n, e in ests.items():
            mean, cov = e.beliefs()
            pn = pose_nees(truth_end, mean, cov)
            sums[n]["pose"][k] += pn.sum(axis=0)
            sums[n]["cauv_pose_run"][chunk] += pn[:, 0] / S
            sums[n]["pos"][k] += pose_nees(truth_end, mean, cov,
                                           position_only=True).sum(axis=0)
            if isinstance(e, Alg2SlamEKF):
                if k == 0:  # a new chunk: the entries start at the initial truth
                    entries[n] = np.array(block.truth[:, 0], float, copy=True)
                    updates[n] = np.zeros_like(e.updates)
                ok, updates[n] = e.updates > updates[n], e.updates.copy()
                for ev in block.events:
                    if isinstance(ev, RangeEvent):
                        s_ = ev.sender
                        entries[n][ok, 0] = block.truth[ok, ev.index, 0]
                        entries[n][bidx[ok], s_[ok]] = block.truth[bidx[ok], ev.tx_index, s_[ok]]
            jb = joint_belief(e, entries.get(n), truth_end)
            if jb is None:
                sums[n]["unobs"][k] = np.nan
                sums[n]["rot"][k] = np.nan
            else:
                u3, u1 = unobservable_nees(*jb)
                sums[n]["unobs"][k] += u3.sum()
                sums[n]["rot"][k] += u1.sum()

    res = run_monte_carlo(cfg, list(names), runs=runs, seed=seed, batch=batch,
                          progress=progress, on_slot=on_slot)
    return sums, S, res.err


def verdict(value: float, lo: float, hi: float) -> str:
    if value > hi:
        return "overconfident"
    if value < lo:
        return "conservative"
    return "consistent"


def consistency_report(cfg: ScenarioConfig, names: Sequence[str], runs: int, seed: int,
                       batch: int = 500, progress: bool = False) -> dict:
    """Run the experiment and summarise it (the JSON the command prints)."""
    from ..metrics import nees_bounds

    sums, S, err = nees_over_time(cfg, names, runs, seed, batch, progress)
    b3 = nees_bounds(3, runs)
    b2 = nees_bounds(2, runs)
    b1 = nees_bounds(1, runs)
    out = {"preset": cfg.name, "runs": runs, "seed": seed, "slots": S,
           "observation_time": cfg.observation_time,
           "bounds_95": {"pose_3dof": list(b3), "position_2dof": list(b2),
                         "unobservable_3dof": list(b3), "rotation_1dof": list(b1)},
           "rule": "verdict from the time average of the per-slot ANEES over the runs, "
                   "against the 95% chi-square bounds for the average of `runs` NEES values",
           "estimators": {}}
    for n in names:
        pose = sums[n]["pose"] / runs  # (S, N) ANEES per slot
        pos = sums[n]["pos"] / runs
        c_pose, c_pos = pose[:, 0], pos[:, 0]
        f_pose = pose[:, 1:].mean(axis=1)
        rec = {
            "cauv_pose_anees": float(c_pose.mean()),
            "cauv_pose_in_bounds": float(np.mean((c_pose >= b3[0]) & (c_pose <= b3[1]))),
            "cauv_pose_verdict": verdict(float(c_pose.mean()), *b3),
            "cauv_position_anees": float(c_pos.mean()),
            "cauv_position_in_bounds": float(np.mean((c_pos >= b2[0]) & (c_pos <= b2[1]))),
            "cauv_position_verdict": verdict(float(c_pos.mean()), *b2),
            "fauv_pose_anees": float(f_pose.mean()),
            "fauv_pose_verdict": verdict(float(f_pose.mean()), *b3),
            "cauv_mean_error_m": float(err[n][:, 0].mean()),
            "cauv_pose_anees_per_slot": c_pose.tolist(),
            "cauv_position_anees_per_slot": c_pos.tolist(),
        }
        # the median over runs of each run's time-averaged NEES (the average is heavy-tailed;
        # compare medians between estimators: a consistent filter's is below 3, skewed)
        rec["cauv_pose_nees_run_median"] = float(np.median(sums[n]["cauv_pose_run"]))
        unobs = sums[n]["unobs"] / runs
        rot = sums[n]["rot"] / runs
        has = bool(np.all(np.isfinite(unobs)))
        rec["unobservable_anees"] = float(unobs.mean()) if has else None
        rec["unobservable_verdict"] = verdict(float(unobs.mean()), *b3) if has else None
        rec["rotation_anees"] = float(rot.mean()) if has else None
        rec["unobservable_anees_per_slot"] = unobs.tolist() if has else None
        out["estimators"][n] = rec
    return out


def format_table(rep: dict) -> str:
    b3, b2 = rep["bounds_95"]["pose_3dof"], rep["bounds_95"]["position_2dof"]
    lines = [
        f"consistency: {rep['preset']}, {rep['runs']} runs x {rep['slots']} slots, "
        f"seed {rep['seed']}",
        f"95% chi-square bounds for the average NEES of {rep['runs']} runs: "
        f"pose (3 dof) [{b3[0]:.2f}, {b3[1]:.2f}], position (2 dof) [{b2[0]:.2f}, {b2[1]:.2f}]",
        "",
        f"{'estimator':<14s} {'CAUV pose':>9s} {'in bnds':>7s} {'CAUV pos':>9s} "
        f"{'in bnds':>7s} {'FAUV pose':>9s} {'unobs':>8s} {'rot':>7s} {'err (m)':>8s}  "
        f"verdict (CAUV pose)",
    ]
    for n, r in rep["estimators"].items():
        u = "-" if r.get("unobservable_anees") is None else f"{r['unobservable_anees']:.2f}"
        ro = "-" if r.get("rotation_anees") is None else f"{r['rotation_anees']:.2f}"
        lines.append(
            f"{n:<14s} {r['cauv_pose_anees']:9.2f} {100 * r['cauv_pose_in_bounds']:6.0f}% "
            f"{r['cauv_position_anees']:9.2f} {100 * r['cauv_position_in_bounds']:6.0f}% "
            f"{r['fauv_pose_anees']:9.2f} {u:>8s} {ro:>7s} {r['cauv_mean_error_m']:8.2f}  "
            f"{r['cauv_pose_verdict']}")
    ok = [n for n, r in rep["estimators"].items() if r["cauv_pose_verdict"] == "consistent"]
    lines += ["", "consistent (CAUV pose): " + (", ".join(ok) if ok else "none"),
              "ANEES = NEES averaged over runs at each slot end, then over slots; 'in bnds' = "
              "share of slots inside the bounds.",
              f"unobs = ANEES of the team error along global translation + rotation (3 dof, "
              f"bounds as the pose); rot = rotation alone (1 dof, bounds "
              f"[{rep['bounds_95']['rotation_1dof'][0]:.2f}, "
              f"{rep['bounds_95']['rotation_1dof'][1]:.2f}]); '-' = no joint covariance."]
    return "\n".join(lines)


OUTPUT_ARGS = ("out", "plot")


def _estimators(args: argparse.Namespace) -> list[str]:
    from estimators import available
    from estimators.validation import one_of

    from ..reproduce import table1_estimators

    reg = available()
    names = list(args.estimators or table1_estimators(variants=True))
    for n in names:
        one_of("--estimators", n, reg, quote=False)
    return names


def check(args: argparse.Namespace) -> None:
    """The scenario, the estimators, ``--plot`` and the memory of a ``--batch``."""
    from ..io import check_output_file
    from ..memory import check_memory, run_bytes

    cfg = scenario_from_args(args)
    names = _estimators(args)
    if args.plot:
        check_output_file(args.plot, "--plot")
    check_memory("--batch", min(args.batch, args.runs), run_bytes(cfg, len(names)))


def run(args: argparse.Namespace) -> int:
    from ..io import atomic_write_json, to_jsonable

    cfg = scenario_from_args(args)
    names = _estimators(args)
    rep = consistency_report(cfg, names, args.runs, args.seed, args.batch,
                             progress=show_progress(args))
    if args.out:
        atomic_write_json(args.out, rep)
    if args.plot:
        write_plot(rep, args.plot)
    if args.json:
        json.dump(to_jsonable(rep), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_table(rep))
        if args.out:
            print(f"wrote {args.out}")
        if args.plot:
            print(f"wrote {args.plot}")
    return 0


def write_plot(rep: dict, path: str) -> None:
    """The per-slot CAUV pose ANEES PNG, written atomically (temporary file + rename)."""
    from ..io import atomic_write
    from ..plotting import plot_nees_per_slot

    atomic_write(path, lambda tmp: plot_nees_per_slot(rep, tmp), suffix=".png")
