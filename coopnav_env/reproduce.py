"""Reproduce the paper's Table I and Figures 2-8, one function (and command) each.

Every experiment returns a JSON-able dict and writes its files (JSON, CSV, PNG,
``run.json`` with config, seed and package version) atomically into an output
folder. Nothing is tuned to match the paper: the paper's values are printed
beside the measured ones and the differences are reported as found.
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .config import ScenarioConfig, preset
from .io import OutputDir
from .metrics import ci95, summarize
from .runner import run_monte_carlo

__all__ = ["PAPER_TABLE1", "FIGURE_ESTIMATORS", "table1_estimators",
           "table1", "obs_time_sweep", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig2",
           "EXPERIMENTS"]

#: Table I of the paper: mean Euclidean CAUV error (m) and variance over 400 runs.
PAPER_TABLE1: dict[str, tuple[float | None, float | None]] = {
    "prediction": (8.2, 20.5),
    "cona": (11.6, 21.0),
    "cona_modified": (22.3, None),
    "alg1": (3.3, 2.4),
    "alg2": (3.0, 1.6),
}


def table1_estimators(variants: bool = False, real_data: bool = True) -> list[str]:
    """Table I's rows: the paper's, then every other registered estimator that is not a
    variant of another (the references: the centralized EKF, covariance intersection);
    with ``variants``, then the other registered estimators (the consistency variants:
    extra rows of Table I and curves of Fig. 3), each family after its row. Without
    ``real_data``, leave out the filters built for recorded data (their class's
    ``real_data``): ``coopnav reproduce table1``'s default rows."""
    from estimators import available, estimator_class, family

    names = available(aliases=False)  # the variants under their grammar names only
    if not real_data:
        names = [n for n in names if not estimator_class(n).real_data]
    rows = [*PAPER_TABLE1, *(n for n in names if family(n) == n and n not in PAPER_TABLE1)]
    extra = sorted((n for n in names if n not in rows), key=lambda n: rows.index(family(n)))
    return rows + extra if variants else rows


LABELS = {"prediction": "Prediction", "cona": "CONA", "cona_modified": "CONA, modified",
          "alg1": "Alg1", "alg2": "Alg2", "cekf": "Centralized EKF (reference)",
          "ci": "Covariance intersection (reference)",
          "prediction_smw": "Prediction, 2nd-moment window",
          "alg2_fej": "Alg2, FEJ", "alg2_fej_smw": "Alg2, FEJ + 2nd-moment window",
          "alg2_fej_smw_sor": "Alg2, FEJ + 2nd-moment window + 2nd-order range",
          "cekf_fej": "Centralized EKF, FEJ", "cekf_fej_smw": "CEKF, FEJ + 2nd-moment window",
          "cekf_fej_smw_sor": "CEKF, FEJ + 2nd-moment window + 2nd-order range",
          "prediction_bias": "Prediction, odometry-bias states",
          "alg2_bias": "Alg2, odometry-bias states", "cekf_bias": "CEKF, odometry-bias states",
          "alg2_inv": "Alg2, invariant EKF", "cekf_inv": "CEKF, invariant EKF",
          "alg2_bias_inv": "Alg2, invariant EKF + bias states",
          "cekf_bias_inv": "CEKF, invariant EKF + bias states",
          "alg2_inv_smw_sor": "Alg2, invariant EKF + 2nd-moment window + 2nd-order range",
          "cekf_inv_smw_sor": "CEKF, invariant EKF + 2nd-moment window + 2nd-order range"}

#: Observation times of the Fig. 3/4 sweep (s).
OBS_TIMES = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0)

#: the estimators each figure runs by default, in its order (Table I's:
#: :func:`table1_estimators`)
FIGURE_ESTIMATORS: dict[str, tuple[str, ...]] = {
    "fig2": ("prediction", "alg2"),
    "fig3": ("prediction", "alg1", "alg2", "cekf", "ci", "alg2_fej", "alg2_fej_smw",
             "alg2_fej_smw_sor", "cekf_fej_smw_sor", "alg2_inv_smw_sor"),
    "fig4": ("alg1", "alg2"), "fig5": ("prediction",),
    **dict.fromkeys(("fig6", "fig7", "fig8"), ("alg2", "prediction"))}


