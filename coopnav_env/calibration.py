r"""Noise and odometry-bias calibration from a recording with ground truth (one time window).

:func:`fit_calibration` takes a :class:`~coopnav_env.replay.driver.ReplayInput` (the
estimator input of a recording, with its ground truth; a simulation gives one too,
:func:`replay_input_from_world`) and a fit window, and fits, with nothing but the
odometry, the ranges and the ground truth *inside that window*:

1. **Each robot's odometry model** (per robot, over non-overlapping windows of
   ``window`` seconds where the truth is available). The sensor model is

   .. math::  v_m = (1 + s)\,R(-\delta)\,v + \nu_v, \qquad
              \omega_m = (1 + a)\,\omega + b + \nu_\omega

   (speed scale error s, turn scale error a, gyro bias b, and the *crab angle*
   :math:`\delta` between the body axis the heading refers to and the direction the
   vehicle actually moves in: a robot with a 1 degree offset slips sideways by 1.7 cm
   per metre; the simulator's ``odometry.speed_scale`` and ``odometry.gyro_bias`` are
   s and b, :mod:`coopnav_env.config`). In each window the measured along-track
   distance :math:`\sum v_{m,x} dt` is regressed on the true one (the Vicon motion in
   the body frame of the true headings), the true across-track distance on the true
   along-track one (slope :math:`\tan\delta`), and the measured heading change
   :math:`\sum \omega_m dt` on the true heading change and the window length: least
   squares, with standard errors.
2. **Noise densities** Q (per second, as ``coopnav replay --q``), along track (vx),
   across track (vy: the slip of a non-holonomic robot) and in heading (turn). With the
   fitted model removed, the variance of the residual over windows of length T is, for
   white noise of density q plus a random walk of the bias of density :math:`\sigma^2`,

   .. math::  \mathrm{Var}(T) = c + q\,T + r\,T^3, \qquad r = \sigma^2 \bar v^2 / 3
              \text{ (speed scale)}, \quad r = \sigma_b^2 / 3 \text{ (gyro bias)}

   (:math:`\bar v^2`: the mean squared speed; c absorbs short-term correlation and the
   ground truth's own noise). ``density_windows`` gives the lengths T; the fit is a
   least-squares fit weighted by the chi-square variance of each Var(T) (2 Var^2 / n),
   with r >= 0, and gives q and the bias random walks with 95 % confidence intervals
   (a white residual has the same Var(T) / T at every length: ``[fit]`` lists them).
3. **Range noise** R: the residuals of the robot-robot ranges against the ground-truth
   distance at their time stamps (the innovations of a filter that knows the truth),
   inliers only (within 4 robust standard deviations, 1.4826 x MAD, of the median;
   outliers are left to the estimators' chi-square gate). Their variance is fitted as
   :math:`R(d) = \sigma_0^2 + (k\,d)^2` (a camera's range error grows with the
   distance; least squares of the squared residuals on :math:`(1, d^2)`), and the
   correlation of the normalized residuals of the same observer and target at lags of
   1-8 s as :math:`\rho(\tau) = e^{-\tau/\tau_c}`. ``coopnav replay`` then gives each
   range the variance :math:`R(z)\,\coth(\Delta / 2\tau_c)`, :math:`\Delta` the time since
   the previous range of the same pair that it uses: the variance of the mean of an
   exponentially correlated sequence sampled every :math:`\Delta` is
   :math:`R \coth(\Delta / 2\tau_c)` times that of independent samples, so ranges taken
   faster than the errors decorrelate count for what they are worth.
4. **The bias filters' prior**: with the fitted odometry model applied to the controls
   (``[odometry] apply = true``, the default), what is left is the model's error at
   another time: the prior standard deviations of s and b are the RMS over robots of
   the difference between their fits on ``chunk``-second pieces of the fit window and
   on the whole window (estimation noise included: conservative); without it, the RMS
   of the robots' fitted biases.

Nothing here looks at any estimator's error: the scored window is never read. The
result is a :class:`Calibration`, written by :meth:`Calibration.to_toml` as the TOML that
``coopnav replay --config`` reads (:func:`load_calibration`; the layout is documented in
``docs/guide/calibration.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimators.models import wrap
from estimators.validation import number

__all__ = ["Calibration", "fit_calibration", "load_calibration", "calibration_settings",
           "replay_input_from_world", "CALIBRATION_KEYS"]

#: the tables and keys of a calibration TOML that ``coopnav replay --config`` reads
CALIBRATION_KEYS = {
    "calibration": ("dataset", "fit_start", "fit_duration", "window", "chunk", "dt",
                    "coopnav_version", "source"),
    "replay": ("q_density", "range_std", "range_rel", "range_corr_time", "start", "duration",
               "gate_prob", "dt"),
    "bias": ("prior_std", "random_walk"),
    "odometry": ("apply", "robots"),
    "fit": None,  # diagnostics: free-form, not read
}
_ROBOT_KEYS = ("speed_scale", "turn_scale", "gyro_bias", "crab_angle", "speed_scale_se",
               "turn_scale_se", "gyro_bias_se", "crab_angle_se")


def _chi2_ci(var: float, n: int) -> tuple[float, float]:
    """95 % interval of a variance estimated from n independent zero-mean samples."""
    from scipy.stats import chi2

    if n < 1 or not math.isfinite(var):
        return (math.nan, math.nan)
    return (n * var / chi2.ppf(0.975, n), n * var / chi2.ppf(0.025, n))


@dataclass
class RobotOdometry:
    """One robot's fitted odometry model: v_m = (1 + s) R(-delta) v, w_m = (1 + a) w + b."""

    speed_scale: float
    turn_scale: float
    gyro_bias: float
    crab_angle: float
    speed_scale_se: float
    turn_scale_se: float
    gyro_bias_se: float
    crab_angle_se: float
    windows: int


