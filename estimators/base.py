"""The estimator interface shared by every localization algorithm, and its driver.

An estimator holds, for each run ``b`` and vehicle ``n``, that vehicle's own
belief (a *local filter*: mean (B, N, 3), covariance (B, N, 3, 3)); between
events every local filter dead-reckons with the measured controls (eq. 2,
prediction). Algorithms differ in what they send over the modem and in what
they do with a range (``on_range``) and with GPS fixes (``on_gps``).

Hooks (the CoLo-AT pattern: every algorithm implements the same few)::

    reset(mean0, cov0)           initial belief (from a surface fix, not truth)
    begin_block(odo)             a new block of odometry
    advance(k)                   predict every local filter to sub-step k
    make_message(tx)  -> dict    the FAUV's uplink payload (its own knowledge)
    uplink_message(tx) -> dict   what the CAUV decodes of it (through its byte encoding)
    on_range(ev)                 a range and the decoded message reached the CAUV
                                 (update_range(ev, valid) in the runs where it is valid)
    on_gps(ev)                   pose fixes of surfaced vehicles
    beliefs() -> (mean, cov)     what every vehicle believes about itself

:func:`drive_block` runs one block through an estimator in event order and
returns the estimated means at every sub-step (for the metrics). It checks the
block and every event first (:mod:`estimators.validation`); the hooks called
directly trust their inputs (call :func:`~estimators.validation.check_events`
first when the events come from elsewhere).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .components import FirstOrderWindow, RangeUpdater, WindowPredictor
from .ekf import chi2_threshold, joseph_update, pose_fixes, symmetrize
from .events import GpsEvent, RangeEvent, TxEvent
from .exchange import on_tx_kernel, put_vehicle_kernel, reply_roundtrip, reply_runs_kernel
from .gps_path import by_run, compiled_fixes
from .messages import MessageLayout
from .models import OdometryBlock, as_q, f64, vehicle_rows, wrap
from .track import Track
from .validation import check_events, integer, noise_diagonal, number
from .variants import range_updater, variant_name, window_predictor

__all__ = ["Estimator", "FilterRuns", "Track", "drive_block", "POSE_COV_UPLINK", "POSE_COV_REPLY",
           "message_pose"]

#: A FAUV's pose and its covariance: what Alg1 and CI send (20 bytes).
POSE_COV_UPLINK = MessageLayout("pose_cov", (
    ("id", "id"), ("time", "time"), ("x", "pos"), ("y", "pos"), ("theta", "angle"),
    ("cov", "cov3"),
))
#: The CAUV's answer to the CCFAUV: its corrected pose at transmission time (18 bytes).
POSE_COV_REPLY = MessageLayout("pose_cov_reply", (
    ("id", "id"), ("x", "pos"), ("y", "pos"), ("theta", "angle"), ("cov", "cov3"),
))


def message_pose(msg: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The decoded uplink pose (B, 3) and covariance (B, 3, 3) of a pose/cov message."""
    pose = np.stack([msg["x"], msg["y"], msg["theta"]], -1)
    return pose, np.asarray(msg["cov"], float)


#: attributes that are neither settings nor run state: the current block and its records
_NOT_STATE = frozenset(("odo", "track", "cov_traj", "_settings"))


@dataclass(frozen=True, eq=False)
class FilterRuns:
    """What :meth:`Estimator.save_runs` returns: a frozen copy of every run's state.

    ``kind`` is the estimator class and ``name`` its variant (:mod:`estimators.variants`),
    ``N`` the team size, ``B`` the runs, ``state`` the per-run arrays (read-only copies)
    and scalars by attribute name.
    """

    kind: type
    name: str
    N: int
    B: int
    state: dict[str, Any]


