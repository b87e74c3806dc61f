"""Scenario configuration: frozen, validated dataclasses, named presets, TOML.

Every field is checked when the dataclass is built; a bad value raises
``ValueError`` naming the field (dotted path) and the allowed values, e.g.::

    >>> AcousticConfig(packet_loss=1.5)
    Traceback (most recent call last):
    ...
    ValueError: acoustic.packet_loss must be in [0, 1), got 1.5

Units are SI throughout (metres, seconds, radians). The paper's noise figures
and the interpretation coopnav chose for them are documented on
:class:`OdometryNoise` and in the README (section "Parameter interpretation").

Presets
-------
``paper_table1``          Table I: 4 AUVs, 300 s, one shared control sequence,
                          random initial poses, observation time 5 s, no GPS.
``paper_table1_literal``  The same with the literal reading of Q (see below).
``paper_fig2``            Fig. 2: CAUV survey at 1 m/s, 3 FAUVs on circles at
                          0.2 m/s, 320 s.
``paper_fig7``            Fig. 7: as Fig. 2 but 700 s and FAUV1 always surfaced.
``paper_fig8``            Fig. 8: as Fig. 7 but a random FAUV surfaces every 100 s.
``default``               A realistic default (propagation delay, GPS surfacing
                          and diving times); the PettingZoo env starts from it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from estimators.validation import integer, number, one_of

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

__all__ = [
    "OdometryNoise",
    "AcousticConfig",
    "GpsConfig",
    "InitialConfig",
    "MissionConfig",
    "ScenarioConfig",
    "PRESETS",
    "preset",
    "load_toml",
    "read_toml",
    "nest",
]

DEG = math.pi / 180.0

#: ``acoustic.delivery`` models
DELIVERY_MODELS = ("none", "logistic")


# --------------------------------------------------------------------------
# validation helpers: a field declares its check once, __post_init__ runs them
# --------------------------------------------------------------------------
def _check(path: str, value: Any, lo: float, hi: float, lo_open=False, hi_open=False,
           allow_inf=False) -> None:
    v = number(path, value, allow_inf=True)
    if math.isinf(v) and not allow_inf:
        raise ValueError(f"{path} must be finite, got {value!r}")
    bad = (v < lo) or (lo_open and v == lo) or (v > hi) or (hi_open and v == hi)
    if bad:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        his = "inf" if math.isinf(hi) else f"{hi:g}"
        raise ValueError(f"{path} must be in {lb}{lo:g}, {his}{rb}, got {value!r}")


def _num(default: float, lo: float, hi: float, **bounds: bool) -> Any:
    """A number field in [lo, hi] (``lo_open``, ``hi_open``, ``allow_inf`` as :func:`_check`)."""
    return field(default=default, metadata={"check": lambda p, v: _check(p, v, lo, hi, **bounds)})


def _int(default: int, lo: int, hi: int) -> Any:
    """An integer field in [lo, hi]."""
    return field(default=default, metadata={"check": lambda p, v: integer(p, v, lo, hi)})


def _one_of(default: str, allowed: tuple[str, ...]) -> Any:
    """A string field with one of ``allowed``."""
    return field(default=default, metadata={"check": lambda p, v: one_of(p, v, allowed)})


def _flag(default: bool) -> Any:
    """A boolean field (``true`` or ``false`` in TOML; 0 and 1 are refused)."""
    def check(path: str, value: Any) -> None:
        if not isinstance(value, bool):
            raise ValueError(f"{path} must be true or false, got {value!r}")
    return field(default=default, metadata={"check": check})


def _check_fields(obj: Any, section: str) -> None:
    """Run the check every field of ``obj`` declares, naming it ``section.field``."""
    for f in fields(obj):
        if "check" in f.metadata:
            f.metadata["check"](f"{section}{f.name}", getattr(obj, f.name))


# --------------------------------------------------------------------------
# sub-configs
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class OdometryNoise:
    """Dead-reckoning sensor: measured control = true control + N(0, Q) (+ bias).

    ``var_vx``, ``var_vy`` are in (m/s)^2 and ``var_turn`` in (rad/s)^2: the
    continuous-valued control u = (vx, vy, turn rate) of eq. 8 is corrupted at
    every time step by independent zero-mean Gaussian noise with these
    variances, and the filters use the same Q (eq. 2).

    The paper states Q = diag(0.02, 0.02, 0.35) "with the turn rate in
    degrees". ``paper_table1`` reads the 0.35 as the standard deviation, in
    degrees, of the turn made in one 0.1 s time step (sigma = 3.5 deg/s); the
    default here and ``paper_table1_literal`` read it as a variance in
    (deg/s)^2. See the README section "Parameter interpretation".
    ``gyro_bias`` (rad/s) is a constant bias added to every vehicle's measured
    turn rate, and ``gyro_bias_std`` draws an extra per-run, per-vehicle bias;
    the standard filters do not model either. ``speed_scale`` is a scale-factor
    error of the speed sensor: the measured body velocity is ``(1 + speed_scale)``
    times the true one (before the noise), and ``speed_scale_std`` draws an extra
    per-run, per-vehicle scale error (stream ``"bias"``, after the gyro biases).
    Both are off by default (0: the measured controls are bit-identical to a
    sensor without them); the bias-augmented filters (:mod:`estimators.bias_augmented`)
    estimate the speed scale and the gyro bias as states.
    """

    var_vx: float = _num(0.02, 0.0, 100.0)
    var_vy: float = _num(0.02, 0.0, 100.0)
    var_turn: float = _num(0.35 * DEG**2, 0.0, 100.0)
    gyro_bias: float = _num(0.0, -1.0, 1.0)
    gyro_bias_std: float = _num(0.0, 0.0, 1.0)
    speed_scale: float = _num(0.0, -0.5, 0.5)
    speed_scale_std: float = _num(0.0, 0.0, 0.2)

    def __post_init__(self) -> None:
        _check_fields(self, "odometry.")

    @property
    def q(self) -> tuple[float, float, float]:
        return (self.var_vx, self.var_vy, self.var_turn)


@dataclass(frozen=True)
class AcousticConfig:
    """Acoustic modem channel: TDMA ranging and messages.

    One slot of ``observation_time`` (on :class:`ScenarioConfig`) hosts one
    exchange: the scheduled FAUV transmits its message ``guard_time`` seconds
    before the slot ends; the CAUV receives it after the one-way travel time
    tau = distance / ``sound_speed`` and processes it at the slot end. A reply
    later than ``guard_time`` is lost ("late"). ``sound_speed = inf`` with
    ``guard_time = 0`` gives the paper's instantaneous exchange.

    Measured range = sound_speed * tau + N(0, ``range_var``) (+ an outlier:
    with probability ``outlier_prob`` the range is too long by U(0,
    ``outlier_max``)). With probability ``packet_loss`` the exchange fails,
    and beyond ``max_range`` it always does. Messages are encoded into bytes
    (``quantize=True``) and must fit ``frame_bytes`` (32: the WHOI Micro-Modem
    FSK frame); ``oversize`` says what happens otherwise.

    Range-dependent delivery (``delivery``):

    ``none``      the loss probability is ``packet_loss`` at every distance up
                  to the hard cut ``max_range`` (the paper);
    ``logistic``  P(delivered | d) = (1 - packet_loss) / (1 + exp((d - range50)
                  / range_width)): ``range50`` (m) is the distance at which half
                  of the packets that survive ``packet_loss`` arrive,
                  ``range_width`` (m) how fast delivery falls off around it;
                  ``max_range`` stays a hard cut. The world draws the loss
                  against the *true* distance travelled by the signal;
                  :meth:`delivery_probability` gives the same curve for any
                  distance (e.g. an *estimated* one, in observations and
                  policies).

    Where the parameters come from. The 32-byte frame is one packet of the WHOI
    Micro-Modem's robust 80 bit/s FH-FSK mode, the mode used for AUV navigation
    and command messages; the modem transmits in bands from 3 to 30 kHz and
    networks up to 16 units in a polled cycle (Freitag et al., "The WHOI
    Micro-Modem: an acoustic communications and navigation system for multiple
    platforms", OCEANS 2005; acomms.whoi.edu lists its 80-5400 bit/s packet
    types). Its usable range depends on the band, the source level, the water
    depth, the sound-speed profile and the sea state far more than on the
    modem, so ``range50`` and ``range_width`` are site parameters, not constants
    of the modem (see also Singh et al., "Underwater acoustic navigation with the
    WHOI Micro-Modem", OCEANS 2006, for its use in vehicle navigation). Packet
    success decays with range as the signal-to-noise ratio falls rather than at
    a sharp cut, which is what the logistic models; coopnav does not fit the
    curve to published data (per-range success rates were not available to
    check), so set ``range50`` and ``range_width`` from trials at the site. An
    *assumed* example for a shallow-water team at 25 kHz is ``range50=2000,
    range_width=300`` (99 % of the packets that survive ``packet_loss`` at 600 m,
    50 % at 2 km, 1 % at 3.4 km). The default ``range50 = inf`` keeps
    ``packet_loss`` alone.
    """

    range_var: float = _num(0.5, 0.0, 1e4, lo_open=True)
    sound_speed: float = _num(1500.0, 0.0, math.inf, lo_open=True, allow_inf=True)
    guard_time: float = _num(1.0, 0.0, 600.0)
    schedule: str = _one_of("round_robin", ("round_robin", "external"))
    packet_loss: float = _num(0.0, 0.0, 1.0, hi_open=True)
    max_range: float = _num(math.inf, 0.0, math.inf, lo_open=True, allow_inf=True)
    outlier_prob: float = _num(0.0, 0.0, 1.0)
    outlier_max: float = _num(0.0, 0.0, 1e5)
    frame_bytes: int = _int(32, 8, 4096)
    oversize: str = _one_of("error", ("error", "drop"))
    quantize: bool = _flag(True)
    delivery: str = _one_of("none", DELIVERY_MODELS)
    range50: float = _num(math.inf, 0.0, math.inf, lo_open=True, allow_inf=True)
    range_width: float = _num(100.0, 0.0, 1e6, lo_open=True)

    def __post_init__(self) -> None:
        _check_fields(self, "acoustic.")
        if self.outlier_prob > 0 and self.outlier_max == 0:
            raise ValueError(f"acoustic.outlier_prob={self.outlier_prob:g} needs "
                             "acoustic.outlier_max > 0 (outliers are too long by U(0, "
                             "outlier_max) m; with outlier_max = 0 there would be none)")
        if not math.isinf(self.sound_speed) and self.guard_time == 0.0:
            raise ValueError("acoustic.guard_time must be in (0, observation_time) when "
                             "acoustic.sound_speed is finite (every reply would be late), got 0")

    def delivery_probability(self, distance: Any) -> np.ndarray:
        """Probability that an exchange over ``distance`` (m, any shape) is delivered.

        Includes ``packet_loss``, the ``delivery`` model and the hard cut
        ``max_range`` (late replies, which depend on the slot timing, are not
        included). ``delivery="none"``: ``1 - packet_loss`` up to ``max_range``.
        """
        d = np.asarray(distance, dtype=float)
        if self.delivery == "logistic" and not math.isinf(self.range50):
            with np.errstate(over="ignore"):
                p = np.asarray((1.0 - self.packet_loss) /
                               (1.0 + np.exp((d - self.range50) / self.range_width)))
        else:
            p = np.full(d.shape, 1.0 - self.packet_loss)
        # (nothing is beyond an infinite max_range: the where is a copy then)
        return p if math.isinf(self.max_range) else np.where(d > self.max_range, 0.0, p)


@dataclass(frozen=True)
class GpsConfig:
    """GPS at the surface and the surfacing schedule.

    A vehicle commanded to the surface ascends for :attr:`ascent_time` seconds,
    waits ``acquisition_time`` seconds at the surface for the receiver to
    acquire (time to first fix), then receives a pose fix (position and
    heading) every ``period`` seconds with noise ``pos_std`` (m, per axis) and
    ``heading_std`` (rad), until it is commanded down; diving takes
    :attr:`descent_time` seconds. The acquisition clock runs only while the
    vehicle is at the surface without interruption (it carries over from slot
    to slot, and restarts after every dive).

    Ascent and descent times: either given directly (``surface_time``,
    ``dive_time``; ``vertical_speed = 0``, the default) or from the operating
    ``depth`` (m) and the ``vertical_speed`` (m/s) as ``depth /
    vertical_speed`` both ways (then ``surface_time`` and ``dive_time`` must be
    0). Figures: a torpedo-shaped survey AUV (REMUS 100, Iver2 class) changes
    depth by pitching, at a vertical speed of its forward speed times the sine
    of its pitch: 1.5 m/s at 20-40 degrees gives 0.5-1 m/s, ~50-100 s from 50 m
    (a derivation, not a vehicle specification: coopnav could not check a
    published climb rate). A GPS receiver's time to first fix depends on what it
    kept while submerged: with valid ephemeris (a hot start; ephemeris is valid
    for ~2-4 h) ~8-10 s, with the almanac only (warm start) ~35-38 s, from
    nothing (cold start) 45 s to minutes (receiver manuals, e.g. Maretron GPS100:
    8 / 38 / 45+ s; Haicom HI-203E: 10 / 35 / 50 s). ``acquisition_time = 10``
    is a realistic hot start after a dive of an hour or two, 35 a warm start,
    0 (the default) the paper's instantaneous fix. ``schedule``:

    ``none``          nobody surfaces (Table I),
    ``always``        the vehicles in ``vehicles`` stay surfaced (Fig. 7),
    ``random_every``  every ``interval`` s one FAUV drawn at random surfaces:
                      held up for the ascent, the acquisition and one slot,
                      then dives (Fig. 8; :class:`coopnav_env.schedules.EventSchedule`),
    ``external``      a policy decides (the PettingZoo env).
    """

    period: float = _num(1.0, 0.0, 3600.0, lo_open=True)
    pos_std: float = _num(1.0, 0.0, 1e3, lo_open=True)
    heading_std: float = _num(2.0 * DEG, 0.0, math.pi, lo_open=True)
    surface_time: float = _num(0.0, 0.0, 3600.0)
    dive_time: float = _num(0.0, 0.0, 3600.0)
    schedule: str = _one_of("none", ("none", "always", "random_every", "external"))
    vehicles: tuple[int, ...] = (1,)
    interval: float = _num(100.0, 0.0, 1e6, lo_open=True)
    depth: float = _num(0.0, 0.0, 1.2e4)
    vertical_speed: float = _num(0.0, 0.0, 10.0)
    acquisition_time: float = _num(0.0, 0.0, 3600.0)

    def __post_init__(self) -> None:
        _check_fields(self, "gps.")
        if isinstance(self.vehicles, list):
            object.__setattr__(self, "vehicles", tuple(self.vehicles))
        if not isinstance(self.vehicles, tuple) or not all(
                isinstance(v, int) and not isinstance(v, bool) for v in self.vehicles):
            raise ValueError(f"gps.vehicles must be a tuple of vehicle indices, got "
                             f"{self.vehicles!r}")
        if self.vertical_speed > 0:
            if self.surface_time != 0 or self.dive_time != 0:
                raise ValueError(
                    "gps.surface_time and gps.dive_time must be 0 when gps.vertical_speed > 0 "
                    "(the ascent and descent times are then gps.depth / gps.vertical_speed), "
                    f"got surface_time={self.surface_time!r}, dive_time={self.dive_time!r}")
            if self.ascent_time > 3600.0:
                raise ValueError(f"gps.depth / gps.vertical_speed must be at most 3600 s, got "
                                 f"{self.depth!r} / {self.vertical_speed!r}")

    @property
    def ascent_time(self) -> float:
        """Seconds from depth to the surface: ``depth / vertical_speed`` when
        ``vertical_speed > 0``, else ``surface_time``."""
        return self.depth / self.vertical_speed if self.vertical_speed > 0 else \
            float(self.surface_time)

    @property
    def descent_time(self) -> float:
        """Seconds from the surface back to depth: ``depth / vertical_speed`` when
        ``vertical_speed > 0``, else ``dive_time``."""
        return self.depth / self.vertical_speed if self.vertical_speed > 0 else \
            float(self.dive_time)


@dataclass(frozen=True)
class InitialConfig:
    """Initial truth and the estimators' initial belief.

    True initial positions are uniform in a square of half-width ``area`` (m)
    around the mission's nominal start, headings uniform in [-pi, pi) when
    ``random_heading`` (else the mission's nominal heading). Estimators start
    from the true pose plus N(0, diag(belief_pos_std^2, belief_pos_std^2,
    belief_heading_std^2)), with that covariance (the vehicles start from a
    surface fix); zero means a known start, as in the paper.
    """

    area: float = _num(50.0, 0.0, 1e5)
    random_heading: bool = _flag(True)
    belief_pos_std: float = _num(0.0, 0.0, 1e3)
    belief_heading_std: float = _num(0.0, 0.0, math.pi)

    def __post_init__(self) -> None:
        _check_fields(self, "initial.")


MISSION_KINDS = ("shared_survey", "fig2", "survey", "circles", "waypoints", "lanes",
                 "stations")


@dataclass(frozen=True)
class MissionConfig:
    """Which controls the vehicles follow (see :mod:`coopnav_env.missions`).

    ``shared_survey``  every vehicle follows the CAUV survey controls (Table I),
    ``fig2``           CAUV survey at ``speed``; FAUVs circle at
                       ``circle_speed`` with radius ``circle_radius`` (Fig. 2),
    ``survey``         every vehicle runs its own survey (random phase),
    ``circles``        every vehicle circles,
    ``waypoints``      every vehicle steers through ``waypoints`` (relative to
                       its start) with a pure-pursuit heading controller,
    ``lanes``          every vehicle runs its own lawnmower survey in its own
                       lane: lanes ``spacing`` m apart in y, the CAUV in the
                       middle lane at ``speed``, the FAUVs at ``fauv_speed``;
                       the team spreads over (N - 1) ``spacing`` m,
    ``stations``       the CAUV runs a straight transect (heading 0) at
                       ``speed``; each FAUV circles (``circle_speed``,
                       ``circle_radius``) at a station of its own, stations
                       ``spacing`` m apart along the transect and alternately
                       ``spacing`` m left and right of it, so the CAUV-FAUV
                       distances change strongly over the mission.
    The survey is a lawnmower: legs of ``leg_length`` m joined by 180-degree
    turns at ``turn_rate`` rad/s, alternating left and right. Every kind except
    ``waypoints`` is open loop (controls are a function of time only), in each
    vehicle's body frame: the layouts of ``lanes`` and ``stations`` hold with
    ``initial.random_heading = false`` and an ``initial.area`` small against
    ``spacing`` (a random initial heading rotates each vehicle's pattern).
    """

    kind: str = _one_of("fig2", MISSION_KINDS)
    speed: float = _num(1.0, 0.0, 20.0, lo_open=True)
    leg_length: float = _num(80.0, 0.0, 1e5, lo_open=True)
    turn_rate: float = _num(0.1, 0.0, 10.0, lo_open=True)
    circle_speed: float = _num(0.2, 0.0, 20.0, lo_open=True)
    circle_radius: float = _num(10.0, 0.0, 1e5, lo_open=True)
    waypoints: tuple[tuple[float, float], ...] = ((50.0, 0.0), (50.0, 50.0), (0.0, 50.0),
                                                  (0.0, 0.0))
    spacing: float = _num(100.0, 0.0, 1e5, lo_open=True)
    fauv_speed: float = _num(1.0, 0.0, 20.0, lo_open=True)

    def __post_init__(self) -> None:
        _check_fields(self, "mission.")
        wps = self.waypoints
        if isinstance(wps, list):
            wps = tuple(tuple(w) for w in wps)
            object.__setattr__(self, "waypoints", wps)
        if (not isinstance(wps, tuple) or len(wps) == 0
                or not all(isinstance(w, tuple) and len(w) == 2 for w in wps)):
            raise ValueError(f"mission.waypoints must be a non-empty list of (x, y) pairs, "
                             f"got {self.waypoints!r}")
        for i, w in enumerate(wps):
            for j, c in enumerate(w):
                _check(f"mission.waypoints[{i}][{j}]", c, -1e6, 1e6)


# --------------------------------------------------------------------------
# the scenario
# --------------------------------------------------------------------------
def _multiple(path: str, x: float, step: float, of: str, what: str = "a multiple",
              tail: str = "") -> None:
    """``ValueError`` unless ``x`` is a whole multiple of ``step`` (named ``of``)."""
    if abs(x / step - round(x / step)) >= 1e-6:
        raise ValueError(f"{path} must be {what} of {of}={step:g}{tail}, got {x!r}")


@dataclass(frozen=True)
class ScenarioConfig:
    """A complete, validated description of one simulated experiment.

    Vehicle 0 is the CAUV (it runs the cooperative filter and never surfaces
    in the paper's experiments); vehicles 1 .. n_auvs-1 are the FAUVs.

    ``vehicle_odometry`` makes the team heterogeneous: empty (the default),
    every vehicle's dead-reckoning sensor is ``odometry``; otherwise exactly
    ``n_auvs`` :class:`OdometryNoise` entries (a list of tables in TOML, each
    over the :class:`OdometryNoise` defaults), entry v for vehicle v, both for
    the truth's noise (Q and gyro bias) and for the Q that vehicle's filter
    assumes (:attr:`q_per_vehicle`; ``odometry`` is
    then unused).

    ``current`` (m/s, east and north) is a uniform ocean current that carries
    every vehicle (the truth) but that the dead reckoning does not measure (a
    vehicle's speed through the water is what its odometry reports); with
    ``current_std`` > 0 each run draws its own current from N(``current``,
    ``current_std``^2 I) (stream ``"current"``). The estimators do not know
    it: it is a model error, like the gyro bias.

    ``duration`` and ``observation_time`` (the acoustic slot) are multiples
    of ``dt``; the slot must also be longer than ``acoustic.guard_time`` (1 s
    by default: the FAUV transmits that long before the slot ends), so a slot
    of 1 s or less needs a shorter guard time (> 0 with a finite sound speed).
    """

    n_auvs: int = _int(4, 2, 64)
    dt: float = _num(0.1, 0.0, 10.0, lo_open=True)
    duration: float = _num(300.0, 0.0, 1e6, lo_open=True)
    observation_time: float = _num(5.0, 0.0, 3600.0, lo_open=True)
    mission: MissionConfig = field(default_factory=MissionConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    acoustic: AcousticConfig = field(default_factory=AcousticConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    name: str = "custom"
    vehicle_odometry: tuple[OdometryNoise, ...] = ()
    current: tuple[float, float] = (0.0, 0.0)
    current_std: float = _num(0.0, 0.0, 10.0)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {self.name!r}")
        _check_fields(self, "")
        _multiple("duration", self.duration, self.dt, "dt", "a positive multiple")
        _multiple("observation_time", self.observation_time, self.dt, "dt", "a positive multiple")
        for sub, cls in (("mission", MissionConfig), ("initial", InitialConfig),
                         ("odometry", OdometryNoise), ("acoustic", AcousticConfig),
                         ("gps", GpsConfig)):
            if not isinstance(getattr(self, sub), cls):
                raise ValueError(f"{sub} must be a {cls.__name__}, got "
                                 f"{type(getattr(self, sub)).__name__}")
        g = self.acoustic.guard_time
        _multiple("acoustic.guard_time", g, self.dt, "dt",
                  tail=f" in [0, observation_time={self.observation_time:g})")
        if g >= self.observation_time:
            raise ValueError(
                f"observation_time={self.observation_time:g} must be greater than "
                f"acoustic.guard_time={g:g} (the FAUV transmits guard_time s before its slot "
                f"ends); lower acoustic.guard_time too (a multiple of dt={self.dt:g}, > 0 with a "
                f"finite sound_speed; 0 only with acoustic.sound_speed = inf)")
        for v in self.gps.vehicles:
            if not 0 <= v < self.n_auvs:
                raise ValueError(f"gps.vehicles entries must be in [0, {self.n_auvs - 1}] "
                                 f"(n_auvs={self.n_auvs}), got {v!r}")
        _multiple("gps.period", self.gps.period, self.dt, "dt")
        if self.gps.schedule == "random_every":
            _multiple("gps.interval", self.gps.interval, self.observation_time,
                      "observation_time")
        vo = self.vehicle_odometry
        if isinstance(vo, list):
            vo = tuple(OdometryNoise(**v) if isinstance(v, dict) else v for v in vo)
            object.__setattr__(self, "vehicle_odometry", vo)
        if not isinstance(vo, tuple) or not all(isinstance(v, OdometryNoise) for v in vo):
            raise ValueError("vehicle_odometry must be empty or a list of n_auvs OdometryNoise "
                             f"entries (tables in TOML), got {self.vehicle_odometry!r}")
        if vo and len(vo) != self.n_auvs:
            raise ValueError(f"vehicle_odometry must be empty or have exactly n_auvs="
                             f"{self.n_auvs} entries, got {len(vo)}")
        cur = self.current
        if isinstance(cur, list):
            cur = tuple(cur)
            object.__setattr__(self, "current", cur)
        if not isinstance(cur, tuple) or len(cur) != 2:
            raise ValueError(f"current must be an (east, north) pair in m/s, got {cur!r}")
        for i, c in enumerate(cur):
            _check(f"current[{i}]", c, -10.0, 10.0)

    # derived quantities ---------------------------------------------------
    @property
    def n_steps(self) -> int:
        """Number of dt steps in the mission."""
        return int(round(self.duration / self.dt))

    @property
    def slot_steps(self) -> int:
        """Number of dt steps in one acoustic slot."""
        return int(round(self.observation_time / self.dt))

    @property
    def n_slots(self) -> int:
        """Number of slots (the last one may be shorter and then has no exchange)."""
        return -(-self.n_steps // self.slot_steps)

    @property
    def guard_steps(self) -> int:
        return int(round(self.acoustic.guard_time / self.dt))

    @property
    def odometry_per_vehicle(self) -> tuple[OdometryNoise, ...]:
        """Each vehicle's dead-reckoning sensor (``vehicle_odometry``, or ``odometry``
        for every vehicle when it is empty)."""
        return self.vehicle_odometry if self.vehicle_odometry else (self.odometry,) * self.n_auvs

    @property
    def q_per_vehicle(self) -> np.ndarray:
        """Control-noise variances (vx, vy, turn rate) of every vehicle, (n_auvs, 3)."""
        return np.array([o.q for o in self.odometry_per_vehicle], dtype=float)

    @property
    def has_current(self) -> bool:
        """Whether the truth drifts with an ocean current (``current`` or ``current_std``)."""
        return self.current_std > 0 or self.current[0] != 0 or self.current[1] != 0

    def with_(self, **changes: Any) -> ScenarioConfig:
        """A copy with fields replaced; nested fields as ``acoustic__packet_loss=0.1``."""
        return _apply(self, nest(changes, "__"), "")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        return _jsonable(d)

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: ScenarioConfig | None = None) -> ScenarioConfig:
        """Build from a (possibly partial) dict over ``base``, else the preset its ``preset``
        key names, else ``default`` (as :func:`load_toml`): ``from_dict({})`` is
        ``preset("default")``, not the dataclass defaults; :meth:`to_dict` round-trips."""
        if not isinstance(data, dict):
            raise ValueError(f"config must be a table, got {data!r}")
        name, data = data.get("preset"), {k: v for k, v in data.items() if k != "preset"}
        if base is not None and name is not None:
            raise ValueError(f"give either base or a 'preset' key, not both (preset={name!r})")
        return _apply(base if base is not None else preset(name or "default"), data, "")


def _jsonable(x: Any) -> Any:
    x = x.item() if isinstance(x, np.generic) else x  # numpy scalars pass the validators
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def _coerce(value: Any) -> Any:
    if isinstance(value, str) and value in ("inf", "+inf"):
        return math.inf
    return value


def _apply(obj: Any, data: dict[str, Any], prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"{prefix.rstrip('.') or 'config'} must be a table, got {data!r}")
    names = {f.name: f for f in fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in names:
            raise ValueError(f"unknown config field '{prefix}{key}'; allowed: "
                             f"{', '.join(sorted(names))}")
        cur = getattr(obj, key)
        if dataclasses.is_dataclass(cur) and isinstance(value, type(cur)):
            changes[key] = value  # a whole sub-config (``with_(mission=MissionConfig(..))``)
        elif dataclasses.is_dataclass(cur):
            changes[key] = _apply(cur, value, f"{prefix}{key}.")
        else:
            value = _coerce(value)
            if key == "vehicle_odometry" and isinstance(value, (list, tuple)):
                value = tuple(_odometry_entry(v, f"{prefix}{key}[{i}]")
                              for i, v in enumerate(value))
            elif isinstance(cur, tuple) and isinstance(value, list):
                value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
            changes[key] = value
    return replace(obj, **changes)


def _odometry_entry(value: Any, path: str) -> Any:
    """One ``vehicle_odometry`` entry from a table (errors name ``vehicle_odometry[i]``)."""
    if not isinstance(value, dict):
        return value
    try:
        return _apply(OdometryNoise(), value, f"{path}.")
    except ValueError as e:
        msg = str(e)
        raise ValueError(msg.replace("odometry.", f"{path}.", 1)
                         if msg.startswith("odometry.") else msg) from None


def nest(flat: dict[str, Any], sep: str = ".") -> dict[str, Any]:
    """Nested tables from keys that join their path with ``sep``: ``{"acoustic.packet_loss":
    0.1}`` -> ``{"acoustic": {"packet_loss": 0.1}}`` (sweep files use ``.``, keyword
    arguments ``__``)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *parents, last = key.split(sep)
        d = out
        for p in parents:
            d = d.setdefault(p, {})
        d[last] = value
    return out


# --------------------------------------------------------------------------
# presets
# --------------------------------------------------------------------------
#: The paper's time step.
PAPER_DT = 0.1


def _paper_odometry(literal: bool) -> OdometryNoise:
    """Q = diag(0.02, 0.02, 0.35), "the turn rate in degrees" (Section IV).

    ``literal``: variances in (m/s)^2, (m/s)^2 and (deg/s)^2 (sigma_w = 0.59 deg/s).
    Otherwise (``paper_table1``): velocity variances 0.02 (m/s)^2 as printed, and
    0.35 deg read as the standard deviation of the turn per time step (the paper
    calls v_theta "the turn rate of the vehicle at each time step"), i.e.
    sigma_w = 0.35 deg / 0.1 s = 3.5 deg/s. Measured: this reading gives 8.2 m
    prediction-only error at the Table I setting, the literal one 1.5 m
    (README, "Parameter interpretation").
    """
    if literal:
        return OdometryNoise(var_vx=0.02, var_vy=0.02, var_turn=0.35 * DEG**2)
    return OdometryNoise(var_vx=0.02, var_vy=0.02, var_turn=(0.35 * DEG / PAPER_DT) ** 2)


def _paper_acoustic() -> AcousticConfig:
    # The paper's exchange is instantaneous; coopnav keeps the physics (1500 m/s,
    # a 1 s guard) and the estimators compensate the delay exactly (lever arms).
    return AcousticConfig(range_var=0.5, sound_speed=1500.0, guard_time=1.0)


def _build_presets() -> dict[str, ScenarioConfig]:
    p: dict[str, ScenarioConfig] = {}
    p["default"] = ScenarioConfig(
        name="default", duration=600.0,
        mission=MissionConfig(kind="fig2"),
        gps=GpsConfig(schedule="external", surface_time=10.0, dive_time=10.0),
    )
    p["paper_table1"] = ScenarioConfig(
        name="paper_table1", n_auvs=4, duration=300.0, observation_time=5.0,
        mission=MissionConfig(kind="shared_survey"),
        initial=InitialConfig(area=50.0, random_heading=True),
        odometry=_paper_odometry(literal=False), acoustic=_paper_acoustic(),
        gps=GpsConfig(schedule="none"),
    )
    p["paper_table1_literal"] = replace(p["paper_table1"], name="paper_table1_literal",
                                        odometry=_paper_odometry(literal=True))
    p["paper_fig2"] = ScenarioConfig(
        name="paper_fig2", n_auvs=4, duration=320.0, observation_time=5.0,
        mission=MissionConfig(kind="fig2"),
        initial=InitialConfig(area=5.0, random_heading=False),
        odometry=_paper_odometry(literal=False), acoustic=_paper_acoustic(),
        gps=GpsConfig(schedule="none"),
    )
    p["paper_fig7"] = replace(p["paper_fig2"], name="paper_fig7", duration=700.0,
                              gps=GpsConfig(schedule="always", vehicles=(1,)))
    p["paper_fig8"] = replace(p["paper_fig2"], name="paper_fig8", duration=700.0,
                              gps=GpsConfig(schedule="random_every", interval=100.0))
    return p


PRESETS: dict[str, ScenarioConfig] = _build_presets()


def preset(name: str, **changes: Any) -> ScenarioConfig:
    """A named preset, optionally with fields replaced (``acoustic__packet_loss=0.1``)."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(sorted(PRESETS))}, got {name!r}")
    cfg = replace(PRESETS[name])
    return cfg.with_(**changes) if changes else cfg


def load_toml(path: str | Path) -> ScenarioConfig:
    """Load a scenario from TOML: :meth:`ScenarioConfig.from_dict` of its table (the base is
    the preset named by an optional top-level ``preset = "name"``, else ``default``).

    Example::

        preset = "paper_table1"
        n_auvs = 5
        [acoustic]
        packet_loss = 0.1
    """
    path = Path(path)
    data = read_toml(path, "config")
    try:
        return ScenarioConfig.from_dict(data)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """The table in a TOML file; a missing, unreadable or invalid file is a ValueError.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What the file is, for the message (``config``, ``sweep file``).
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{what} {path}: no such file") from None
    except IsADirectoryError:
        raise ValueError(f"{what} {path}: is a folder, expected a TOML file") from None
    except UnicodeDecodeError:
        raise ValueError(f"{what} {path}: not a text (UTF-8) TOML file") from None
    except OSError as e:
        raise ValueError(f"{what} {path}: cannot be read ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{what} {path}: not valid TOML: {e}") from None