@dataclass
class Calibration:
    """What :func:`fit_calibration` found; :meth:`to_toml` writes it."""

    dataset: str
    fit_start: float
    fit_duration: float
    dt: float
    window: float
    chunk: float
    q_density: tuple[float, float, float]
    q_density_ci95: tuple[tuple[float, float], ...]
    var_over_t: dict[str, list[float]]
    windows_used: int
    range_std: float
    range_std_ci95: tuple[float, float]
    range_robust_std: float
    range_bias: float
    ranges_used: int
    range_outliers: int
    range_rel: float
    range_corr_time: float
    range_corr: dict[str, float]
    robots: dict[int, RobotOdometry]
    bias_rw: tuple[float, float]
    bias_rw_ci95: tuple[tuple[float, float], ...]
    bias_prior_std: tuple[float, float]
    apply_odometry: bool = True
    score_start: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The TOML document as a dict (tables ``calibration``, ``replay``, ``bias``,
        ``odometry``, ``fit``)."""
        from . import __version__

        replay: dict[str, Any] = {"q_density": list(self.q_density), "range_std": self.range_std,
                                  "range_rel": self.range_rel,
                                  "range_corr_time": self.range_corr_time, "dt": self.dt}
        if self.score_start is not None:
            replay["start"] = self.score_start
        robots = {str(k): {f: getattr(r, f) for f in _ROBOT_KEYS}
                  for k, r in sorted(self.robots.items())}
        return {
            "calibration": {"dataset": self.dataset, "fit_start": self.fit_start,
                            "fit_duration": self.fit_duration, "window": self.window,
                            "chunk": self.chunk, "dt": self.dt,
                            "coopnav_version": __version__, **self.extra},
            "replay": replay,
            "bias": {"prior_std": list(self.bias_prior_std), "random_walk": list(self.bias_rw)},
            "odometry": {"apply": self.apply_odometry, "robots": robots},
            "fit": {"q_density_ci95": [list(c) for c in self.q_density_ci95],
                    "var_over_t": self.var_over_t,
                    "windows_used": self.windows_used,
                    "range_std_ci95": list(self.range_std_ci95),
                    "range_robust_std": self.range_robust_std, "range_bias": self.range_bias,
                    "ranges_used": self.ranges_used, "range_outliers": self.range_outliers,
                    "range_correlation": self.range_corr,
                    "bias_random_walk_ci95": [list(c) for c in self.bias_rw_ci95],
                    "robot_windows": {str(k): r.windows for k, r in sorted(self.robots.items())}},
        }

    def to_toml(self) -> str:
        """The calibration as TOML (what ``coopnav replay --config`` reads)."""
        d = self.to_dict()
        head = (f"# coopnav calibration of {self.dataset}: fitted on t = [{self.fit_start:g}, "
                f"{self.fit_start + self.fit_duration:g}] s after the first common ground-truth "
                f"time\n# (docs/guide/calibration.md). coopnav replay --config FILE reads "
                f"[replay], [bias] and [odometry]; [fit] holds diagnostics.\n")
        return head + _toml_dump(d)


# --------------------------------------------------------------------------- TOML writing
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_dump(d: dict, prefix: str = "") -> str:
    lines, subs = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            subs.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = ""
    if lines:
        out += (f"[{prefix}]\n" if prefix else "") + "\n".join(lines) + "\n\n"
    for k, v in subs:
        out += _toml_dump(v, f"{prefix}.{k}" if prefix else k)
    return out


# --------------------------------------------------------------------------- fitting
def _windows(ok: np.ndarray, lo: int, hi: int, W: int) -> np.ndarray:
    """Starts of the non-overlapping windows [s, s + W] in [lo, hi] with truth throughout."""
    starts = np.arange(lo, hi - W + 1, W)
    if starts.size == 0:
        return starts
    c = np.concatenate([[0], np.cumsum(~ok)])
    bad = c[starts + W + 1] - c[starts]
    return starts[bad == 0]


def _window_sums(u: np.ndarray, truth: np.ndarray, n: int, starts: np.ndarray, W: int,
                 dt: float) -> dict[str, np.ndarray]:
    """Measured and true motion of vehicle n over each window [s, s + W] (body frame of the
    true headings)."""
    th = np.unwrap(truth[:, n, 2])
    dp = np.diff(truth[:, n, :2], axis=0)  # (K, 2)
    mid = 0.5 * (th[:-1] + th[1:])
    c, s = np.cos(mid), np.sin(mid)
    fwd = c * dp[:, 0] + s * dp[:, 1]
    lat = -s * dp[:, 0] + c * dp[:, 1]
    cf = np.concatenate([[0.0], np.cumsum(fwd)])
    cl = np.concatenate([[0.0], np.cumsum(lat)])
    cu = np.concatenate([np.zeros((1, 3)), np.cumsum(u[:, n] * dt, axis=0)])
    e = starts + W
    return {"true_fwd": cf[e] - cf[starts], "true_lat": cl[e] - cl[starts],
            "true_turn": th[e] - th[starts], "meas_fwd": cu[e, 0] - cu[starts, 0],
            "meas_lat": cu[e, 1] - cu[starts, 1], "meas_turn": cu[e, 2] - cu[starts, 2]}


def _lstsq(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Coefficients, their standard errors and the residuals of y ~ X."""
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    dof = max(len(y) - X.shape[1], 1)
    s2 = float(r @ r) / dof
    try:
        cov = s2 * np.linalg.inv(X.T @ X)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        se = np.full(X.shape[1], math.nan)
    return coef, se, r


