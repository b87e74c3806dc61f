r"""Replay a recorded MRCLAM dataset through any estimator, with ranges only.

The replay feeds the estimators exactly what the simulator feeds them
(:class:`~estimators.models.OdometryBlock` + :class:`~estimators.events.TxEvent` /
:class:`~estimators.events.RangeEvent`, one run: B = 1, through
:func:`estimators.drive_block`); only the metrics see the Vicon ground truth.

Team and architecture
---------------------
The chosen robot (``cauv``) is vehicle 0, the CAUV of the paper (Section III);
the other robots, in ascending subject order, are the FAUVs 1 .. N-1.

Ranges
------
A measurement by robot *i* of robot *j* (camera range; the bearing is dropped)
is a measurement of the distance between *i* and *j*. In the CAUV-centric
architecture every observation is a range between the CAUV and one FAUV,
which arrives together with that FAUV's message (its pose and covariance),
so:

* CAUV measures FAUV *j* (``direction="cauv"``): the CAUV ranged *j*; *j*'s
  message is built from *j*'s state at that instant.
* FAUV *j* measures the CAUV (``direction="fauv"``): with synchronised clocks a
  one-way travel time is the same distance whichever end measures it; *j*
  sends the range with its message.
* ``direction="both"`` (default) uses both kinds (they are the same physical
  quantity measured by two independent cameras).
* FAUV-FAUV ranges are dropped: no algorithm of the paper observes a pair
  that does not involve the CAUV. They are counted in the statistics.

Every usable range becomes a ``TxEvent`` (the FAUV transmits; the estimator
builds the message from what that FAUV knows) followed by a ``RangeEvent`` at
the same sub-step with ``tx_lag = rx_lag = 0`` (camera ranges are
instantaneous; no propagation delay to undo). Ranges snap to the nearest
time step. ``slot`` thins the ranges to a TDMA pattern: time is cut into slots
of ``slot`` seconds and each slot keeps one range, the first one in the slot
(``schedule="first"``), or the first one with the slot's owner when the slots
are assigned to the FAUVs in turn (``schedule="round_robin"``; a slot whose
owner was not ranged stays silent). Outliers are left to the estimators'
chi-square gate (``gate_prob``).

Odometry
--------
The commanded (v, w) at ~67 Hz are a zero-order hold signal (each command
holds until the next one; Dataset 6's Vicon tracks confirm the robots keep
moving through the up to ~1 s gaps between commands). Before a robot's first
command and after its last one its control is zero. The hold signal is
averaged exactly over each step of the fixed grid ``dt`` (bin average of the
piecewise-constant signal) and becomes the unicycle control of eq. 8:
``vx = v``, ``vy = 0``, ``turn = w``.

Noise model (the filters' Q and R)
----------------------------------
Q is given as white-noise spectral densities ``q_density`` (per second) and
divided by ``dt`` to give the per-step variances of eq. 2, so the filters'
uncertainty does not depend on the grid. The defaults were set once, for
every estimator alike, from the residuals between the commanded odometry and
the Vicon motion of Dataset 6 over 2-30 s windows (speed: 4-5e-4 m^2/s plus a
~-0.0035 m/s bias -> 9e-4 m^2/s; turn rate: 1.0-1.5e-3 rad^2/s -> 1.6e-3;
lateral slip of the non-holonomic robot: 1e-4 m^2/s). No estimator's error was
used to choose them. R defaults to (0.17 m)^2, the sample standard deviation
of the ~3,900 robot-robot ranges of Dataset 6 against the ground truth
(robust standard deviation 0.10 m; 0.4 % of them exceed 0.5 m and are left
to the gate).

Timeline and scoring
--------------------
The replay starts ``start`` seconds after the first common ground-truth
timestamp (every robot has Vicon data), with every belief at its
ground-truth pose and a small covariance (``init_pos_std``,
``init_heading_std``: the usual start of a cooperative-localization replay). It ends after
``duration`` seconds, by default at the last common ground-truth time (Robot
1's Vicon track ends ~772 s into Dataset 6), so every robot is scored over the
same window. Ground truth is linearly interpolated at the estimate times
(every grid step; headings unwrapped); it counts as available where both
neighbouring Vicon samples are at most ``max_truth_gap`` apart, and only
available steps are scored. The eq. 7 error of a robot is its mean Euclidean
x-y error over its scored steps (step 0 included). The NEES is the pose NEES
(3 dof) averaged over the block ends (every ``block_steps`` steps) where the
truth is available; ``nees_pos`` is the 2-dof position NEES.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimators import available, drive_block, estimator_class, family, make_estimator
from estimators.bias_augmented import DEFAULT_BIAS_RW, DEFAULT_BIAS_STD, BiasAugmented
from estimators.events import RangeEvent, TxEvent
from estimators.models import OdometryBlock, wrap
from estimators.validation import integer, number, one_of

from ..metrics import pose_nees
from .mrclam import MrclamDataset

__all__ = ["ReplaySettings", "ReplayInput", "EstimatorScore", "ReplayResult", "prepare",
           "replay", "replay_dataset", "result_key", "default_estimators", "effective_samples",
           "RANGE_ROWS",
           "DIRECTIONS",
           "SCHEDULES"]

DIRECTIONS = ("both", "cauv", "fauv")
SCHEDULES = ("first", "round_robin")
#: JSON key of an estimator (the replay JSON calls prediction-only "dead_reckoning")
_KEYS = {"prediction": "dead_reckoning"}


def default_estimators() -> list[str]:
    """What a replay runs by default: every registered estimator that is not a variant of
    another (the consistency variants are asked for by name)."""
    return [n for n in available() if family(n) == n]


def result_key(name: str) -> str:
    """JSON key of estimator ``name`` (``prediction`` -> ``dead_reckoning``)."""
    return _KEYS.get(name, name)


#: the numbers of :class:`ReplaySettings` in [0, hi]: (field, hi, whether 0 is allowed);
#: ``slot`` and ``duration`` may also be None
_BOUNDS = (("dt", 1.0, False), ("range_std", 100.0, False), ("range_rel", 1.0, True),
           ("range_corr_time", 3600.0, True), ("slot", 3600.0, False), ("start", 1e6, True),
           ("duration", 1e6, False), ("init_pos_std", 100.0, True),
           ("init_heading_std", math.pi, True), ("max_truth_gap", 60.0, False))


@dataclass(frozen=True)
class ReplaySettings:
    """How a recording is turned into estimator input, and the filters' noise model.

    Parameters
    ----------
    dt : float
        Time step of the odometry grid [s], (0, 1].
    block_steps : int
        Steps per block handed to :func:`estimators.drive_block` (NEES is evaluated
        at block ends).
    q_density : (3,) floats
        White-noise spectral densities of (vx, vy, turn rate) [m^2/s, m^2/s, rad^2/s];
        the per-step Q of eq. 2 is ``q_density / dt``.
    range_std : float
        Standard deviation of the range noise the filters assume [m] (R = range_std^2).
    range_rel : float
        Range noise growing with the distance: a range z gets
        R = range_std^2 + (range_rel z)^2 (0: constant R).
    range_corr_time : float
        Correlation time [s] of the range errors of one observer-target pair (0:
        independent): a range taken Delta s after the previous one of its pair gets R
        times coth(Delta / (2 range_corr_time)) (:mod:`coopnav_env.calibration`).
    gate_prob : float or None
        Chi-square gate probability for range innovations (None: no gate).
    slot : float or None
        TDMA thinning: at most one range per ``slot`` seconds (None: every range).
    schedule : "first" or "round_robin"
        Which range a slot keeps (see the module docstring).
    direction : "both", "cauv" or "fauv"
        Which CAUV-FAUV ranges are used (who measured whom).
    start, duration : float
        Replay window: from ``start`` s after the first common ground-truth time,
        for ``duration`` s (None: to the last common ground-truth time).
    init_pos_std, init_heading_std : float
        Initial belief standard deviations [m], [rad] around the ground-truth pose.
    max_truth_gap : float
        Longest gap between Vicon samples across which the truth is interpolated [s].
    quantize : bool
        Pass messages through their byte encoding (as the simulator does).
    frame_bytes : int
        Acoustic frame size given to the estimators.
    odometry_correction : tuple of (subject, speed_scale, turn_scale, gyro_bias, crab_angle)
        A calibrated odometry model per robot (:mod:`coopnav_env.calibration`): the
        commanded velocity of robot ``subject`` is rotated by ``crab_angle`` and divided by
        ``1 + speed_scale``, its turn rate becomes ``(w - gyro_bias) / (1 + turn_scale)``,
        for every estimator (robots not listed are left as recorded).
    bias_std, bias_rw : (2,) floats
        The bias-augmented filters' prior standard deviations and random-walk densities
        of (speed scale error, gyro bias) (:mod:`estimators.bias_augmented`); other
        estimators ignore them.
    """

    dt: float = 0.1
    block_steps: int = 50
    q_density: tuple[float, float, float] = (9e-4, 1e-4, 1.6e-3)
    range_std: float = 0.17
    range_rel: float = 0.0
    range_corr_time: float = 0.0
    gate_prob: float | None = 0.99
    slot: float | None = None
    schedule: str = "first"
    direction: str = "both"
    start: float = 0.0
    duration: float | None = None
    init_pos_std: float = 0.01
    init_heading_std: float = 0.01
    max_truth_gap: float = 0.5
    quantize: bool = True
    frame_bytes: int = 32
    odometry_correction: tuple[tuple[int, float, float, float, float], ...] = ()
    bias_std: tuple[float, float] = DEFAULT_BIAS_STD
    bias_rw: tuple[float, float] = DEFAULT_BIAS_RW

    def __post_init__(self) -> None:
        for name, hi, zero_ok in _BOUNDS:
            v = getattr(self, name)
            if v is not None or name not in ("slot", "duration"):
                number(name, v, 0.0, hi, lo_open=not zero_ok)
        integer("block_steps", self.block_steps, 1)
        q = tuple(self.q_density)
        if len(q) != 3:
            raise ValueError(f"q_density must be 3 numbers (vx, vy, turn), got {self.q_density!r}")
        for name, v in zip(("vx", "vy", "turn"), q, strict=True):
            number(f"q_density[{name}]", v, 0.0, 100.0)
        object.__setattr__(self, "q_density", tuple(float(v) for v in q))
        if self.gate_prob is not None and not (
                isinstance(self.gate_prob, (int, float)) and 0.0 < self.gate_prob < 1.0):
            raise ValueError(f"gate_prob must be in (0, 1) or None, got {self.gate_prob!r}")
        if self.slot is not None and self.slot < self.dt:
            raise ValueError(f"slot must be >= dt={self.dt:g} s, got {self.slot!r}")
        one_of("schedule", self.schedule, SCHEDULES, quote=False)
        one_of("direction", self.direction, DIRECTIONS, quote=False)
        rows = []
        for i, row in enumerate(self.odometry_correction):
            if len(row) != 5:
                raise ValueError(f"odometry_correction[{i}] must be (subject, speed_scale, "
                                 f"turn_scale, gyro_bias, crab_angle), got {row!r}")
            rows.append((integer(f"odometry_correction[{i}] subject", row[0], 0),
                         number(f"odometry_correction[{i}] speed_scale", row[1], -0.5, 0.5),
                         number(f"odometry_correction[{i}] turn_scale", row[2], -0.5, 0.5),
                         number(f"odometry_correction[{i}] gyro_bias", row[3], -1.0, 1.0),
                         number(f"odometry_correction[{i}] crab_angle", row[4], -0.5, 0.5)))
        object.__setattr__(self, "odometry_correction", tuple(rows))
        for name, hi in (("bias_std", 0.5), ("bias_rw", 1.0)):
            v = tuple(getattr(self, name))
            if len(v) != 2:
                raise ValueError(f"{name} must be 2 numbers (speed scale, gyro bias), got {v!r}")
            object.__setattr__(self, name, tuple(number(f"{name}[{i}]", x, 0.0, hi)
                                                 for i, x in enumerate(v)))

    @property
    def q(self) -> tuple[float, float, float]:
        """Per-step control-noise variances of eq. 2 (q_density / dt)."""
        return tuple(v / self.dt for v in self.q_density)

    @property
    def range_var(self) -> float:
        return self.range_std ** 2

    def to_dict(self) -> dict:
        return {"dt": self.dt, "block_steps": int(self.block_steps),
                "q_density": list(self.q_density), "q_per_step": list(self.q),
                "range_std": self.range_std, "range_rel": self.range_rel,
                "range_corr_time": self.range_corr_time, "gate_prob": self.gate_prob,
                "slot": self.slot,
                "schedule": self.schedule, "direction": self.direction, "start": self.start,
                "duration": self.duration, "init_pos_std": self.init_pos_std,
                "init_heading_std": self.init_heading_std,
                "max_truth_gap": self.max_truth_gap, "quantize": self.quantize,
                "frame_bytes": self.frame_bytes,
                "odometry_correction": [list(r) for r in self.odometry_correction],
                "bias_std": list(self.bias_std), "bias_rw": list(self.bias_rw)}


# --------------------------------------------------------------------------
# recordings -> grid
# --------------------------------------------------------------------------
def _hold_average(odo: np.ndarray, t_rel: np.ndarray, times: np.ndarray, dt: float) -> np.ndarray:
    """Bin averages over [t_k, t_k + dt) of the zero-order-hold commands (v, w).

    ``odo`` (n, 3) holds rows (time, v, w); ``t_rel`` (n,) are those times on the
    clock of ``times`` (K,), the bin starts. Each command holds until the next
    one; the control is zero before the first command and after the last one.
    The integral of a held signal is piecewise linear, so interpolating its
    running sum is exact. Returns (K, 2).
    """
    t = t_rel
    if t.size == 0:
        return np.zeros((times.size, 2))
    dur = np.diff(t)
    out = np.empty((times.size, 2))
    for c in range(2):
        cum = np.concatenate([[0.0], np.cumsum(odo[:-1, 1 + c] * dur)])
        F = lambda x, cum=cum: np.interp(x, t, cum, left=0.0, right=cum[-1])
        out[:, c] = (F(times + dt) - F(times)) / dt
    return out


def _truth_on_grid(gt: np.ndarray, t_rel: np.ndarray, times: np.ndarray,
                   max_gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Interpolated truth (K+1, 3) and availability (K+1,) at ``times``."""
    theta = np.unwrap(gt[:, 3])
    pose = np.stack([np.interp(times, t_rel, gt[:, 1]), np.interp(times, t_rel, gt[:, 2]),
                     wrap(np.interp(times, t_rel, theta))], -1)
    i = np.searchsorted(t_rel, times, side="left")
    exact = (i < t_rel.size) & (t_rel[np.minimum(i, t_rel.size - 1)] == times)
    inside = (times >= t_rel[0]) & (times <= t_rel[-1])
    lo = np.clip(i - 1, 0, t_rel.size - 1)
    hi = np.clip(i, 0, t_rel.size - 1)
    gap = t_rel[hi] - t_rel[lo]
    ok = inside & (exact | (gap <= max_gap))
    return pose, ok


