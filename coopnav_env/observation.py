r"""Observation specs: the one place that knows the layout of the observations.

An :class:`ObservationSpec` names every feature of the flat observation (the
agents' observations concatenated in the order ``cauv, fauv_1, .., fauv_n``),
with its scale, offset and bounds. The env encodes observations through the
spec (:meth:`ObservationSpec.encode`, a pure encoder of the beliefs and of the contact table
and schedule state that :class:`~coopnav_env.core.Core` keeps, :mod:`coopnav_env.contacts`),
and every policy reads them *by name*
(:meth:`ObservationSpec.values`, :meth:`ObservationSpec.own`,
:meth:`ObservationSpec.table`), decoded to physical units. No other module
indexes an observation by position.

A feature's encoded value is ``clip((x - offset) / scale, low, high)`` for the
physical value ``x``; :meth:`ObservationSpec.decode` inverts it (up to the
clipping). Every input is an estimator output or schedule state, never the
truth.

Names
-----
``AGENT.FEATURE`` for an agent's own block (``cauv.position_std``,
``fauv_2.surfaced``) and ``cauv.fauv_I.FEATURE`` for the CAUV's table entry
about FAUV ``I`` (``cauv.fauv_1.rel_x``). ``{i}`` in a name passed to
:meth:`ObservationSpec.cols` ranges over the FAUVs 1..n.

Versions
--------
``v0``
    The original features (8 own + 3 per FAUV in the CAUV's table), bit for bit
    what ``coopnav/Scheduling-v0`` and ``coopnav/coopnav_v0`` always produced.
``v1``
    Adds the geometry a scheduler needs (a range informs only along the line of
    sight): each own block has the covariance shape (std along east and north,
    correlation); the CAUV's table has each FAUV's estimated position relative
    to the CAUV in the east-north navigation frame, its reported covariance
    shape at the last exchange, the age of that report and the expected
    delivery probability of a range to it under the task's channel model.
    Scales follow the task (``pos_scale``, ``time_scale``, ``range_scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

__all__ = ["Feature", "ObservationSpec", "make_spec", "SPEC_VERSIONS", "ObservationState",
           "V0_SCALES"]

#: observation versions accepted by :func:`make_spec`
SPEC_VERSIONS = ("v0", "v1")

CLIP = 10.0


@dataclass(frozen=True)
class Feature:
    """One entry of the flat observation."""

    name: str
    scale: float
    low: float
    high: float
    offset: float = 0.0
    unit: str = ""
    doc: str = ""


# ---------------------------------------------------------------------------
# feature tables (name, scale key or number, low, high, unit, doc)
# ---------------------------------------------------------------------------
_V0_OWN = (
    ("position_std", "pos", 0, CLIP, "m", "own position std sqrt(P_xx + P_yy)"),
    ("heading_std", "head", 0, CLIP, "rad", "own heading std sqrt(P_thth)"),
    ("time_since_fix", "time", 0, CLIP, "s", "time since own last GPS fix (start = a fix)"),
    ("time_since_range", "time", 0, CLIP, "s", "time since own last delivered range"),
    ("surfaced", 1.0, 0, 1, "flag", "at the surface (GPS available) at slot end"),
    ("in_transit", 1.0, 0, 1, "flag", "ascending / diving at slot end"),
    ("time_remaining", "mission", 0, 1, "s", "mission time remaining (fraction)"),
    ("budget_remaining", "budget", 0, 1, "veh-s",
     "team surfacing budget remaining (fraction, 1 = unlimited)"),
)
_V0_TABLE = (
    ("position_std", "pos", 0, CLIP, "m", "FAUV position std at the last exchange"),
    ("time_since_contact", "time", 0, CLIP, "s", "time since the last delivered range"),
    ("last_range", "range", 0, CLIP, "m", "last measured range (0 before any)"),
)
_V1_OWN = _V0_OWN[:1] + (
    ("cov_sx", "pos", 0, CLIP, "m", "own position std along east sqrt(P_xx)"),
    ("cov_sy", "pos", 0, CLIP, "m", "own position std along north sqrt(P_yy)"),
    ("cov_rho", 1.0, -1, 1, "", "own position correlation P_xy / sqrt(P_xx P_yy)"),
) + _V0_OWN[1:]
_V1_TABLE = (
    ("position_std", "pos", 0, CLIP, "m", "FAUV's reported position std at the last exchange"),
    ("report_sx", "pos", 0, CLIP, "m", "reported std along east at the last exchange"),
    ("report_sy", "pos", 0, CLIP, "m", "reported std along north at the last exchange"),
    ("report_rho", 1.0, -1, 1, "", "reported position correlation at the last exchange"),
    ("time_since_contact", "time", 0, CLIP, "s",
     "age of that report: time since the last delivered range"),
    ("last_range", "range", 0, CLIP, "m", "last measured range (0 before any)"),
    ("rel_x", "range", -CLIP, CLIP, "m",
     "FAUV's reported east position minus the CAUV's estimated east position"),
    ("rel_y", "range", -CLIP, CLIP, "m",
     "FAUV's reported north position minus the CAUV's estimated north position"),
    ("p_deliver", 1.0, 0, 1, "",
     "expected delivery probability of a range at the estimated distance"),
)


class ObservationSpec:
    """Names, scales and bounds of every observation entry (see the module docstring).

    Parameters
    ----------
    version : "v0" or "v1"
    n_fauvs : int
    mission_time, budget : float
        The scales of ``time_remaining`` and ``budget_remaining`` (fractions).
    pos_scale, head_scale, time_scale, range_scale : float
        Metres, radians, seconds and metres that map to 1.
    max_steps : int
        Slots per episode (for :meth:`slot_index`).
    """

    def __init__(self, version: str, n_fauvs: int, max_steps: int, *, mission_time: float,
                 budget: float = math.inf, pos_scale: float = 10.0, head_scale: float = 0.1,
                 time_scale: float = 100.0, range_scale: float = 100.0) -> None:
        if version not in SPEC_VERSIONS:
            raise ValueError(f"observation version must be one of {', '.join(SPEC_VERSIONS)}, "
                             f"got {version!r}")
        self.version = version
        self.n = n = int(n_fauvs)
        self.max_steps = int(max_steps)
        self.scales = {"pos": float(pos_scale), "head": float(head_scale),
                       "time": float(time_scale), "range": float(range_scale),
                       "mission": float(mission_time), "budget": float(budget)}
        own, table = (_V0_OWN, _V0_TABLE) if version == "v0" else (_V1_OWN, _V1_TABLE)
        self.own_names = tuple(f[0] for f in own)
        self.table_names = tuple(f[0] for f in table)
        self.agents = ("cauv",) + tuple(f"fauv_{i}" for i in range(1, n + 1))
        feats: list[Feature] = []
        self._slices: dict[str, slice] = {}
        for agent in self.agents:
            start = len(feats)
            feats += [self._feature(f"{agent}.{f[0]}", f) for f in own]
            if agent == "cauv":
                for i in range(1, n + 1):
                    feats += [self._feature(f"cauv.fauv_{i}.{f[0]}", f) for f in table]
            self._slices[agent] = slice(start, len(feats))
        self.features = tuple(feats)
        self._index = {f.name: j for j, f in enumerate(feats)}
        self.dim = len(feats)
        self.low = np.array([f.low for f in feats], np.float32)
        self.high = np.array([f.high for f in feats], np.float32)
        self._scale = np.array([f.scale for f in feats])
        self._offset = np.array([f.offset for f in feats])
        self._own_cols = {name: np.array([self._index[f"{a}.{name}"] for a in self.agents])
                          for name in self.own_names}
        self._table_cols = {name: np.array([self._index[f"cauv.fauv_{i}.{name}"]
                                            for i in range(1, n + 1)], np.int64)
                            for name in self.table_names}
        # the encoders' columns (feature, vehicle) and per-column 1 / scale
        self._own_grid = np.array([self._own_cols[f] for f in self.own_names], np.int64)
        self._table_grid = np.array([self._table_cols[f] for f in self.table_names],
                                    np.int64).reshape(len(self.table_names), n)
        self._inv_scale = 1.0 / self._scale

    def _feature(self, name: str, row: tuple) -> Feature:
        key, scale, low, high, unit, doc = row[0], row[1], row[2], row[3], row[4], row[5]
        del key
        s = self.scales[scale] if isinstance(scale, str) else float(scale)
        if not math.isfinite(s):  # an unlimited budget: the fraction stays 1
            s = 1.0
        return Feature(name=name, scale=s, low=float(low), high=float(high), unit=unit, doc=doc)

    # ------------------------------------------------------------------ lookup
    def index(self, name: str) -> int:
        """Column of feature ``name`` in the flat observation."""
        try:
            return self._index[name]
        except KeyError:
            raise ValueError(f"unknown observation feature {name!r} in spec {self.version}; "
                             f"e.g. {', '.join(list(self._index)[:4])} ...") from None

    def cols(self, template: str) -> np.ndarray:
        """Columns of ``template`` with ``{i}`` over the FAUVs 1..n (or one column)."""
        if "{i}" not in template:
            return np.array([self.index(template)])
        return np.array([self.index(template.format(i=i)) for i in range(1, self.n + 1)])

    def own_cols(self, feature: str, vehicles: str = "fauvs") -> np.ndarray:
        """Columns of an own-block ``feature``: of the FAUVs (default) or ``"all"`` vehicles."""
        if feature not in self._own_cols:
            raise ValueError(f"unknown own feature {feature!r}; allowed: "
                             f"{', '.join(self.own_names)}")
        if vehicles not in ("fauvs", "all"):
            raise ValueError(f"vehicles must be 'fauvs' or 'all', got {vehicles!r}")
        c = self._own_cols[feature]
        return c[1:] if vehicles == "fauvs" else c

    def table_cols(self, feature: str) -> np.ndarray:
        """Columns of the CAUV's table ``feature`` for FAUVs 1..n."""
        if feature not in self._table_cols:
            raise ValueError(f"unknown table feature {feature!r}; allowed: "
                             f"{', '.join(self.table_names)}")
        return self._table_cols[feature]

    def agent_slice(self, agent: str) -> slice:
        """The columns of ``agent``'s own observation in the flat observation."""
        try:
            return self._slices[agent]
        except (KeyError, TypeError):
            raise ValueError(f"unknown agent {agent!r}; agents are "
                             f"{', '.join(self.agents)}") from None

    def has(self, name: str) -> bool:
        return name in self._index

    # ------------------------------------------------------------------ decoding
    def decode(self, obs: np.ndarray, cols: np.ndarray | int) -> np.ndarray:
        """Physical values of the columns ``cols`` of (B, D) observations."""
        c = np.asarray(cols)
        return obs[..., c].astype(np.float64) * self._scale[c] + self._offset[c]

    def values(self, obs: np.ndarray, template: str) -> np.ndarray:
        """Physical values of a named feature (``{i}``: (B, n); else (B,))."""
        v = self.decode(obs, self.cols(template))
        return v if "{i}" in template else v[..., 0]

    def own(self, obs: np.ndarray, feature: str, vehicle: str = "fauvs") -> np.ndarray:
        """(B, n) FAUVs' (or (B,) the CAUV's, ``vehicle="cauv"``) own ``feature``."""
        if vehicle not in ("fauvs", "cauv"):
            raise ValueError(f"vehicle must be 'fauvs' or 'cauv', got {vehicle!r}")
        cols = self.own_cols(feature, "all" if vehicle == "cauv" else "fauvs")
        if vehicle == "cauv":
            return self.decode(obs, cols[:1])[..., 0]
        return self.decode(obs, cols)

    def table(self, obs: np.ndarray, feature: str) -> np.ndarray:
        """(B, n) the CAUV's table ``feature`` about FAUVs 1..n (physical units)."""
        return self.decode(obs, self.table_cols(feature))

    def raw(self, obs: np.ndarray, name: str) -> np.ndarray:
        """Encoded (scaled) values of ``name`` (a template with ``{i}`` gives (B, n))."""
        v = obs[..., self.cols(name)]
        return v if "{i}" in name else v[..., 0]

    # ------------------------------------------------------------------ schedule state
    def slot_index(self, obs: np.ndarray) -> np.ndarray:
        """(B,) int: the slot about to be played (0 = first of the episode)."""
        frac = obs[..., self.index("cauv.time_remaining")].astype(np.float64)
        return np.rint((1.0 - frac) * self.max_steps).astype(np.int64)

    def in_transit(self, obs: np.ndarray) -> np.ndarray:
        """(B, n) bool: FAUV i ascending or diving at the slot start."""
        return obs[..., self.own_cols("in_transit")] > 0.5

    def surfaced(self, obs: np.ndarray) -> np.ndarray:
        """(B, n) bool: FAUV i at the surface at the slot start."""
        return obs[..., self.own_cols("surfaced")] > 0.5

    def budget_fraction(self, obs: np.ndarray) -> np.ndarray:
        """(B,) team surfacing budget remaining (1 = unlimited or unused)."""
        return obs[..., self.index("cauv.budget_remaining")].astype(np.float64)

    # ------------------------------------------------------------------ agent spaces
    def agent_bounds(self, agent: str) -> tuple[np.ndarray, np.ndarray]:
        s = self._slices[agent]
        return self.low[s], self.high[s]

    def describe(self) -> str:
        """A Markdown table of one FAUV's entries and the CAUV's (for docs)."""
        lines = ["| name | scale | min | max | meaning |", "|---|---|---|---|---|"]
        for f in self.features:
            if f.name.startswith("fauv_") and not f.name.startswith("fauv_1."):
                continue
            if ".fauv_" in f.name and ".fauv_1." not in f.name:
                continue
            unit = f" {f.unit}" if f.unit not in ("", "flag") else ""
            lines.append(f"| `{f.name}` | {f.scale:g}{unit} | {f.low:g} | {f.high:g} | "
                         f"{f.doc} |")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {"version": self.version, "n_fauvs": self.n, "dim": self.dim,
                "features": [{"name": f.name, "scale": f.scale, "offset": f.offset,
                              "low": f.low, "high": f.high, "unit": f.unit}
                             for f in self.features]}

    # ------------------------------------------------------------------ encoding
    def encode(self, st: ObservationState, cov: np.ndarray, mean: np.ndarray,
               delivery: Any) -> bool:
        """Write the features of every copy into ``st.obs`` from the beliefs (``mean``,
        ``cov``) and the contact table and schedule state in ``st`` (a pure encoder: the
        state is kept by :class:`~coopnav_env.core.Core`, :mod:`coopnav_env.contacts`).
        ``delivery``: the channel's delivery probability at a distance (v1's ``p_deliver``).

        Returns False if a belief's standard deviation is not finite.
        """
        if self.version == "v0":
            return _encode_v0(cov, st.t, st.t_fix, st.t_range, st.surfaced, st.transit,
                              st.time_left, st.budget_left, st.table_std, st.last_range,
                              self._own_grid, self._table_grid, self._inv_scale, self.low,
                              self.high, st.obs)
        rel = st.report_pos - mean[:, None, 0, :2]
        p_deliver = delivery(np.hypot(rel[..., 0], rel[..., 1]))
        return _encode_v1(cov, st.t, st.t_fix, st.t_range, st.surfaced, st.transit,
                          st.time_left, st.budget_left, st.table_std, st.last_range,
                          st.report_shape, rel, p_deliver, self._own_grid, self._table_grid,
                          self._offset, self._scale, self.low, self.high, st.obs)

    @property
    def encodes_reports(self) -> bool:
        """The features need each FAUV's reported position and covariance shape (v1)."""
        return self.version != "v0"