def _fit_robot(sums: dict[str, np.ndarray], T: float) -> tuple:
    """(s, a, b, delta) and their standard errors of one robot's windows."""
    n = sums["true_fwd"].size
    if n < 3:
        raise ValueError(f"too few windows with ground truth to fit ({n}; need >= 3)")
    X = sums["true_fwd"][:, None]
    (k,), (k_se,), _ = _lstsq(X, sums["meas_fwd"])
    (t,), (t_se,), _ = _lstsq(X, sums["true_lat"])
    Xt = np.column_stack([sums["true_turn"], np.full(n, T)])
    (a1, b), (a_se, b_se), _ = _lstsq(Xt, sums["meas_turn"])
    delta = math.atan(t)
    return (k - 1.0, a1 - 1.0, b, delta), (k_se, a_se, b_se, t_se / (1.0 + t * t))


def _residuals(sums: dict[str, np.ndarray], r: RobotOdometry, T: float) -> tuple:
    """Along-track, across-track and heading residuals of windows of length T."""
    fwd = sums["meas_fwd"] - (1 + r.speed_scale) * sums["true_fwd"]
    lat = sums["true_lat"] - math.tan(r.crab_angle) * sums["true_fwd"] - sums["meas_lat"]
    turn = sums["meas_turn"] - (1 + r.turn_scale) * sums["true_turn"] - r.gyro_bias * T
    return fwd, lat, turn