@dataclass
class ReplayInput:
    """A recording cut into estimator input for one choice of CAUV (never seen: truth).

    ``subjects[n]`` is the robot playing vehicle n (0 = CAUV). ``u`` (K, N, 3)
    are the controls, ``times`` (K+1,) the grid [s after the replay start],
    ``truth``/``truth_ok`` (K+1, N, 3)/(K+1, N) for the metrics only;
    ``ranges`` the usable ranges (structured: step, sender, z, time, observer,
    target) in processing order; ``stats`` counts what was used and dropped.
    """

    dataset: str
    subjects: list[int]
    settings: ReplaySettings
    t0: float  # absolute time of the grid start [s]
    times: np.ndarray
    u: np.ndarray
    truth: np.ndarray
    truth_ok: np.ndarray
    ranges: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def N(self) -> int:
        return len(self.subjects)

    @property
    def K(self) -> int:
        return self.u.shape[0]

    def initial_belief(self) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth pose at the start, small covariance: (1, N, 3), (1, N, 3, 3)."""
        s = self.settings
        std = np.array([s.init_pos_std, s.init_pos_std, s.init_heading_std])
        mean0 = self.truth[0][None].copy()
        cov0 = np.broadcast_to(np.diag(std ** 2), (1, self.N, 3, 3)).copy()
        return mean0, cov0

    def range_variances(self) -> np.ndarray:
        """The variance R the filters get with each used range (settings ``range_std``,
        ``range_rel``, ``range_corr_time``): (n,) in the order of ``ranges``."""
        s = self.settings
        z = self.ranges["z"]
        R = s.range_var + (s.range_rel * z) ** 2
        if s.range_corr_time > 0 and z.size:
            last: dict[tuple[int, int], float] = {}
            for i, r in enumerate(self.ranges):
                key = (int(r["observer"]), int(r["target"]))
                t = float(r["time"])
                if key in last:
                    x = max(t - last[key], 1e-3) / (2.0 * s.range_corr_time)
                    R[i] *= 1.0 / math.tanh(x)
                last[key] = t
        return R

    def blocks(self) -> list[tuple[int, OdometryBlock, list]]:
        """(k0, odometry block, events) of every block, in time order."""
        s = self.settings
        T = int(s.block_steps)
        out = []
        steps = self.ranges["step"]
        r_vars = self.range_variances()
        for k0 in range(0, self.K, T):
            Tb = min(T, self.K - k0)
            odo = OdometryBlock(self.u[None, k0:k0 + Tb], s.dt, s.q)
            lo, hi = np.searchsorted(steps, [k0 + 1, k0 + Tb + 1], side="left")
            events: list = []
            for r, r_var in zip(self.ranges[lo:hi], r_vars[lo:hi]):
                idx = int(r["step"] - k0)
                snd = np.array([int(r["sender"])])
                tm = float(self.times[r["step"]])
                events.append(TxEvent(index=idx, time=tm, sender=snd, active=np.ones(1, bool)))
                events.append(RangeEvent(index=idx, time=tm, receiver=0, sender=snd.copy(),
                                         valid=np.ones(1, bool), z=np.array([float(r["z"])]),
                                         r_var=float(r_var), rx_lag=np.zeros(1), tx_lag=0.0,
                                         tx_index=idx))
            out.append((k0, odo, events))
        return out


#: the rows of :attr:`ReplayInput.ranges`
RANGE_ROWS = np.dtype([("step", np.int64), ("sender", np.int64), ("z", float), ("time", float),
                        ("observer", np.int64), ("target", np.int64)])


def _select_ranges(ds: MrclamDataset, subjects: list[int], s: ReplaySettings, t0: float,
                   K: int) -> tuple[np.ndarray, dict]:
    cauv = subjects[0]
    vehicle = {subj: n for n, subj in enumerate(subjects)}
    rr = ds.robot_ranges()
    t = rr["time"] - t0
    end = K * s.dt
    inwin = (t > 0) & (t <= end + 0.5 * s.dt)
    by_cauv = rr["observer"] == cauv
    of_cauv = rr["target"] == cauv
    stats = {"robot_ranges_in_window": int(inwin.sum()),
             "cauv_measured_fauv": int((inwin & by_cauv).sum()),
             "fauv_measured_cauv": int((inwin & of_cauv).sum()),
             "fauv_fauv_dropped": int((inwin & ~by_cauv & ~of_cauv).sum())}
    use = by_cauv | of_cauv
    if s.direction == "cauv":
        use = by_cauv
    elif s.direction == "fauv":
        use = of_cauv
    sel = np.flatnonzero(inwin & use)
    a = np.empty(sel.size, RANGE_ROWS)
    a["time"] = t[sel]
    a["step"] = np.clip(np.rint(t[sel] / s.dt).astype(np.int64), 1, K)
    fauv = np.where(by_cauv[sel], rr["target"][sel], rr["observer"][sel])
    a["sender"] = [vehicle[int(f)] for f in fauv]
    a["z"] = rr["range"][sel]
    a["observer"] = rr["observer"][sel]
    a["target"] = rr["target"][sel]
    stats["direction_selected"] = int(a.size)
    if s.slot is not None and a.size:
        slot_id = np.floor(a["time"] / s.slot).astype(np.int64)
        if s.schedule == "round_robin":
            owner = 1 + slot_id % (len(subjects) - 1)
            a, slot_id = a[a["sender"] == owner], slot_id[a["sender"] == owner]
        _, first = np.unique(slot_id, return_index=True)
        a = a[np.sort(first)]
    order = np.lexsort((a["time"], a["step"]))
    a = a[order]
    stats["used"] = int(a.size)
    stats["used_per_fauv"] = {str(subjects[n]): int(np.sum(a["sender"] == n))
                              for n in range(1, len(subjects))}
    return a, stats


def _no_time_message(ds: MrclamDataset, s: ReplaySettings, t_first: float,
                     t_last: float) -> str:
    """Why nothing is left to replay, naming the robot and its ground-truth file."""
    from .mrclam import ROBOT_FILES

    spans = {r: rec.truth_span for r, rec in ds.robots.items()}

    def gt(r: int) -> Path:
        return Path(ds.path) / ROBOT_FILES["groundtruth"].format(n=r)

    for r, (a, b) in sorted(spans.items()):
        if b - a <= 0:
            return (f"{gt(r)}: robot {r}'s ground truth covers {b - a:.1f} s (it starts and "
                    f"ends at t = {a:.3f} s); a replay needs ground truth over time")
    late = max(spans, key=lambda r: spans[r][0])   # sets the first common time
    early = min(spans, key=lambda r: spans[r][1])  # sets the last common time
    if t_last <= t_first:
        return (f"no common ground truth: robot {early}'s ({gt(early)}) ends at t = "
                f"{spans[early][1]:.3f} s, before robot {late}'s ({gt(late)}) starts at t = "
                f"{spans[late][0]:.3f} s")
    return (f"start={s.start:g} s (duration={s.duration}) leaves no time to replay: the "
            f"common ground truth runs {t_last - t_first:.1f} s, from robot {late}'s start "
            f"({gt(late)}) to robot {early}'s end ({gt(early)}); choose start < "
            f"{t_last - t_first:.1f} s")


def prepare(ds: MrclamDataset, cauv: int, settings: ReplaySettings | None = None) -> ReplayInput:
    """Cut dataset ``ds`` into estimator input with robot ``cauv`` as the CAUV.

    Raises
    ------
    ValueError
        If ``cauv`` is not a replayable robot of ``ds`` or the window is empty.
    """
    s = settings if settings is not None else ReplaySettings()
    extra = f" (skipped: {', '.join(map(str, ds.skipped))})" if ds.skipped else ""
    try:
        cauv = integer("cauv", cauv, 0)
        if cauv not in ds.robots:
            raise ValueError
    except ValueError:
        raise ValueError(f"cauv must be one of the robots {ds.subjects}{extra}, got {cauv!r}"
                         ) from None
    subjects = [cauv] + [r for r in ds.subjects if r != cauv]
    t_first, t_last = ds.first_common_time, ds.last_common_time
    t0 = t_first + s.start
    t_end = t_last if s.duration is None else t0 + s.duration
    K = int(math.floor((t_end - t0) / s.dt + 1e-9))
    if K < 1:
        raise ValueError(_no_time_message(ds, s, t_first, t_last))
    times = np.arange(K + 1) * s.dt
    N = len(subjects)
    correction = {int(r[0]): r[1:] for r in s.odometry_correction}
    u = np.zeros((K, N, 3))
    truth = np.empty((K + 1, N, 3))
    ok = np.empty((K + 1, N), bool)
    for n, subj in enumerate(subjects):
        rec = ds.robots[subj]
        vw = _hold_average(rec.odometry, rec.odometry[:, 0] - t0, times[:-1], s.dt)
        u[:, n, 0] = vw[:, 0]
        u[:, n, 2] = vw[:, 1]
        if subj in correction:  # the calibrated odometry model, inverted
            sc, ts, gb, crab = correction[subj]
            v = u[:, n, 0] / (1.0 + sc)
            u[:, n, 0] = v * math.cos(crab)
            u[:, n, 1] = v * math.sin(crab)
            u[:, n, 2] = (u[:, n, 2] - gb) / (1.0 + ts)
        truth[:, n], ok[:, n] = _truth_on_grid(rec.groundtruth, rec.groundtruth[:, 0] - t0,
                                               times, s.max_truth_gap)
    if not ok[0].all():
        missing = [subjects[n] for n in np.flatnonzero(~ok[0])]
        raise ValueError(f"start={s.start:g} s: no ground truth at the start for robot(s) "
                         f"{missing} (the start pose comes from the ground truth); choose "
                         f"another start")
    ranges, stats = _select_ranges(ds, subjects, s, t0, K)
    stats["unknown_barcodes"] = {str(k): v for k, v in ds.unknown_barcodes.items()}
    return ReplayInput(dataset=ds.name, subjects=subjects, settings=s, t0=t0, times=times, u=u,
                       truth=truth, truth_ok=ok, ranges=ranges, stats=stats)


# --------------------------------------------------------------------------
# running and scoring
# --------------------------------------------------------------------------
@dataclass
class EstimatorScore:
    """One estimator on one replay: per-vehicle eq. 7 error and NEES (vehicle order)."""

    name: str
    mean_error: np.ndarray  # (N,) m
    nees: np.ndarray  # (N,) pose NEES, mean over block ends
    nees_pos: np.ndarray  # (N,) position NEES
    scored_seconds: np.ndarray  # (N,)
    traj: np.ndarray  # (K+1, N, 3)
    ranges_fed: int
    bytes_sent: int
    updates: int | None
    rejected: int | None
    nees_series: np.ndarray | None = None  # (M, N) pose NEES at the block ends (NaN: no truth)

    @property
    def key(self) -> str:
        return result_key(self.name)

    @property
    def nees_samples(self) -> np.ndarray:
        """(N,) effective number of independent block-end NEES samples of each robot."""
        return np.array([effective_samples(self.nees_series[:, n])
                         for n in range(self.nees_series.shape[1])])

    @property
    def nees_bounds(self) -> np.ndarray:
        """(N, 2) 95 % chi-square bounds of each robot's average pose NEES (3 dof) for its
        effective number of samples."""
        from ..metrics import nees_bounds

        return np.array([nees_bounds(3, max(m, 1.0)) for m in self.nees_samples])

    @property
    def nees_verdict(self) -> list[str]:
        """Each robot's verdict, as ``coopnav consistency``: consistent, overconfident or
        conservative."""
        from ..commands.consistency import verdict

        return [verdict(float(v), *b) if np.isfinite(v) else "no truth"
                for v, b in zip(self.nees, self.nees_bounds)]


@dataclass
class ReplayResult:
    """The scores of several estimators on one replay (one CAUV)."""

    input: ReplayInput
    scores: dict[str, EstimatorScore]

    @property
    def cauv(self) -> int:
        return self.input.subjects[0]

    def to_json(self) -> dict:
        """``{estimator key: {"mean_error_m": CAUV eq. 7 error, ...}}`` (see the CLI schema)."""
        subj = self.input.subjects
        out = {}
        for sc in self.scores.values():
            bounds, verdicts, eff = sc.nees_bounds, sc.nees_verdict, sc.nees_samples
            per = {str(subj[n]): {"mean_error_m": float(sc.mean_error[n]),
                                  "nees": float(sc.nees[n]), "nees_pos": float(sc.nees_pos[n]),
                                  "nees_bounds_95": bounds[n].tolist(),
                                  "nees_verdict": verdicts[n],
                                  "nees_samples_effective": float(eff[n]),
                                  "scored_s": float(sc.scored_seconds[n])}
                   for n in range(len(subj))}
            entry = {"mean_error_m": float(sc.mean_error[0]), "nees": float(sc.nees[0]),
                     "nees_pos": float(sc.nees_pos[0]), "nees_bounds_95": bounds[0].tolist(),
                     "nees_verdict": verdicts[0],
                     "fauv_mean_error_m": float(np.mean(sc.mean_error[1:])),
                     "per_robot": per, "ranges_fed": sc.ranges_fed,
                     "bytes_sent": sc.bytes_sent}
            if sc.updates is not None:
                entry["updates"] = sc.updates
            if sc.rejected is not None:
                entry["rejected"] = sc.rejected
            out[sc.key] = entry
        return out


def _bias_kwargs(name: str, s: ReplaySettings) -> dict:
    """The bias model of the settings, for the estimators that estimate odometry biases."""
    if issubclass(estimator_class(name), BiasAugmented):
        return {"bias_std": s.bias_std, "bias_rw": s.bias_rw}
    return {}


def effective_samples(x: np.ndarray) -> float:
    r"""Effective number of independent samples of a correlated sequence (NaN dropped):
    :math:`n / (1 + 2 \sum_{k \ge 1} \rho_k)`, the sum of the sample autocorrelations
    stopped at the first pair :math:`\rho_k + \rho_{k+1} \le 0` (Geyer's initial positive
    sequence). 1 for a constant or one-sample sequence."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = x.size
    if n < 3 or np.var(x) == 0:
        return float(max(n, 1))
    d = x - x.mean()
    ac = np.correlate(d, d, mode="full")[n - 1:] / (np.arange(n, 0, -1) * np.var(x))
    tau = 1.0
    for k in range(1, n - 1, 2):
        pair = ac[k] + ac[k + 1]
        if pair <= 0:
            break
        tau += 2.0 * pair
    return float(min(n, max(1.0, n / tau)))