@dataclass
class ObservationState:
    """What the features are encoded from besides the beliefs: the contact table and the
    schedule state of the B copies (estimator outputs and schedule state only, never the
    truth; kept by :class:`~coopnav_env.core.Core`)."""

    t: float
    t_fix: np.ndarray  # (B, N) time of the last GPS fix
    t_range: np.ndarray  # (B, N) time of the last delivered range
    surfaced: np.ndarray  # (B, N) bool
    transit: np.ndarray  # (B, N) bool
    time_left: float  # fraction of the mission left
    budget_left: np.ndarray  # (B,) fraction
    table_std: np.ndarray  # (B, n) FAUV position std at the last exchange
    last_range: np.ndarray  # (B, n)
    report_pos: np.ndarray  # (B, n, 2) FAUV position reported at the last exchange
    report_shape: np.ndarray  # (B, n, 3) reported (sx, sy, rho)
    obs: np.ndarray  # (B, D) float32 out


def make_spec(version: str, n_fauvs: int, max_steps: int, mission_time: float,
              budget: float = math.inf, **scales: float) -> ObservationSpec:
    """The spec of ``version`` (v0 ignores ``scales``: its scales are :data:`V0_SCALES`)."""
    if version == "v0":
        scales = dict(V0_SCALES)
    return ObservationSpec(version, n_fauvs, max_steps, mission_time=mission_time,
                           budget=budget, **scales)