def _density_fit(T: np.ndarray, var: np.ndarray, n: np.ndarray, cubic: bool) -> tuple:
    """Weighted least squares of Var(T) = c + q T (+ r T^3, r >= 0): (q, r); weights from
    the chi-square variance 2 Var^2 / n of each Var(T)."""
    w = np.sqrt(n / (2.0 * np.maximum(var, 1e-300) ** 2))
    X = np.column_stack([np.ones_like(T), T] + ([T ** 3] if cubic else []))
    coef, *_ = np.linalg.lstsq(X * w[:, None], var * w, rcond=None)
    if cubic and coef[2] < 0:  # no random walk visible: the linear fit
        return _density_fit(T, var, n, False)
    return float(coef[1]), float(coef[2]) if cubic else 0.0


def _densities(inp, robots: dict, lo: int, hi: int, dws: list[float], dt: float,
               drop: np.ndarray | None):
    """Noise densities q (3,) and bias random walks (2,) from Var(T) of the residuals at
    each window length (module docstring, 2.), pooled over robots; the windows touching
    ``drop`` (K+1,) are left out. Also returns the lengths and the Var(T) per component."""
    Ts, var, cnt, v2 = [], {"fwd": [], "lat": [], "turn": []}, [], []
    for Tw in dws:
        Wc = max(1, int(round(Tw / dt)))
        acc = {"fwd": [], "lat": [], "turn": []}
        for n, subj in enumerate(inp.subjects):
            ok = inp.truth_ok[:, n] if drop is None else inp.truth_ok[:, n] & ~drop
            st = _windows(ok, lo, hi, Wc)
            if st.size == 0:
                continue
            sm = _window_sums(inp.u, inp.truth, n, st, Wc, dt)
            for key, r in zip(("fwd", "lat", "turn"), _residuals(sm, robots[subj], Wc * dt)):
                acc[key].append(r)
            v2.append(np.mean((sm["true_fwd"] / (Wc * dt)) ** 2))
        if not acc["fwd"]:
            raise ValueError(f"no window of {Tw:g} s with ground truth in the fit window")
        Ts.append(Wc * dt)
        cnt.append(sum(a.size for a in acc["fwd"]))
        for key in var:
            var[key].append(float(np.mean(np.concatenate(acc[key]) ** 2)))
    Ts_a, cnt_a = np.array(Ts), np.array(cnt, float)
    mean_v2 = max(float(np.mean(v2)), 1e-12)
    q, rw = [], [0.0, 0.0]
    for key in ("fwd", "lat", "turn"):
        qk, rk = _density_fit(Ts_a, np.array(var[key]), cnt_a, key != "lat")
        q.append(qk)
        if key == "fwd":
            rw[0] = rk * 3.0 / mean_v2
        elif key == "turn":
            rw[1] = rk * 3.0
    return np.array(q), np.array(rw), Ts, var