def _map_arrays(v: Any, leaf: Callable[[np.ndarray], np.ndarray]) -> Any:
    """``v`` with ``leaf`` applied to every array in it, through tuples, lists, dicts and
    state holder objects (copied)."""
    if isinstance(v, np.ndarray):
        return leaf(v)
    if isinstance(v, (tuple, list)):
        return type(v)(_map_arrays(x, leaf) for x in v)
    if isinstance(v, dict):
        return {k: _map_arrays(x, leaf) for k, x in v.items()}
    if hasattr(v, "__dict__") and not isinstance(v, type):  # a state holder object
        c = copy.copy(v)
        c.__dict__.update({k: _map_arrays(x, leaf) for k, x in vars(v).items()})
        return c
    return v


def _frozen(a: np.ndarray) -> np.ndarray:
    c = a.copy()
    c.setflags(write=False)
    return c


class Estimator:
    """Base class: per-vehicle dead-reckoning EKFs with GPS updates.

    Parameters
    ----------
    n_vehicles : int
        N >= 2; vehicle 0 (``cauv``) is the CAUV.
    dt : float
        Time step of the odometry (finite, > 0).
    q : (3,) sequence or (n_vehicles, 3) array
        Control-noise variances (vx, vy, turn rate) the filters assume (finite, >= 0):
        the same for every vehicle, or vehicle v's in row v (a heterogeneous team: each
        vehicle's filter uses its own).
    range_var : float
        Range noise variance R assumed by the filters (finite, > 0).
    gate_prob : float or None
        If set, in (0, 1): reject range updates whose innovation fails a chi-square test
        at this probability (outliers, multipath). None disables gating.

    quantize : bool
        Pass messages through their byte encoding (True) or exactly.
    frame_bytes : int
        Acoustic frame size; an uplink layout larger than this is an error or,
        with ``oversize="drop"``, every message is dropped.
    window : str or WindowPredictor
        How the beliefs are carried over prediction windows: ``"first_order"`` (the EKF's,
        default) or ``"second_moment"`` (:mod:`estimators.second_order`).
    fej : bool
        First-estimates Jacobians (the architectures in ``choices`` with ``"fej"``:
        :mod:`estimators.centralized_fej`). ``first_estimates`` is the same flag under
        the name it had before.
    ranges : str or RangeUpdater
        The range update of the joint EKFs (``choices`` with ``"ranges"``): ``"linear"``
        (default) or ``"second_order"`` (:mod:`estimators.range_second_order`).

    Raises
    ------
    ValueError
        A parameter outside the ranges above, naming it (before anything is built).

    Attributes
    ----------
    name : str
        The variant's name (:mod:`estimators.variants`): the architecture's, then the
        tokens of the non-default choices (``alg2_fej_smw_sor``).
    window, ranges
        The window predictor and the range updater in use (:mod:`estimators.components`).
    """

    name = "base"
    uplink: MessageLayout | None = None
    downlink: MessageLayout | None = None
    #: a filter built for recorded data (odometry-bias states, the invariant EKF): Table I's
    #: simulation has no odometry bias, so ``coopnav reproduce table1`` shows it on request
    real_data: bool = False
    #: whether the filter needs its state at the transmit sub-step (messages, replies);
    #: filters without (prediction, the centralized EKF) skip that window split
    uses_tx_state: bool = True
    #: per-vehicle (B, N, 3, 3) covariances carried by every prediction window
    #: (P <- Phi P Phi^T + S, eq. 2): the local filters' ``cov`` and any accumulator
    window_covs: tuple[str, ...] = ("cov",)
    #: the choices of :mod:`estimators.variants` this architecture implements (every one
    #: has a window predictor; ``"fej"`` and ``"ranges"`` where it evaluates the Jacobians
    #: and makes the joint range update they change)
    choices: tuple[str, ...] = ("window",)

    def __init__(self, n_vehicles: int, dt: float, q, range_var: float, *,
                 gate_prob: float | None = None, quantize: bool = True, frame_bytes: int = 32,
                 oversize: str = "error", window: str | WindowPredictor = "first_order",
                 fej: bool = False, ranges: str | RangeUpdater = "linear",
                 first_estimates: bool | None = None) -> None:
        integer("n_vehicles", n_vehicles, 2)
        number("dt", dt, 0.0, lo_open=True)
        noise_diagonal("q", q, int(n_vehicles))  # 3 or (n_vehicles, 3): finite, >= 0
        number("range_var", range_var, 0.0, lo_open=True)
        if gate_prob is not None:
            number("gate_prob", gate_prob, 0.0, 1.0, lo_open=True, hi_open=True)
        integer("frame_bytes", frame_bytes, 1)
        if oversize not in ("error", "drop"):
            raise ValueError(f"oversize must be 'error' or 'drop', got {oversize!r}")
        self._choose(window, fej if first_estimates is None else first_estimates, ranges,
                     "fej" if first_estimates is None else "first_estimates")
        self.N = int(n_vehicles)
        self.dt = float(dt)
        self.q = as_q(q, self.N)  # 3 variances, or (N, 3): vehicle v's Q in row v
        self.range_var = float(range_var)
        self.gate = None if gate_prob is None else chi2_threshold(1, gate_prob)
        self.quantize = bool(quantize)
        self.frame_bytes = int(frame_bytes)
        self.drop_messages = False
        for layout in (self.uplink, self.downlink):
            if layout is not None and layout.size > frame_bytes:
                if oversize == "error":
                    raise ValueError(
                        f"{self.name}: message {layout.name!r} is {layout.size} bytes, more than "
                        f"frame_bytes={frame_bytes}; allowed: <= {frame_bytes} bytes, or set "
                        f"oversize='drop'")
                self.drop_messages = True
        self.mean: np.ndarray | None = None
        self.cov: np.ndarray | None = None
        #: keep the covariance at every sub-step in ``cov_traj`` (slower; figures)
        self.record_cov = False

    def _choose(self, window, fej, ranges, fej_arg: str) -> None:
        """Check and set the variant's choices (``ValueError`` naming the argument)."""
        base = type(self).name
        if not isinstance(fej, (bool, np.bool_)):
            raise ValueError(f"{fej_arg} must be True or False, got {fej!r}")
        self.window = window_predictor(window)
        self.ranges = range_updater(ranges)
        self.fej = bool(fej)
        for arg, given, default in (("fej", self.fej, False), ("ranges", self.ranges.name,
                                                                 "linear")):
            if given != default and arg not in self.choices:
                raise ValueError(f"{base} has no {arg} choice: {arg} must be {default!r} "
                                 f"(its choices: {', '.join(self.choices)})")
        self.name = variant_name(base, self.fej, self.window.name, self.ranges.name)

    # ------------------------------------------------------------------ state
    def reset(self, mean0: np.ndarray, cov0: np.ndarray) -> None:
        """Start every run from the given beliefs: mean (B, N, 3), cov (B, N, 3, 3)."""
        mean0 = np.asarray(mean0, float)
        cov0 = np.asarray(cov0, float)
        if mean0.ndim != 3 or mean0.shape[1:] != (self.N, 3):
            raise ValueError(f"mean0 must have shape (B, {self.N}, 3), got {mean0.shape}")
        if cov0.shape != mean0.shape + (3,):
            raise ValueError(f"cov0 must have shape {mean0.shape + (3,)}, got {cov0.shape}")
        self._record_settings()
        self.B = mean0.shape[0]
        self.mean = mean0.copy()
        self.cov = symmetrize(cov0.copy())
        self.k = 0
        self._lag: np.ndarray | None = None
        self.odo: OdometryBlock | None = None
        self.bytes_sent = np.zeros(self.B, np.int64)
        self.updates = np.zeros(self.B, np.int64)
        self.rejected = np.zeros(self.B, np.int64)
        self._tx: dict | None = None
        self._fix_since_tx = np.zeros((self.B, self.N), bool)
        self._b = np.arange(self.B)
        self.window.start(self)
        self._reset_extra()

    def save_runs(self) -> FilterRuns:
        """A value-type copy of every run's state (between blocks): arrays copied and
        frozen, no reference to this estimator, so later updates leave it unchanged.

        Look-ahead planners branch imagined futures from it with :meth:`load_runs` (the
        joint state too, e.g. Alg2's SEKF correlations). The settings (``q``, ``dt``,
        ...: what the constructor set) are not part of it; they belong to the estimator
        that loads it, which must be of the same class and team size.
        """
        if self.mean is None:
            raise ValueError(f"{self.name}: call reset(mean0, cov0) before save_runs()")
        state = {name: _map_arrays(v, _frozen) for name, v in vars(self).items()
                 if name not in self._settings and name not in _NOT_STATE}
        return FilterRuns(kind=type(self), name=self.name, N=self.N, B=self.B, state=state)

    def load_runs(self, src: FilterRuns | Estimator, runs: np.ndarray) -> None:
        """Become runs ``runs`` (repeats allowed, in that order) of ``src``: a
        :meth:`save_runs` value of an estimator of the same class and team size (an
        estimator is saved first). Every per-run array is copied; ``src`` is unchanged.
        """
        if isinstance(src, Estimator) and src.mean is not None:
            src = src.save_runs()
        if not isinstance(src, FilterRuns) or src.kind is not type(self) or \
                src.name != self.name or src.N != self.N:
            got = f"{src.name} ({src.kind.__name__})" if isinstance(src, FilterRuns) else \
                type(src).__name__
            raise ValueError(f"load_runs needs a reset {self.name} ({type(self).__name__}) "
                             f"with N={self.N} or its save_runs() value, got {got}")
        runs = np.asarray(runs, np.int64)
        if runs.ndim != 1 or (runs.size and not 0 <= runs.min() <= runs.max() < src.B):
            raise ValueError(f"load_runs: runs must be indices in [0, {src.B}), got {runs!r}")
        self._record_settings()
        def pick(a: np.ndarray) -> np.ndarray:  # per-run arrays at ``runs``; writable copies
            return a[runs] if a.ndim and a.shape[0] == src.B else a.copy()

        for name, v in src.state.items():
            setattr(self, name, _map_arrays(v, pick))
        self.B = len(runs)
        self._b = np.arange(self.B)
        self.odo = None

    def _record_settings(self) -> None:
        """Name what the constructor set (before any run exists: the settings, never part
        of a :meth:`save_runs` value), once."""
        if "_settings" not in vars(self):
            self._settings = frozenset(k for k, v in vars(self).items() if v is not None)

    def _reset_extra(self) -> None:
        """Subclass hook: initialise algorithm-specific state after ``reset``."""

    def beliefs(self) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's belief about itself: mean (B, N, 3), covariance (B, N, 3, 3)."""
        return self.mean, self.cov

    # ------------------------------------------------------------------ prediction
    def begin_block(self, odo: OdometryBlock) -> None:
        """Start a block of odometry (B, T, N): sub-steps 0 .. T, from sub-step 0."""
        self.check_block(odo)
        self.odo = odo
        self.k = 0
        self._lag = None
        self.track = Track(odo)
        if self.record_cov:
            self.cov_traj = np.empty((self.B, odo.T, self.N, 3, 3))

    def check_block(self, odo: OdometryBlock) -> None:
        """``ValueError`` unless ``odo`` is a finite block of this estimator's (B, N, dt)."""
        if self.mean is None:
            raise ValueError(f"{self.name}: call reset(mean0, cov0) before a block of odometry")
        if not isinstance(odo, OdometryBlock):
            raise ValueError(f"odometry must be an OdometryBlock, got {type(odo).__name__}")
        if odo.N != self.N or odo.B != self.B:
            raise ValueError(f"odometry block has (B, N) = ({odo.B}, {odo.N}), estimator "
                             f"expects ({self.B}, {self.N})")
        if not np.isfinite(odo.raw[:, -1]).all():  # the chain carries any NaN/inf to its end
            raise ValueError("odometry must be finite (a measured control is NaN or inf)")
        if abs(odo.dt - self.dt) > 1e-9 * self.dt:
            raise ValueError(f"odometry dt={odo.dt:g} differs from the estimator's "
                             f"dt={self.dt:g}")

    def advance(self, k: int, runs: np.ndarray | None = None) -> None:
        """Predict every local filter from the current sub-step to ``k`` (closed form).

        One vectorized window jump, equal to ``k - j`` EKF predictions; with
        ``record_cov`` the window is walked one step at a time to keep every
        covariance.

        ``runs`` (B,) bool: carry only these runs to ``k`` (the runs with a GPS fix
        at ``k``); the others keep their state where it is and are carried from
        there by the next full advance, in one window. Where a run's windows are
        split then depends on its own events only, never on the other runs of its
        batch (a window split changes the result at the 1e-13 level), so a run
        gives the same numbers alone and in any batch, surfacing included, whatever
        the window predictor. A subclass that extends ``_propagate`` must leave a run
        with an empty window unchanged.
        """
        j = self.k
        if self.odo is None:
            raise ValueError("advance: call begin_block(odometry) first")
        if not j <= k <= self.odo.T:  # before any kernel reads the block (no bounds checks)
            if k < j:
                raise ValueError(f"cannot advance backwards from sub-step {j} to {k}")
            integer("advance: k", k, j, self.odo.T)
        if self.record_cov:  # every step is a split point: nothing depends on the batch
            for kk in range(j, k):
                self._advance_window(kk, kk + 1)
                self.k = kk + 1
                self.cov_traj[:, kk] = self.cov
            return
        if runs is not None and runs.all():
            runs = None
        if self._lag is None:
            if runs is None:
                if k > j:
                    self._advance_window(j, k)
                    self.k = k
                return
            if k == j or not runs.any():  # nobody moves: the others simply lag behind
                if k > j:
                    self._lag = np.full(self.B, j, np.int64)
                    self.k = k
                return
        self._advance_runs(k, runs)

    def _advance_window(self, j, k, shared: tuple[int, int] | None = None) -> None:
        """Carry every run from sub-step ``j`` to ``k`` (ints, or (B,) arrays: windows of
        their own) with the window predictor, then the ``_propagate`` hook."""
        start = self.mean
        d, S = self.window.carry(self, j, k, shared)
        self._propagate(j, k, d, S, start[..., 2])
        self.window.finish(self)

    def _advance_runs(self, k: int, runs: np.ndarray | None) -> None:
        """:meth:`advance` with per-run windows: run b goes from its own sub-step
        (``self._lag[b]``, else ``self.k``) to ``k`` where ``runs[b]`` (all if None) and
        stays put otherwise (an empty window: d = 0, S = 0, state copied unchanged)."""
        B = self.B
        lag = self._lag
        if lag is None:  # every run at self.k; some (``runs``) go to k
            js = np.full(B, self.k, np.int64)
            ks = np.where(runs, k, self.k)
            shared = (self.k, k)
            new_lag = ks
        else:
            js = lag
            go = lag < k
            if runs is not None:
                go &= runs
            ks = np.where(go, k, lag)
            shared = None
            new_lag = None if runs is None or bool((ks == k).all()) else ks
        self._advance_window(js, ks, shared)
        self.k = k
        self._lag = new_lag

    def _propagate(self, j, k, d: np.ndarray, S: np.ndarray, heading: np.ndarray) -> None:
        r"""Hook after a window (d, S: its displacements and noise; ``heading`` at j).

        The per-vehicle covariances named in ``window_covs`` are already carried
        (:math:`P \leftarrow \Phi P \Phi^T + S`, :meth:`OdometryBlock.window`);
        subclasses extend (joint covariances, REKF Jacobians). ``j`` and ``k`` are
        ints, or (B,) arrays when runs have windows of their own (:meth:`advance` with
        ``runs``); a run whose window is empty (j = k, d = 0, S = 0) must be left
        unchanged.
        """

    def mark(self) -> None:
        """Record the current (posterior) means as the estimate at the current sub-step."""
        if self.k > 0:
            # runs left behind by a partial advance have no posterior here: their
            # estimate at k is the one their (later) dead-reckoning segment gives
            ok = None if self._lag is None else self._lag == self.k
            self.track.mark(self.k, self.mean, ok)
            if self.record_cov:
                self.cov_traj[:, self.k - 1] = self.cov

    # ------------------------------------------------------------------ messages
    def make_message(self, tx: TxEvent) -> dict[str, np.ndarray]:
        """Default uplink: the sender's own pose and covariance (:data:`POSE_COV_UPLINK`)."""
        m = vehicle_rows(self.mean, tx.sender)
        return {"id": tx.sender, "time": np.full(self.B, tx.time), "x": m[:, 0], "y": m[:, 1],
                "theta": wrap(m[:, 2]), "cov": vehicle_rows(self.cov, tx.sender)}

    def uplink_message(self, tx: TxEvent) -> dict[str, np.ndarray]:
        """What the CAUV decodes of the sender's uplink: :meth:`make_message` through the
        layout's byte encoding (``quantize``), or exactly."""
        return self.uplink.roundtrip(self.make_message(tx), self.quantize)

    def on_tx(self, tx: TxEvent) -> None:
        """Remember what the sender knew at transmission (for the reply and delay handling)."""
        s = np.ascontiguousarray(tx.sender, np.int64)
        mean, cov = np.empty((self.B, 3)), np.empty((self.B, 3, 3))
        on_tx_kernel(s, np.ascontiguousarray(tx.active, bool),
                      0 if self.uplink is None else self.uplink.size, self.mean, self.cov,
                      self._fix_since_tx, self.bytes_sent, mean, cov)
        self._tx = {"index": tx.index, "sender": s.copy(), "mean": mean, "cov": cov}

    def on_range(self, ev: RangeEvent) -> None:
        """A range reached the CAUV: :meth:`update_range` in the runs where it is valid, if
        any."""
        valid = np.asarray(ev.valid, bool)
        if valid.any():
            self.update_range(ev, valid)

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        """The range update in the runs ``valid`` (B,) bool, at least one (default: ignore
        ranges, prediction only)."""

    def _joint_update(self, x, P, H, y, R, valid):
        """Hook of the joint filters' range update of (x, P) in the runs ``valid`` (default:
        the Joseph-form EKF update, gated; the invariant variants replace it); returns
        ``(x, P, UpdateResult)`` as :func:`~estimators.ekf.joseph_update`."""
        return joseph_update(x, P, H, y, R, mask=valid, gate=self.gate)

    # ------------------------------------------------------------------ helpers for subclasses
    def cauv_lever(self, ev: RangeEvent) -> np.ndarray:
        """World-frame lever arm (B, 2) from the CAUV's reception instant to now."""
        frac = self.k - ev.rx_lag / self.dt
        return self.odo.displacement_since(frac, self.k, self.mean[:, 0, 2], 0)

    def reply_to_sender(self, ev: RangeEvent, mean_tx: np.ndarray, cov_tx: np.ndarray,
                        ok: np.ndarray) -> dict[str, np.ndarray]:
        """Deliver the CAUV's correction of the sender's pose *at transmission*.

        The sender replaces its state at the transmit sub-step by the corrected
        one and carries it to now with its own odometry since then (exactly what
        re-running its EKF from that instant gives). Runs where the sender had a
        GPS fix after transmitting keep their GPS-based state.

        ``mean_tx[:, 2]`` should be an unwrapped heading near the sender's own
        (e.g. its transmit-time heading plus a wrapped correction): the decoded
        reply angle is re-attached to it with a wrapped difference. With a
        ``downlink`` layout and quantization on, only the fields the layout
        carries (``x``, ``y``, ``theta``, ``cov``) pass through their byte
        encoding; fields it lacks are delivered as given (e.g. a position-only
        reply leaves the heading and covariance to the caller's values).

        Returns
        -------
        dict
            ``ok`` (B,) runs where the reply was applied, ``mean_tx`` (B, 3) and
            ``cov_tx`` (B, 3, 3) as the sender received them (after decoding),
            ``d`` (B, 2) and ``S`` (B, 3, 3): the sender's displacement and
            accumulated process noise from the transmit sub-step to now, starting
            from the received pose (what an REKF restarted there holds).
        """
        s = np.ascontiguousarray(ev.sender, np.int64)
        got = np.empty(self.B, bool)
        n = reply_runs_kernel(np.ascontiguousarray(ok, bool), s, self._fix_since_tx,
                               0 if self.downlink is None else self.downlink.size,
                               self.bytes_sent, got)
        ok = got
        mean_tx = np.array(mean_tx, float, copy=True)
        cov_tx = np.array(cov_tx, float, copy=True)
        if self.downlink is not None and self.quantize and n:
            cov_tx = reply_roundtrip(self.downlink, self.name, s, ev.time, mean_tx, cov_tx)
        # the sender only, from its transmit sub-step to now (OdometryBlock.window)
        B = self.B
        odo = self.odo
        odo.check_window(ev.tx_index, self.k)
        new_mean, d, S, (newP,) = odo.window_unchecked(
            mean_tx.reshape(B, 1, 3), ev.tx_index, self.k, self.q,
            (f64(cov_tx).reshape(B, 1, 3, 3),), odo.vehicles(s))
        put_vehicle_kernel(ok, s, new_mean[:, 0], newP[:, 0], self.mean, self.cov)
        return {"ok": ok, "mean_tx": mean_tx, "cov_tx": cov_tx, "d": d[:, 0], "S": S[:, 0]}

    # ------------------------------------------------------------------ GPS
    def gps_fixes(self, events: list[GpsEvent]) -> None:
        """Consecutive GPS events of the block, in order: for each, :meth:`advance` to its
        sub-step in the runs with a fix, :meth:`on_gps` and :meth:`mark`.

        Where the filter's fix is the default local pose fix (or says what else it
        updates: :meth:`_gps_extras`) and its windows are first-order, all the events
        go through one compiled call, with the floating-point operations of the
        per-event hooks in the same order; otherwise the hooks run event by event.
        """
        E = len(events)
        index = [ev.index for ev in events]
        mask = by_run([ev.mask for ev in events], bool) if E else None
        # (the hooks raise where the sub-steps are not in order, inside the block)
        extras = self._gps_extras(mask) if E and self._compiled_windows() and \
            self.k <= index[0] and index[-1] <= self.odo.T and \
            (E == 1 or index == sorted(index)) else None
        if extras is None:
            for ev in events:
                self.advance(ev.index, runs=ev.mask.any(axis=1))
                self.on_gps(ev)
                self.mark()
            return
        acc_name, flags_name = extras
        names = self.window_covs
        covs = [getattr(self, n).copy() for n in names]
        acc = None if acc_name is None else getattr(self, acc_name).copy()
        self.mean, self._lag = compiled_fixes(
            self.odo, self.q, events, mask, self.mean, covs, acc,
            None if flags_name is None else getattr(self, flags_name), self._fix_since_tx,
            np.full(self.B, self.k, np.int64) if self._lag is None else self._lag, self.track)
        for name, P in zip(names, covs):
            setattr(self, name, P)
        if acc_name is not None:
            setattr(self, acc_name, acc)
        self.k = index[-1]

    def _compiled_windows(self) -> bool:
        """Whether :meth:`gps_fixes` may take the compiled path: first-order windows
        carrying the local covariances ``cov`` and at most one more, no per-step record."""
        names = self.window_covs
        return not self.record_cov and type(self.window) is FirstOrderWindow \
            and names[:1] == ("cov",) and len(names) <= 2

    def _gps_extras(self, mask: np.ndarray) -> tuple[str | None, str | None] | None:
        """What :meth:`gps_fixes`' compiled call updates beside the local pose fixes of the
        events' ``mask`` (B, E, N): the names of a (B, N, 2) array the windows'
        displacements are added to and of a (B, N) bool array set where a vehicle has a
        fix (None: none), or None for the per-event hooks. Default: nothing more, for a
        filter whose :meth:`on_gps` and ``_propagate`` are this class's."""
        cls = type(self)
        if cls.on_gps is Estimator.on_gps and cls._propagate is Estimator._propagate:
            return None, None
        return None

    def on_gps(self, ev: GpsEvent) -> None:
        """Default: each surfaced vehicle's local filter takes a pose update (H = I).

        One masked Joseph update over all (run, vehicle) filters at once.
        """
        B, N = self.B, self.N
        x, P = pose_fixes(self.mean.reshape(B * N, 3), self.cov.reshape(B * N, 3, 3),
                          ev.z.reshape(B * N, 3), ev.R, ev.mask.reshape(B * N))
        self.mean = x.reshape(B, N, 3)
        self.cov = P.reshape(B, N, 3, 3)
        self._fix_since_tx |= ev.mask

    # ------------------------------------------------------------------ diagnostics
    def check_numerics(self) -> None:
        """Raise FloatingPointError if a NaN/inf or an indefinite covariance appeared."""
        mean, cov = self.beliefs()
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
            raise FloatingPointError(f"{self.name}: non-finite estimate")
        w = np.linalg.eigvalsh(symmetrize(cov))
        if np.any(w < -1e-9 * np.maximum(1.0, np.abs(w).max())):
            raise FloatingPointError(f"{self.name}: covariance not positive semi-definite "
                                     f"(min eigenvalue {w.min():.3g})")