def _available(names: Sequence[str]) -> list[str]:
    from estimators import available

    have = set(available())
    missing = [n for n in names if n not in have]
    if missing:
        raise ValueError(f"estimators {', '.join(missing)} are not registered; available: "
                         f"{', '.join(sorted(have))}")
    return list(names)


def _meta(cfg: ScenarioConfig, seed: int, runs: int, seconds: float, **extra) -> dict:
    return {"coopnav_version": __version__, "seed": seed, "runs": runs,
            "wall_seconds": round(seconds, 3), "python": platform.python_version(),
            "numpy": np.__version__, "config": cfg.to_dict(), **extra}


def _guarded(cfg: ScenarioConfig, obs: float) -> ScenarioConfig:
    """``cfg`` at observation time ``obs`` (guard time kept below it)."""
    guard = min(cfg.acoustic.guard_time, round(0.5 * obs / cfg.dt) * cfg.dt)
    return cfg.with_(observation_time=obs, acoustic__guard_time=guard)


# ----------------------------------------------------------------------------- Table I
def table1(runs: int = 400, seed: int = 0, out: str | Path | None = None,
           estimators: Sequence[str] | None = None,
           progress: bool = True,
           config: ScenarioConfig | None = None) -> dict[str, Any]:
    """Table I: mean CAUV eq. 7 error and its variance over runs, every algorithm.

    4 AUVs sharing one control sequence, random initial poses, 300 s,
    observation time 5 s, no GPS (preset ``paper_table1``). By default every registered
    estimator but the real-data filters, in the order of :func:`table1_estimators` (the
    paper's rows first; ``table1_estimators(variants=True)`` for every row).
    Estimators never change the simulated world, so adding rows leaves the others'
    numbers bit-identical.
    """
    cfg = config or preset("paper_table1")
    names = _available(table1_estimators(True, real_data=False) if estimators is None
                       else estimators)
    t0 = time.perf_counter()
    res = run_monte_carlo(cfg, names, runs=runs, seed=seed, progress=progress)
    secs = time.perf_counter() - t0
    algos = {}
    for n in names:
        s = summarize(res.err[n][:, 0])
        s["ci95_m"] = ci95(res.err[n][:, 0])
        s["fauv_mean_error_m"] = float(res.err[n][:, 1:].mean())
        s["nees_cauv"] = float(res.nees[n][:, 0].mean())
        s["bytes_per_run"] = float(res.bytes_sent[n].mean())
        paper = PAPER_TABLE1.get(n, (None, None))
        s["paper_mean_error_m"], s["paper_variance"] = paper
        algos[n] = s
    result = {"runs": runs, "algorithms": algos, "seed": seed, "wall_seconds": secs}
    if out is not None:
        with OutputDir(out) as od:
            od.write_json("table1.json", result)
            od.write_text("table1.csv", _table1_csv(algos))
            od.write_json("run.json", _meta(cfg, seed, runs, secs, estimators=names))
            from .plotting import plot_table1

            plot_table1(algos, od.path("table1.png"), runs)
    return result


def _table1_csv(algos: dict) -> str:
    rows = ["algorithm,mean_error_m,variance,ci95_m,paper_mean_error_m,paper_variance"]
    for n, s in algos.items():
        f = lambda v: "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4f}"
        rows.append(f"{n},{f(s['mean_error_m'])},{f(s['variance'])},{f(s['ci95_m'])},"
                    f"{f(s['paper_mean_error_m'])},{f(s['paper_variance'])}")
    return "\n".join(rows) + "\n"