def fit_calibration(inp, fit_start: float = 0.0, fit_duration: float | None = None, *,
                    window: float = 5.0, density_windows: tuple[float, ...] = (5.0, 10.0, 20.0,
                                                                               40.0),
                    chunk: float = 60.0, apply_odometry: bool = True,
                    score_start: float | None = None) -> Calibration:
    """Fit Q, R, each robot's odometry model and the bias random walks (module docstring).

    Parameters
    ----------
    inp : ReplayInput
        The recording on its grid (:func:`coopnav_env.replay.driver.prepare` with
        ``start = 0``, or :func:`replay_input_from_world`); its times are seconds after its
        start.
    fit_start, fit_duration : float
        The fit window [s] on that clock (default: the first half of the recording).
    window : float
        Window length [s] of the robots' odometry fits.
    density_windows : floats
        Window lengths [s] of the noise-density fit (at least 3).
    chunk : float
        Piece length [s] for the bias filters' prior (>= ``window``).
    apply_odometry : bool
        Whether ``coopnav replay`` corrects the controls with the fitted model.
    score_start : float, optional
        ``start`` written into the TOML's ``[replay]`` table (default: the end of the fit
        window, so that the replay scores the data the fit did not see).

    Raises
    ------
    ValueError
        A window outside the recording or too short to fit, naming it.
    """
    dt = inp.settings.dt
    K = inp.K
    span = K * dt
    if fit_duration is None:
        fit_duration = 0.5 * span
    for name, v, lo in (("fit_start", fit_start, 0.0), ("fit_duration", fit_duration, 0.0),
                        ("window", window, dt), ("chunk", chunk, window)):
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)
                                       and v >= lo):
            raise ValueError(f"{name} must be a finite number >= {lo:g}, got {v!r}")
    dws = sorted(float(w) for w in density_windows)
    if len(dws) < 3 or dws[0] < dt:
        raise ValueError(f"density_windows must be at least 3 lengths >= dt={dt:g} s, got "
                         f"{density_windows!r}")
    if fit_start + fit_duration > span + 1e-9 or fit_duration < 3 * max(window, dws[-1]):
        raise ValueError(f"the fit window [{fit_start:g}, {fit_start + fit_duration:g}] s must "
                         f"lie in the recording [0, {span:g}] s and hold at least 3 windows of "
                         f"{max(window, dws[-1]):g} s")
    lo = int(round(fit_start / dt))
    hi = int(round((fit_start + fit_duration) / dt))
    W = max(1, int(round(window / dt)))
    T = W * dt
    robots: dict[int, RobotOdometry] = {}
    used = 0
    for n, subj in enumerate(inp.subjects):
        starts = _windows(inp.truth_ok[:, n], lo, hi, W)
        sums = _window_sums(inp.u, inp.truth, n, starts, W, dt)
        try:
            est, se = _fit_robot(sums, T)
        except ValueError as e:
            raise ValueError(f"robot {subj}: {e} in the fit window of {fit_duration:g} s with "
                             f"windows of {window:g} s") from None
        robots[subj] = RobotOdometry(*est, *se, int(starts.size))
        used += int(starts.size)
    q, rw, Ts, var = _densities(inp, robots, lo, hi, dws, dt, None)
    # 95 % intervals: jackknife over 10 contiguous pieces of the fit window (the window
    # lengths share their data and the residuals may be correlated in time)
    J = 10
    edges = np.linspace(lo, hi, J + 1).round().astype(int)
    reps = []
    for i in range(J):
        drop = np.zeros(inp.K + 1, bool)
        drop[edges[i]:edges[i + 1] + 1] = True
        try:
            qi, rwi, _, _ = _densities(inp, robots, lo, hi, dws, dt, drop)
        except ValueError:
            continue
        reps.append(np.concatenate([qi, rwi]))
    reps = np.array(reps)
    if len(reps) >= 3:
        jse = np.sqrt((len(reps) - 1) / len(reps) * np.sum((reps - reps.mean(0)) ** 2, axis=0))
    else:
        jse = np.full(5, math.nan)
    est = np.concatenate([q, rw])
    ci = [(max(v - 1.96 * e, 0.0), v + 1.96 * e) for v, e in zip(est, jse)]
    q_ci, rw_ci = ci[:3], ci[3:]
    q = [max(v, 0.0) for v in q]
    var_over_t = {f"{t:g}": [var[k][i] / t for k in ("fwd", "lat", "turn")]
                  for i, t in enumerate(Ts)}
    rw = [max(float(v), 0.0) for v in rw]
    rn = _range_noise(inp, fit_start, fit_start + fit_duration)
    prior = _bias_prior(inp, robots, lo, hi, W, chunk, dt, apply_odometry)
    return Calibration(
        dataset=inp.dataset, fit_start=float(fit_start), fit_duration=float(fit_duration),
        dt=float(dt), window=float(T), chunk=float(chunk), q_density=tuple(q),
        q_density_ci95=tuple(q_ci), var_over_t=var_over_t, windows_used=used,
        range_std=rn["std"], range_std_ci95=rn["ci"], range_robust_std=rn["robust"],
        range_bias=rn["bias"], ranges_used=rn["n"], range_outliers=rn["outliers"],
        range_rel=rn["rel"], range_corr_time=rn["corr_time"], range_corr=rn["corr"],
        robots=robots, bias_rw=tuple(rw),
        bias_rw_ci95=tuple(rw_ci), bias_prior_std=prior, apply_odometry=bool(apply_odometry),
        score_start=float(fit_start + fit_duration) if score_start is None else score_start)