def drive_block(est: Estimator, odo: OdometryBlock, events,
                lazy: bool = False, trusted: bool = False) -> np.ndarray | Track:
    """Run one block through ``est`` in event order.

    Returns the estimated means at sub-steps 1 .. T, shape (B, T, N, 3), with
    the posterior recorded at an event's sub-step; with ``lazy=True`` the
    :class:`Track` instead (nothing materialized: the fast path of the
    Monte Carlo runner and the environments).

    Every event is checked first (:func:`estimators.validation.check_events`:
    sub-steps inside the block and in order, senders, ranges, noise): an event
    that cannot be true raises ``ValueError`` naming its field before the
    estimator's state changes. ``trusted=True`` skips these per-event checks, for
    events that a simulator built for this very block and batch (the environments
    pass the events of :meth:`coopnav_env.world.World.step_slot`, valid by
    construction); the block itself is still checked.
    """
    if not isinstance(events, (list, tuple)):
        events = list(events)
    if not trusted:
        est.check_block(odo)  # a bad block is named before the events' checks
        check_events(events, est.B, est.N, odo.T, est.dt)
    est.begin_block(odo)  # checks the block
    tx_state, uplink = est.uses_tx_state, est.uplink
    send = uplink is not None and not est.drop_messages
    pending: dict[str, np.ndarray] | None = None
    fixes: list[GpsEvent] = []  # GPS events in a row: handed over together
    for ev in events:
        cls = type(ev)
        if cls is GpsEvent:
            fixes.append(ev)
            continue
        if fixes:
            # only the runs with a fix split their window there (batch independence)
            est.gps_fixes(fixes)
            fixes = []
        if cls is TxEvent:
            if tx_state:
                est.advance(ev.index)
                est.on_tx(ev)
                pending = est.uplink_message(ev) if send and ev.active.any() else None
        elif cls is RangeEvent:
            est.advance(ev.index)
            # nothing usable arrived when no message went out (silence, dropped or
            # oversize messages); the mark is made either way, so that what a run
            # records never depends on the other runs of its batch
            if pending is not None or uplink is None:
                with_message = object.__new__(RangeEvent)  # a copy, cheaper than replace()
                with_message.__dict__.update(vars(ev), message=pending)
                est.on_range(with_message)
            est.mark()
        else:
            raise TypeError(f"unknown event type {type(ev).__name__}")
    if fixes:
        est.gps_fixes(fixes)
    est.advance(odo.T)
    return est.track if lazy else est.track.array

