r"""Observation specs: the one place that knows the layout of the observations.

An :class:`ObservationSpec` names every feature of the flat observation (the
agents' observations concatenated in the order ``cauv, fauv_1, .., fauv_n``),
with its scale, offset and bounds. The env writes observations through the
spec (:meth:`ObservationSpec.write`), and every policy reads them *by name*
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

__all__ = ["Feature", "ObservationSpec", "make_spec", "SPEC_VERSIONS", "ObservationState"]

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

    # ------------------------------------------------------------------ writing
    def write(self, st: ObservationState, cov: np.ndarray, mean: np.ndarray,
              delivered: np.ndarray | None, target: np.ndarray | None, z: np.ndarray | None,
              delivery: Any) -> bool:
        """Update the contact table with this slot's delivered exchanges and write the
        observations and action masks into ``st`` (see :class:`ObservationState`).

        Returns False if a belief's standard deviation is not finite.
        """
        if self.version == "v0":
            if delivered is None:
                delivered, z, target = _NO_RUNS, _NO_Z, _NO_TARGET
            return _observe_v0(cov, st.t, st.t_fix, st.t_range, st.surfaced, st.transit,
                               st.time_left, st.budget_left, st.budget_ok, st.table_std,
                               st.last_range, delivered, target, z, st.has_messages,
                               st.pos_std, st.obs, st.cauv_mask, st.fauv_mask)
        return self._write_v1(st, cov, mean, delivered, target, z, delivery)

    def _write_v1(self, st, cov, mean, delivered, target, z, delivery) -> bool:
        B, N = st.t_fix.shape
        n = N - 1
        pxx = np.maximum(cov[..., 0, 0], 0.0)
        pyy = np.maximum(cov[..., 1, 1], 0.0)
        pth = np.maximum(cov[..., 2, 2], 0.0)
        ps = np.sqrt(pxx + pyy)
        if not (np.all(np.isfinite(ps)) and np.all(np.isfinite(pth))):
            return False
        st.pos_std[:] = ps
        sx, sy = np.sqrt(pxx), np.sqrt(pyy)
        rho = np.where(sx * sy > 0, cov[..., 0, 1] / np.maximum(sx * sy, 1e-300), 0.0)
        if delivered is not None and delivered.any():
            b = np.nonzero(delivered)[0]
            s = target[b]
            st.t_range[b, 0] = st.t
            st.t_range[b, s] = st.t
            st.last_range[b, s - 1] = z[b]
            if st.has_messages:
                st.table_std[b, s - 1] = ps[b, s]
                st.report_pos[b, s - 1] = mean[b, s, :2]
                st.report_shape[b, s - 1] = np.stack([sx[b, s], sy[b, s], rho[b, s]], -1)
        o = st.obs
        t = st.t
        own = {"position_std": ps, "cov_sx": sx, "cov_sy": sy, "cov_rho": rho,
               "heading_std": np.sqrt(pth), "time_since_fix": t - st.t_fix,
               "time_since_range": t - st.t_range, "surfaced": st.surfaced.astype(float),
               "in_transit": st.transit.astype(float),
               "time_remaining": np.full((B, N), st.time_left),
               "budget_remaining": np.broadcast_to(st.budget_left[:, None], (B, N))}
        for name, val in own.items():
            c = self._own_cols[name]
            self._put(o, c, val, physical=name not in ("time_remaining", "budget_remaining"))
        rel = st.report_pos - mean[:, None, 0, :2]
        dist = np.hypot(rel[..., 0], rel[..., 1])
        table = {"position_std": st.table_std, "report_sx": st.report_shape[..., 0],
                 "report_sy": st.report_shape[..., 1], "report_rho": st.report_shape[..., 2],
                 "time_since_contact": t - st.t_range[:, 1:], "last_range": st.last_range,
                 "rel_x": rel[..., 0], "rel_y": rel[..., 1], "p_deliver": delivery(dist)}
        for name, val in table.items():
            self._put(o, self._table_cols[name], val, physical=True)
        st.cauv_mask[:, 0] = 1
        st.cauv_mask[:, 1:] = ~st.transit[:, 1:]
        st.fauv_mask[:, :, 0] = 1
        st.fauv_mask[:, :, 1] = st.budget_ok[:, None]
        del n
        return True

    def _put(self, o: np.ndarray, cols: np.ndarray, val: np.ndarray, physical: bool) -> None:
        if physical:
            val = (val - self._offset[cols]) / self._scale[cols]
        o[:, cols] = np.clip(val, self.low[cols], self.high[cols])


@dataclass
class ObservationState:
    """What the env keeps between slots to build observations (estimator beliefs and
    schedule state only, never the truth); arrays over the B copies."""

    t: float
    t_fix: np.ndarray  # (B, N) time of the last GPS fix
    t_range: np.ndarray  # (B, N) time of the last delivered range
    surfaced: np.ndarray  # (B, N) bool
    transit: np.ndarray  # (B, N) bool
    time_left: float  # fraction of the mission left
    budget_left: np.ndarray  # (B,) fraction
    budget_ok: np.ndarray  # (B,) bool: a new ascent is allowed
    table_std: np.ndarray  # (B, n) FAUV position std at the last exchange
    last_range: np.ndarray  # (B, n)
    report_pos: np.ndarray  # (B, n, 2) FAUV position reported at the last exchange
    report_shape: np.ndarray  # (B, n, 3) reported (sx, sy, rho)
    has_messages: bool
    pos_std: np.ndarray  # (B, N) out
    obs: np.ndarray  # (B, D) float32 out
    cauv_mask: np.ndarray  # (B, n + 1) int8 out
    fauv_mask: np.ndarray  # (B, n, 2) int8 out


def make_spec(version: str, n_fauvs: int, max_steps: int, mission_time: float,
              budget: float = math.inf, **scales: float) -> ObservationSpec:
    """The spec of ``version`` (v0 ignores ``scales``: its scales are fixed)."""
    if version == "v0":
        scales = {}
    return ObservationSpec(version, n_fauvs, max_steps, mission_time=mission_time,
                           budget=budget, **scales)


# ---------------------------------------------------------------------------
# the v0 writer (a numba kernel: the PettingZoo env's hot path)
# ---------------------------------------------------------------------------
POS_SCALE = 10.0  # m
HEADING_SCALE = 0.1  # rad
TIME_SCALE = 100.0  # s
RANGE_SCALE = 100.0  # m
_N_OWN = len(_V0_OWN)
_N_TABLE = len(_V0_TABLE)
_NO_RUNS = np.zeros(0, bool)
_NO_Z = np.zeros(0)
_NO_TARGET = np.zeros(0, np.int64)


@njit(cache=True)
def _clip(x: float) -> float:
    return min(max(x, 0.0), CLIP)


@njit(cache=True)
def _observe_v0(cov, t, t_fix, t_range, surfaced, transit, time_left, budget_left,
                budget_ok, table_std, last_range, delivered, target, z, has_messages,
                pos_std, obs, cauv_mask, fauv_mask):
    """Contact-table bookkeeping of delivered exchanges, the v0 features and the
    action masks (a FAUV in transit cannot be ranged; no surfacing once the budget is used).

    Layout of a row of ``obs``: the CAUV's own block, its table (FAUV position std at the
    last exchange, time since that exchange, last range), then each FAUV's own block.
    Returns False if a belief's standard deviation is not finite.
    """
    B, N = t_fix.shape
    n = N - 1
    c = _N_OWN + _N_TABLE * n
    for b in range(B):
        for v in range(N):
            ps = math.sqrt(max(cov[b, v, 0, 0] + cov[b, v, 1, 1], 0.0))
            hs = math.sqrt(max(cov[b, v, 2, 2], 0.0))
            if not (math.isfinite(ps) and math.isfinite(hs)):
                return False
            pos_std[b, v] = ps
        if delivered.shape[0] > 0 and delivered[b]:
            s = target[b]
            t_range[b, 0] = t
            t_range[b, s] = t
            last_range[b, s - 1] = z[b]
            if has_messages:
                table_std[b, s - 1] = pos_std[b, s]
        for v in range(N):
            o = 0 if v == 0 else c + _N_OWN * (v - 1)
            obs[b, o + 0] = _clip(pos_std[b, v] * (1.0 / POS_SCALE))
            obs[b, o + 1] = _clip(math.sqrt(max(cov[b, v, 2, 2], 0.0)) * (1.0 / HEADING_SCALE))
            obs[b, o + 2] = _clip((t - t_fix[b, v]) * (1.0 / TIME_SCALE))
            obs[b, o + 3] = _clip((t - t_range[b, v]) * (1.0 / TIME_SCALE))
            obs[b, o + 4] = 1.0 if surfaced[b, v] else 0.0
            obs[b, o + 5] = 1.0 if transit[b, v] else 0.0
            obs[b, o + 6] = _clip(time_left)
            obs[b, o + 7] = _clip(budget_left[b])
        cauv_mask[b, 0] = 1
        for i in range(n):
            cauv_mask[b, i + 1] = 0 if transit[b, i + 1] else 1
            fauv_mask[b, i, 0] = 1
            fauv_mask[b, i, 1] = 1 if budget_ok[b] else 0
        for i in range(n):
            o = _N_OWN + _N_TABLE * i
            obs[b, o + 0] = _clip(table_std[b, i] * (1.0 / POS_SCALE))
            obs[b, o + 1] = _clip((t - t_range[b, i + 1]) * (1.0 / TIME_SCALE))
            obs[b, o + 2] = _clip(last_range[b, i] * (1.0 / RANGE_SCALE))
    return True