def _bias_prior(inp, robots: dict, lo: int, hi: int, W: int, chunk: float, dt: float,
                apply_odometry: bool) -> tuple[float, float]:
    """Prior standard deviations of (s, b) for the bias filters (module docstring, 4.)."""
    if not apply_odometry:
        vals = np.array([[r.speed_scale, r.gyro_bias] for r in robots.values()])
        return tuple(float(v) for v in np.sqrt(np.mean(vals ** 2, axis=0)))
    L = max(W, int(round(chunk / dt)))
    dev = []
    for n, subj in enumerate(inp.subjects):
        r = robots[subj]
        for c0 in range(lo, hi - L + 1, L):
            st = _windows(inp.truth_ok[:, n], c0, c0 + L, W)
            if st.size < 3:
                continue
            (s, _, b, _), _ = _fit_robot(_window_sums(inp.u, inp.truth, n, st, W, dt), W * dt)
            dev.append((s - r.speed_scale, b - r.gyro_bias))
    if not dev:
        return (0.0, 0.0)
    return tuple(float(v) for v in np.sqrt(np.mean(np.array(dev) ** 2, axis=0)))


def _range_noise(inp, t_lo: float, t_hi: float, lags: tuple[float, ...] = (1.0, 2.0, 3.0, 5.0,
                                                                           8.0)) -> dict:
    """Robot-robot range residuals against the true distance inside [t_lo, t_hi]: the
    variance model R(d) = std^2 + (rel d)^2 and the residuals' correlation time."""
    r = inp.ranges
    sel = (r["time"] >= t_lo) & (r["time"] <= t_hi)
    if not sel.any():
        raise ValueError(f"no robot-robot range in the fit window [{t_lo:g}, {t_hi:g}] s")
    vehicle = {subj: n for n, subj in enumerate(inp.subjects)}
    rows = []
    for row in r[sel]:
        t = float(row["time"])
        i = min(int(t / inp.settings.dt), inp.K - 1)
        w = t / inp.settings.dt - i
        a, b = vehicle[int(row["observer"])], vehicle[int(row["target"])]
        if not (inp.truth_ok[i:i + 2, a].all() and inp.truth_ok[i:i + 2, b].all()):
            continue
        pa = (1 - w) * inp.truth[i, a, :2] + w * inp.truth[i + 1, a, :2]
        pb = (1 - w) * inp.truth[i, b, :2] + w * inp.truth[i + 1, b, :2]
        d = float(np.hypot(*(pa - pb)))
        rows.append((t, a * 1000 + b, float(row["z"]) - d, d))
    if len(rows) < 3:
        raise ValueError(f"only {len(rows)} ranges with ground truth in the fit window; "
                         f"need >= 3")
    res = np.array(rows)
    e = res[:, 2]
    med = float(np.median(e))
    robust = 1.4826 * float(np.median(np.abs(e - med)))
    inl = np.abs(e - med) <= 4.0 * max(robust, 1e-6)
    ri, di, ti, pi = e[inl], res[inl, 3], res[inl, 0], res[inl, 1]
    mean = float(ri.mean())
    c2 = (ri - mean) ** 2
    # R(d) = s0^2 + (rel d)^2: least squares of the squared residuals on (1, d^2), rel^2 >= 0
    X = np.column_stack([np.ones_like(di), di ** 2])
    coef = np.linalg.lstsq(X, c2, rcond=None)[0]
    if coef[1] <= 0 or coef[0] <= 0:
        coef = np.array([c2.mean(), 0.0])
    s0, rel = math.sqrt(coef[0]), math.sqrt(coef[1])
    lo_ci, hi_ci = _chi2_ci(float(coef[0]), max(int(ri.size) - 1, 1))
    # correlation of the normalized residuals of the same (observer, target) at each lag
    z = (ri - mean) / np.sqrt(coef[0] + coef[1] * di ** 2)
    rho, used_lags = [], []
    for L in lags:
        pairs = []
        for key in np.unique(pi):
            m = pi == key
            t, zz = ti[m], z[m]
            j = np.searchsorted(t, t + L)
            ok = j < t.size
            j = np.minimum(j, t.size - 1)
            ok &= np.abs(t[j] - t - L) <= max(0.3, 0.15 * L)
            pairs += list(zip(zz[ok], zz[j[ok]]))
        if len(pairs) >= 20:
            p = np.array(pairs)
            rho.append(float(np.mean(p[:, 0] * p[:, 1])))
            used_lags.append(L)
    tau = 0.0
    if rho and rho[0] > 0:
        grid = np.geomspace(0.05, 120.0, 400)
        err = [np.sum((np.array(rho) - np.exp(-np.array(used_lags) / g)) ** 2) for g in grid]
        tau = float(grid[int(np.argmin(err))])
    return {"std": s0, "ci": (math.sqrt(lo_ci), math.sqrt(hi_ci)), "rel": rel,
            "robust": robust, "bias": mean, "n": int(ri.size), "outliers": int((~inl).sum()),
            "corr_time": tau, "corr": dict(zip((f"{L:g}" for L in used_lags), rho))}