# ---------------------------------------------------------------------------
# the v0 encoder (a numba kernel: the PettingZoo env's hot path)
# ---------------------------------------------------------------------------
POS_SCALE = 10.0  # m
HEADING_SCALE = 0.1  # rad
TIME_SCALE = 100.0  # s
RANGE_SCALE = 100.0  # m
#: the fixed scales of the v0 features (``coopnav/coopnav_v0``, ``Scheduling-v0``)
V0_SCALES = {"pos_scale": POS_SCALE, "head_scale": HEADING_SCALE, "time_scale": TIME_SCALE,
             "range_scale": RANGE_SCALE}


@njit(cache=True, nogil=True)
def _encode_v0(cov, t, t_fix, t_range, surfaced, transit, time_left, budget_left, table_std,
               last_range, own_cols, table_cols, inv_scale, low, high, obs):
    """The v0 features of every copy, in the columns the spec gives.

    ``own_cols`` (8, N): the column of own feature f (the order of the v0 own table) of
    vehicle v; ``table_cols`` (3, n): of the CAUV's table feature f about FAUV i + 1;
    ``inv_scale``, ``low``, ``high`` (D,): per column, 1 / scale and the clipping bounds
    (the two fractions, time and budget remaining, are not scaled).
    Returns False if a belief's standard deviation is not finite.
    """
    B, N = t_fix.shape
    n = N - 1
    for b in range(B):
        for v in range(N):
            ps = math.sqrt(max(cov[b, v, 0, 0] + cov[b, v, 1, 1], 0.0))
            hs = math.sqrt(max(cov[b, v, 2, 2], 0.0))
            if not (math.isfinite(ps) and math.isfinite(hs)):
                return False
            vals = (ps, hs, t - t_fix[b, v], t - t_range[b, v])
            for f in range(4):
                c = own_cols[f, v]
                obs[b, c] = min(max(vals[f] * inv_scale[c], low[c]), high[c])
            obs[b, own_cols[4, v]] = 1.0 if surfaced[b, v] else 0.0
            obs[b, own_cols[5, v]] = 1.0 if transit[b, v] else 0.0
            c = own_cols[6, v]
            obs[b, c] = min(max(time_left, low[c]), high[c])
            c = own_cols[7, v]
            obs[b, c] = min(max(budget_left[b], low[c]), high[c])
        for i in range(n):
            tab = (table_std[b, i], t - t_range[b, i + 1], last_range[b, i])
            for f in range(3):
                c = table_cols[f, i]
                obs[b, c] = min(max(tab[f] * inv_scale[c], low[c]), high[c])
    return True