def format_table1(result: dict) -> str:
    """The Table I printout: measured beside the paper."""
    w = max([38, *(len(LABELS.get(n, n)) for n in result["algorithms"])])  # the widest label
    lines = [f"Table I ({result['runs']} runs, 300 s, observation time 5 s, no GPS): "
             "CAUV mean Euclidean error (eq. 7)",
             f"{'algorithm':{w}s} {'mean (m)':>9s} {'variance':>9s} {'paper mean':>11s} "
             f"{'paper var':>10s}"]
    for n, s in result["algorithms"].items():
        pm = "" if s["paper_mean_error_m"] is None else f"{s['paper_mean_error_m']:.1f}"
        pv = "" if s["paper_variance"] is None else f"{s['paper_variance']:.1f}"
        lines.append(f"{LABELS.get(n, n):{w}s} {s['mean_error_m']:9.2f} {s['variance']:9.2f} "
                     f"{pm:>11s} {pv:>10s}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- Fig. 3 / 4
def obs_time_sweep(names: Sequence[str], runs: int, seed: int, obs_times=OBS_TIMES,
                   progress: bool = True, config: ScenarioConfig | None = None) -> dict:
    """Mean CAUV and FAUV eq. 7 error against observation time (Table I setting)."""
    base = config or preset("paper_table1")
    names = _available(names)
    curves: dict[str, dict[str, list[float]]] = {
        n: {"cauv": [], "fauv": [], "cauv_ci95": [], "fauv_ci95": []} for n in names}
    try:
        from tqdm.auto import tqdm

        it = tqdm(obs_times, desc="observation times", disable=not progress, leave=False)
    except ImportError:  # pragma: no cover
        it = obs_times
    for obs in it:
        cfg = _guarded(base, float(obs))
        res = run_monte_carlo(cfg, names, runs=runs, seed=seed, progress=False)
        for n in names:
            c, f = res.err[n][:, 0], res.err[n][:, 1:].mean(axis=1)
            curves[n]["cauv"].append(float(c.mean()))
            curves[n]["fauv"].append(float(f.mean()))
            curves[n]["cauv_ci95"].append(ci95(c))
            curves[n]["fauv_ci95"].append(ci95(f))
    return {"runs": runs, "seed": seed, "observation_times": list(map(float, obs_times)),
            "curves": curves, "n_auvs": base.n_auvs}


def crossing_claims(sweep: dict) -> dict[str, Any]:
    """The paper's Fig. 3 claim: Alg2 better below 10 s, Alg1 better above 25 s."""
    t = np.array(sweep["observation_times"])
    a1 = np.array(sweep["curves"]["alg1"]["cauv"])
    a2 = np.array(sweep["curves"]["alg2"]["cauv"])
    below, above = t < 10, t > 25
    return {
        "alg2_better_below_10s": bool(np.all(a2[below] < a1[below])),
        "alg1_better_above_25s": bool(np.all(a1[above] < a2[above])),
        "alg2_minus_alg1_m": dict(zip(map(str, t.tolist()), (a2 - a1).round(4).tolist())),
    }


def shift_factor(sweep: dict, name: str = "alg2") -> dict[str, float]:
    """Fig. 4(b): the factor s for which FAUV(t) best matches CAUV(s t) (log-time fit)."""
    t = np.array(sweep["observation_times"])
    cauv = np.array(sweep["curves"][name]["cauv"])
    fauv = np.array(sweep["curves"][name]["fauv"])
    lt = np.log(t)
    best, best_s = np.inf, math.nan
    for s in np.exp(np.linspace(np.log(0.5), np.log(8.0), 301)):
        # compare FAUV at t with CAUV at s*t where s*t is inside the measured range
        ok = (t * s >= t[0]) & (t * s <= t[-1])
        if ok.sum() < 3:
            continue
        c_at = np.interp(lt[ok] + np.log(s), lt, cauv)
        rms = float(np.sqrt(np.mean((c_at - fauv[ok]) ** 2)))
        if rms < best:
            best, best_s = rms, float(s)
    return {"best_shift_factor": best_s, "rms_m": best, "paper_shift_factor": float(
        sweep["n_auvs"] - 1)}


def fig3(runs: int = 200, seed: int = 0, out=None, progress: bool = True,
         names: Sequence[str] = FIGURE_ESTIMATORS["fig3"],
         obs_times: Sequence[float] = OBS_TIMES) -> dict:
    """Fig. 3: mean CAUV error against observation time, 4 AUVs, no GPS."""
    t0 = time.perf_counter()
    sweep = obs_time_sweep(names, runs, seed, obs_times=obs_times, progress=progress)
    sweep["claims"] = crossing_claims(sweep) if {"alg1", "alg2"} <= set(names) else {}
    secs = time.perf_counter() - t0
    if out is not None:
        with OutputDir(out) as od:
            od.write_json("fig3.json", sweep)
            od.write_json("run.json", _meta(preset("paper_table1"), seed, runs, secs))
            from .plotting import plot_sweep

            plot_sweep(sweep, od.path("fig3.png"), which="cauv",
                       title="Fig. 3: mean CAUV error vs observation time (4 AUVs, no GPS)")
    return sweep


def fig4(runs: int = 200, seed: int = 0, out=None, progress: bool = True,
         names: Sequence[str] = FIGURE_ESTIMATORS["fig4"],
         obs_times: Sequence[float] = OBS_TIMES) -> dict:
    """Fig. 4: FAUV and CAUV error against observation time; the n-fold shift of the FAUV curve."""
    t0 = time.perf_counter()
    sweep = obs_time_sweep(names, runs, seed, obs_times=obs_times, progress=progress)
    sweep["shift"] = {n: shift_factor(sweep, n) for n in names}
    secs = time.perf_counter() - t0
    if out is not None:
        with OutputDir(out) as od:
            od.write_json("fig4.json", sweep)
            od.write_json("run.json", _meta(preset("paper_table1"), seed, runs, secs))
            from .plotting import plot_fig4

            plot_fig4(sweep, od.path("fig4.png"))
    return sweep


# ----------------------------------------------------------------------------- Fig. 5-8
def _x_error_run(cfg: ScenarioConfig, name: str, seed: int, vehicles=(0,),
                 bound_runs: int = 0) -> dict:
    """One run's x error with the estimator's 3-sigma bound; optionally, over
    ``bound_runs`` runs, the fraction of steps inside the bound."""
    res = run_monte_carlo(cfg, [name], runs=1, seed=seed, record=True, record_cov=True,
                          progress=False)
    out: dict[str, Any] = {"estimator": name, "seed": seed, "times": res.times.tolist()}
    for v in vehicles:
        err = res.truth[0, :, v, 0] - res.traj[name][0, :, v, 0]
        sig3 = 3 * np.sqrt(np.maximum(res.cov[name][0, :, v, 0, 0], 0.0))
        pos = np.hypot(res.truth[0, :, v, 0] - res.traj[name][0, :, v, 0],
                       res.truth[0, :, v, 1] - res.traj[name][0, :, v, 1])
        out[f"vehicle_{v}"] = {"x_error": err.tolist(), "three_sigma": sig3.tolist(),
                               "inside_3sigma_fraction": float(np.mean(np.abs(err) <= sig3)),
                               "mean_position_error_m": float(pos.mean())}
    if bound_runs:
        names = [name] if name == "prediction" else [name, "prediction"]
        many = run_monte_carlo(cfg, names, runs=bound_runs, seed=seed + 1, record=True,
                               record_cov=True, progress=False)
        t = many.times
        for v in vehicles:
            e = many.truth[:, :, v, 0] - many.traj[name][:, :, v, 0]
            s3 = 3 * np.sqrt(np.maximum(many.cov[name][:, :, v, 0, 0], 0.0))
            d = out[f"vehicle_{v}"]
            d["inside_3sigma_fraction_over_runs"] = float(np.mean(np.abs(e) <= s3))
            d["bound_runs"] = bound_runs
            # mean position error per 100 s window over the runs, for the estimator and
            # for prediction only on the same runs (boundedness against unbounded drift)
            win = {}
            for n in names:
                pe = np.hypot(many.truth[:, :, v, 0] - many.traj[n][:, :, v, 0],
                              many.truth[:, :, v, 1] - many.traj[n][:, :, v, 1])
                win[n] = [float(pe[:, (t >= a) & (t < a + 100.0)].mean())
                          for a in np.arange(0.0, t[-1], 100.0)]
            d["window_mean_error_over_runs_m"] = win
    return out


def _windows(err: np.ndarray, times: np.ndarray, width: float = 100.0) -> list[dict]:
    """RMS of |error| in consecutive windows (to judge boundedness)."""
    out = []
    t_end = times[-1]
    a = 0.0
    while a < t_end - 1e-9:
        m = (times >= a) & (times < a + width)
        out.append({"from_s": a, "to_s": min(a + width, t_end),
                    "rms_error_m": float(np.sqrt(np.mean(err[m] ** 2)))})
        a += width
    return out


def _xerror_figure(key: str, cfg: ScenarioConfig, name: str, seed: int, out, title: str,
                   vehicles=(0,), bound_runs: int = 20) -> dict:
    t0 = time.perf_counter()
    r = _x_error_run(cfg, name, seed, vehicles=vehicles, bound_runs=bound_runs)
    times = np.array(r["times"])
    for v in vehicles:
        r[f"vehicle_{v}"]["windows"] = _windows(np.array(r[f"vehicle_{v}"]["x_error"]), times)
    r["figure"] = key
    secs = time.perf_counter() - t0
    if out is not None:
        with OutputDir(out) as od:
            od.write_json(f"{key}.json", r)
            od.write_json("run.json", _meta(cfg, seed, 1, secs, estimator=name))
            from .plotting import plot_xerror

            plot_xerror(r, od.path(f"{key}.png"), title=title, vehicles=vehicles)
    return r


def fig5(seed: int = 0, out=None, progress: bool = True, bound_runs: int = 20) -> dict:
    """Fig. 5: CAUV x error and 3-sigma bound, prediction only (Table I setting)."""
    return _xerror_figure("fig5", preset("paper_table1"), "prediction", seed, out,
                          "Fig. 5: CAUV x error, prediction only", bound_runs=bound_runs)


def fig6(seed: int = 0, out=None, progress: bool = True, bound_runs: int = 20) -> dict:
    """Fig. 6: CAUV x error and 3-sigma bound, Alg2, observation time 5 s, no GPS."""
    return _xerror_figure("fig6", preset("paper_table1"), "alg2", seed, out,
                          "Fig. 6: CAUV x error, Alg2 (5 s, no GPS)", bound_runs=bound_runs)


def fig7(seed: int = 0, out=None, progress: bool = True, bound_runs: int = 20) -> dict:
    """Fig. 7: FAUV1 always surfaced: the CAUV error stays bounded over 700 s."""
    r = _xerror_figure("fig7", preset("paper_fig7"), "alg2", seed, out,
                       "Fig. 7: CAUV x error, Alg2, FAUV1 always surfaced",
                       bound_runs=bound_runs)
    return r


def fig8(seed: int = 0, out=None, progress: bool = True, bound_runs: int = 20) -> dict:
    """Fig. 8: a random FAUV surfaces every 100 s: CAUV and FAUV1 x error, Alg2."""
    return _xerror_figure("fig8", preset("paper_fig8"), "alg2", seed, out,
                          "Fig. 8: x error, Alg2, a random FAUV surfaces every 100 s",
                          vehicles=(0, 1), bound_runs=bound_runs)


def fig2(seed: int = 0, out=None, progress: bool = True) -> dict:
    """Fig. 2: true, Alg2 and prediction-only tracks, 3 FAUVs circling, 320 s."""
    cfg = preset("paper_fig2")
    names = _available(["prediction", "alg2"])
    t0 = time.perf_counter()
    res = run_monte_carlo(cfg, names, runs=1, seed=seed, record=True, progress=False)
    r = {"figure": "fig2", "seed": seed,
         "mean_error_m": {n: res.err[n][0].tolist() for n in names}}
    if out is not None:
        with OutputDir(out) as od:
            od.write_json("fig2.json", r)
            od.write_json("run.json", _meta(cfg, seed, 1, time.perf_counter() - t0))
            from .plotting import plot_tracks

            plot_tracks(res.truth[0], {"Alg2": res.traj["alg2"][0],
                                       "prediction": res.traj["prediction"][0]},
                        od.path("fig2.png"),
                        title="Fig. 2: Alg2 and prediction only, 3 FAUVs, 5 s, no GPS")
    return r


EXPERIMENTS = {"table1": table1, "fig2": fig2, "fig3": fig3, "fig4": fig4, "fig5": fig5,
               "fig6": fig6, "fig7": fig7, "fig8": fig8}