# --------------------------------------------------------------------------- reading
def _numbers(path: str, v: Any, n: int, lo: float, hi: float) -> tuple[float, ...]:
    """A TOML list of ``n`` finite numbers in [lo, hi] (``path[i]`` names a bad entry)."""
    if not isinstance(v, list) or len(v) != n:
        raise ValueError(f"{path} must be a list of {n} numbers, got {v!r}")
    return tuple(number(f"{path}[{i}]", x, lo, hi) for i, x in enumerate(v))


#: bounds of the numbers a calibration TOML holds: [replay] keys, then a robot's model
_REPLAY_BOUNDS = {"range_std": (1e-9, 100.0), "range_rel": (0.0, 1.0),
                  "range_corr_time": (0.0, 3600.0), "start": (0.0, 1e6),
                  "duration": (1e-9, 1e6), "dt": (1e-9, 1.0), "gate_prob": (1e-9, 1 - 1e-9)}
_ROBOT_BOUNDS = {"speed_scale": (-0.5, 0.5), "turn_scale": (-0.5, 0.5),
                 "gyro_bias": (-1.0, 1.0), "crab_angle": (-0.5, 0.5)}


def load_calibration(path: str | Path) -> dict:
    """Read and check a calibration TOML; return ``{"replay": {...ReplaySettings fields},
    "bias": {"bias_std": (2,), "bias_rw": (2,)} or None, "odometry": {subject: (s, a, b)} or
    None, "calibration": {...}}``.

    Raises
    ------
    ValueError
        The file is missing, not TOML, or has an unknown table or key or a value out of
        range; the message names the file and the key (``[bias] prior_std[1]``).
    """
    from .config import read_toml

    path = Path(path)
    data = read_toml(path, "calibration")
    try:
        return _check(data)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def _check(data: dict) -> dict:
    for table, v in data.items():
        if table not in CALIBRATION_KEYS:
            raise ValueError(f"unknown table [{table}]; allowed: "
                             f"{', '.join(f'[{t}]' for t in CALIBRATION_KEYS)}")
        if not isinstance(v, dict):
            raise ValueError(f"[{table}] must be a table, got {v!r}")
        keys = CALIBRATION_KEYS[table]
        if keys is not None:
            for k in v:
                if k not in keys:
                    raise ValueError(f"unknown key {k!r} in [{table}]; allowed: {', '.join(keys)}")
    rep = dict(data.get("replay", {}))
    out_rep: dict[str, Any] = {}
    if "q_density" in rep:
        out_rep["q_density"] = _numbers("[replay] q_density", rep["q_density"], 3, 0.0, 100.0)
    for key, (lo, hi) in _REPLAY_BOUNDS.items():
        if key in rep:
            none = key == "gate_prob" and rep[key] == "none"
            out_rep[key] = None if none else number(f"[replay] {key}", rep[key], lo, hi)
    bias = None
    if "bias" in data:
        b = data["bias"]
        bias = {"bias_std": _numbers("[bias] prior_std", b.get("prior_std", [0.0, 0.0]), 2,
                                     0.0, 0.5),
                "bias_rw": _numbers("[bias] random_walk", b.get("random_walk", [0.0, 0.0]), 2,
                                    0.0, 1.0)}
    odo = None
    if "odometry" in data:
        o = data["odometry"]
        apply = o.get("apply", True)
        if not isinstance(apply, bool):
            raise ValueError(f"[odometry] apply must be true or false, got {apply!r}")
        robots = o.get("robots", {})
        if not isinstance(robots, dict):
            raise ValueError(f"[odometry] robots must be a table of robots, got {robots!r}")
        parsed = {}
        for key, r in robots.items():
            try:
                subj = int(key)
            except ValueError:
                raise ValueError(f"[odometry.robots] keys must be robot numbers, got {key!r}"
                                 ) from None
            if not isinstance(r, dict):
                raise ValueError(f"[odometry.robots.{key}] must be a table, got {r!r}")
            for k in r:
                if k not in _ROBOT_KEYS:
                    raise ValueError(f"unknown key {k!r} in [odometry.robots.{key}]; allowed: "
                                     f"{', '.join(_ROBOT_KEYS)}")
            parsed[subj] = tuple(number(f"[odometry.robots.{key}] {k}", r.get(k, 0.0), lo, hi)
                                 for k, (lo, hi) in _ROBOT_BOUNDS.items())
        odo = parsed if apply else None
    return {"replay": out_rep, "bias": bias, "odometry": odo,
            "calibration": dict(data.get("calibration", {}))}