@njit(cache=True, nogil=True)
def _nonneg(x):
    """``np.maximum(x, 0.0)`` of a float, bit for bit (-0.0 gives 0.0, NaN stays NaN)."""
    return x if x > 0.0 or x != x else 0.0


@njit(cache=True, nogil=True)
def _put(obs, b, c, x, physical, offset, scale, low, high):
    """``obs[b, c]`` <- ``clip((x - offset) / scale, low, high)`` (as ``np.clip`` with
    array bounds: NaN stays, a value equal to a bound becomes the bound, -0.0 at a bound of
    0.0 too); unscaled unless ``physical``."""
    v = (x - offset[c]) / scale[c] if physical else x
    lo, hi = np.float64(low[c]), np.float64(high[c])  # selects, not branches: 1.3x faster
    v = lo if v <= lo else v
    obs[b, c] = hi if v >= hi else v


@njit(cache=True, nogil=True)
def _encode_v1(cov, t, t_fix, t_range, surfaced, transit, time_left, budget_left, table_std,
               last_range, report_shape, rel, p_deliver, own_cols, table_cols, offset, scale,
               low, high, obs):
    """The v1 features of every copy, in the columns the spec gives (``own_cols`` (11, N)
    and ``table_cols`` (9, n) in the order of the v1 tables; ``rel`` (B, n, 2) the reported
    positions minus the CAUV's estimate and ``p_deliver`` (B, n) the delivery probability
    at that distance). Returns False if a belief's standard deviation is not finite."""
    B, N = t_fix.shape
    for b in range(B):
        for v in range(N):
            if not (math.isfinite(math.sqrt(_nonneg(cov[b, v, 0, 0]) + _nonneg(cov[b, v, 1, 1])))
                    and math.isfinite(_nonneg(cov[b, v, 2, 2]))):
                return False
    own = np.empty(11)
    for b in range(B):
        for v in range(N):
            pxx, pyy = _nonneg(cov[b, v, 0, 0]), _nonneg(cov[b, v, 1, 1])
            sx, sy = math.sqrt(pxx), math.sqrt(pyy)
            p = sx * sy
            own[0] = math.sqrt(pxx + pyy)
            own[1], own[2] = sx, sy
            own[3] = cov[b, v, 0, 1] / (p if p > 1e-300 else 1e-300) if p > 0 else 0.0
            own[4] = math.sqrt(_nonneg(cov[b, v, 2, 2]))
            own[5], own[6] = t - t_fix[b, v], t - t_range[b, v]
            own[7] = 1.0 if surfaced[b, v] else 0.0
            own[8] = 1.0 if transit[b, v] else 0.0
            own[9], own[10] = time_left, budget_left[b]
            for f in range(11):
                _put(obs, b, own_cols[f, v], own[f], f < 9, offset, scale, low, high)
        for i in range(N - 1):
            vals = (table_std[b, i], report_shape[b, i, 0], report_shape[b, i, 1],
                    report_shape[b, i, 2], t - t_range[b, i + 1], last_range[b, i],
                    rel[b, i, 0], rel[b, i, 1], p_deliver[b, i])
            for f in range(9):
                _put(obs, b, table_cols[f, i], vals[f], True, offset, scale, low, high)
    return True