def _counter(est, name: str) -> int | None:
    v = getattr(est, name, None)
    return None if v is None else int(np.sum(v))


def replay(inp: ReplayInput, estimators: Sequence[str] | dict[str, Callable] | None = None, *,
           progress=None, check_numerics: bool = True) -> ReplayResult:
    """Run every estimator over the replay and score it against the ground truth.

    Parameters
    ----------
    inp : from :func:`prepare`
    estimators : registry names (default: :func:`default_estimators`), or
        ``{name: factory(n_vehicles, dt, q, range_var, gate_prob, quantize, frame_bytes)
        -> Estimator}``
    progress : object with ``update(n)`` (e.g. :func:`coopnav_env.runner.progress_bar`)
    check_numerics : raise if an estimate turns NaN/inf or a covariance indefinite
    """
    s = inp.settings
    if estimators is None:
        estimators = default_estimators()
    if isinstance(estimators, dict):
        factories = dict(estimators)
    else:
        names = list(estimators)
        if not names:
            raise ValueError("estimators must name at least one estimator")
        for n in names:
            estimator_class(n)  # a ValueError naming the registered ones
        factories = {n: (lambda n=n, **kw: make_estimator(n, **_bias_kwargs(n, s), **kw))
                     for n in names}
    kw = dict(n_vehicles=inp.N, dt=s.dt, q=s.q, range_var=s.range_var, gate_prob=s.gate_prob,
              quantize=s.quantize, frame_bytes=s.frame_bytes)
    blocks = inp.blocks()
    mean0, cov0 = inp.initial_belief()
    ok = inp.truth_ok
    ends = np.array([k0 + odo.T for k0, odo, _ in blocks])
    scores = {}
    for name, factory in factories.items():
        est = factory(**kw)
        est.reset(mean0, cov0)
        traj = np.empty((inp.K + 1, inp.N, 3))
        traj[0] = mean0[0]
        nees = np.full((len(blocks), inp.N), np.nan)
        nees_p = np.full((len(blocks), inp.N), np.nan)
        fed = 0
        for i, (k0, odo, events) in enumerate(blocks):
            tr = drive_block(est, odo, events)
            traj[k0 + 1:k0 + 1 + odo.T] = tr[0]
            fed += sum(isinstance(e, RangeEvent) for e in events)
            mean, cov = est.beliefs()
            k = ends[i]
            nees[i] = pose_nees(inp.truth[k], mean[0], cov[0])
            nees_p[i] = pose_nees(inp.truth[k], mean[0], cov[0], position_only=True)
            if check_numerics:
                est.check_numerics()
            if progress is not None:
                progress.update(1)
        d = traj[..., :2] - inp.truth[..., :2]
        err = np.sqrt(np.sum(d * d, axis=-1))
        cnt = ok.sum(axis=0)
        mean_err = np.where(ok, err, 0.0).sum(axis=0) / np.maximum(cnt, 1)
        mean_err = np.where(cnt > 0, mean_err, np.nan)
        ok_end = ok[ends]
        with np.errstate(invalid="ignore"):
            n_mean = np.where(ok_end, nees, 0.0).sum(0) / ok_end.sum(0)
            np_mean = np.where(ok_end, nees_p, 0.0).sum(0) / ok_end.sum(0)
        scores[name] = EstimatorScore(
            name=name, mean_error=mean_err, nees=n_mean, nees_pos=np_mean,
            scored_seconds=cnt * s.dt, traj=traj, ranges_fed=fed,
            bytes_sent=int(np.sum(est.bytes_sent)), updates=_counter(est, "updates"),
            rejected=_counter(est, "rejected"), nees_series=np.where(ok_end, nees, np.nan))
    return ReplayResult(input=inp, scores=scores)