def calibration_settings(cal: dict, **overrides) -> Any:
    """:class:`~coopnav_env.replay.driver.ReplaySettings` from a :func:`load_calibration`
    result; ``overrides`` (not None) win over the file."""
    from .replay.driver import ReplaySettings

    kw = dict(cal["replay"])
    if cal["odometry"] is not None:
        kw["odometry_correction"] = tuple(sorted((k, *v) for k, v in cal["odometry"].items()))
    if cal["bias"] is not None:
        kw["bias_std"] = cal["bias"]["bias_std"]
        kw["bias_rw"] = cal["bias"]["bias_rw"]
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return ReplaySettings(**kw)


# --------------------------------------------------------------------------- simulation
def replay_input_from_world(cfg, seed: int = 0, range_every: int = 1,
                            range_std: float | None = None):
    """A simulated recording as a :class:`~coopnav_env.replay.driver.ReplayInput` (one run of
    ``cfg``): the measured controls, the truth, and a range between the CAUV and the slot's
    FAUV at the end of every ``range_every``-th slot (true distance + N(0, range_std^2),
    default the scenario's). For testing the calibration against known parameters."""
    from .replay.driver import RANGE_ROWS, ReplayInput, ReplaySettings
    from .world import World

    w = World(cfg, seeds=[seed])
    us, truths = [], [w.pose[0].copy()]
    rows = []
    rng = np.random.default_rng(seed + 12345)
    rstd = math.sqrt(cfg.acoustic.range_var) if range_std is None else range_std
    slot = 0
    while not w.done:
        blk = w.step_slot()
        us.append(blk.u_meas[0])
        truths.extend(blk.truth[0, 1:])
        if slot % range_every == 0 and blk.T == cfg.slot_steps:
            s = int(blk.target[0]) if blk.target[0] > 0 else 1
            k = blk.k0 + blk.T
            d = float(np.hypot(*(blk.truth[0, -1, 0, :2] - blk.truth[0, -1, s, :2])))
            rows.append((k, s, d + rstd * rng.standard_normal(), k * cfg.dt, 1, s + 1))
        slot += 1
    u = np.concatenate(us)
    truth = np.array(truths)
    truth[..., 2] = wrap(truth[..., 2])
    ranges = np.array(rows, dtype=RANGE_ROWS)
    settings = ReplaySettings(dt=cfg.dt, block_steps=cfg.slot_steps)
    subjects = list(range(1, cfg.n_auvs + 1))
    return ReplayInput(dataset=f"simulated {cfg.name}", subjects=subjects, settings=settings,
                       t0=0.0, times=np.arange(u.shape[0] + 1) * cfg.dt, u=u, truth=truth,
                       truth_ok=np.ones(truth.shape[:2], bool), ranges=ranges,
                       stats={"used": len(rows)})