def replay_dataset(ds: MrclamDataset, cauvs: Sequence[int], estimators=None,
                   settings: ReplaySettings | None = None,
                   progress: bool = False) -> tuple[dict, dict[int, ReplayResult]]:
    """Replay ``ds`` once per CAUV in ``cauvs``.

    Returns the CLI's JSON document ``{"dataset": name, "robots": {"<cauv>":
    {"dead_reckoning": {"mean_error_m": ...}, "alg2": {...}, ...}}, "cauv_info":
    {...}, "settings": {...}, "warnings": [...]}`` and the full results by CAUV.
    """
    from ..runner import progress_bar

    s = settings if settings is not None else ReplaySettings()
    inputs = [prepare(ds, c, s) for c in cauvs]
    names = estimators
    if names is None:
        names = default_estimators()
    n_est = len(names)
    total = sum(-(-inp.K // s.block_steps) for inp in inputs) * n_est
    bar = progress_bar(total, f"replay {ds.name}", progress)
    robots, info, results = {}, {}, {}
    try:
        for inp in inputs:
            res = replay(inp, names, progress=bar)
            results[inp.subjects[0]] = res
            robots[str(inp.subjects[0])] = res.to_json()
            info[str(inp.subjects[0])] = {"fauvs": inp.subjects[1:], "ranges": inp.stats,
                                          "replay_seconds": inp.K * s.dt,
                                          "start_time": inp.t0}
    finally:
        bar.close()
    doc = {"dataset": ds.name, "robots": robots, "cauv_info": info,
           "estimators": {result_key(n): n for n in names}, "settings": s.to_dict(),
           "skipped_robots": list(ds.skipped), "warnings": list(ds.warnings)}
    return doc, results
