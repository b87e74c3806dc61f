r"""The greedy heuristics, the second rung of the reference ladder (``greedy``).

``greedy`` is :class:`GeometricGreedy` on observations with geometry (v1, every task)
and :class:`InformationGreedy` on the v0 env (:func:`greedy_policy` picks).

**InformationGreedy (v0): ranging.** In every slot the CAUV ranges the FAUV whose range
would most reduce its expected position covariance. A range to FAUV i is a scalar
measurement along the (unknown to the observation) direction :math:`u_i`
from the CAUV to FAUV i; with :math:`v_i` the CAUV's position variance along
:math:`u_i` and :math:`f_i` FAUV i's, the scalar Kalman update of the CAUV
along :math:`u_i` removes

.. math:: \Delta_i = \frac{v_i^2}{v_i + f_i + R}

(R = ``acoustic.range_var``), and the CAUV picks :math:`\arg\max_i \Delta_i`
among the FAUVs not in transit. The inputs come from the observation:

* :math:`f_i = \sigma_i^2 / 2`, with :math:`\sigma_i` FAUV i's own position
  std (its block, feature 0: the belief it would send in its message),
* :math:`v_i`: a per-direction split of the CAUV's variance
  :math:`\sigma_C^2` (its block, feature 0). The policy tracks relative
  weights :math:`w_i` (mean 1): every slot each direction gains the
  dead-reckoning growth :math:`(q_{vx} + q_{vy})\,dt/2` per second, the
  direction of the FAUV whose range was just delivered (table age 0) shrinks
  by the scalar update above, and :math:`v_i = w_i \sigma_C^2 / 2`. This is
  what makes the choice rotate between FAUVs (a second range along the same
  direction tells little), while a FAUV fresh from the surface (small
  :math:`f_i`) is ranged first.

**Surfacing.** FAUV i goes up when its own position std exceeds
``threshold_m``, no more than ``max_away`` FAUVs are away from depth, and the
team's budget allows it: a whole event (ascent, dwell, dive) must fit in what
is left of ``surfacing_budget`` beside the dives still owed, and
:func:`coopnav_env.schedules.shield_surfacing` keeps the team within the budget in every
slot; with ``pace`` the spending may not run ahead of a linear schedule
(``used + event cost <= budget * (k + 1) / max_steps + event cost *
pace_events``), so the budget is not spent in the first minutes. Once up, it
holds the command for the ascent plus ``dwell`` slots at the surface (GPS
fixes every ``gps.period``), then dives. Candidates are served largest std first.

Everything is computed from the observation and the env's public
configuration (timing, Q, R, budget); nothing from the truth.

**GeometricGreedy (v1).** :class:`GeometricGreedy` ranges the FAUV whose range most
reduces the CAUV's expected position variance *along the estimated line of sight*,
weighted by the probability that the exchange is delivered: with :math:`u_i` the unit
vector from the CAUV to FAUV i's reported position, :math:`v_i = u_i^T P_C u_i` and
:math:`f_i = u_i^T P_i u_i` (the CAUV's and FAUV i's position covariances from the
observation) and :math:`p_i` the delivery probability,

.. math:: g_i = p_i \frac{v_i^2}{v_i + f_i + R}

(a scalar Kalman update along :math:`u_i`). A FAUV starts a surfacing *event*
(ascent, GPS acquisition, ``dwell`` slots at the surface, dive; the command is
held until the event ends) when its position std exceeds ``threshold_m``, at
most ``max_away`` FAUVs are away, the whole event fits the budget beside the
dives still owed and the spending keeps to a linear pace; among candidates the
largest :math:`p_i \sigma_i` goes first (a FAUV the CAUV can reach afterwards).
Everything comes from the observation, read by name.

It is also the rollout policy of the look-ahead planners (:mod:`agents.planner`). Its
arithmetic (gains, weights, targets, eligible events, the budget shield, the holds) is one
compiled kernel, :func:`greedy_kernel`, called once per slot for every copy
(:meth:`GeometricGreedy.slot`): the greedy policy and every imagined slot of the planners
run the same code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from coopnav_env.schedules import (
    BUDGET_EPS,
    SurfacingEvents,
    advance_holds,
    direction_weights,
    event_fits,
    event_holds,
    range_gain,
    shield_row,
    shield_surfacing,
    weights_row,
)
from estimators.validation import integer, number

from .base import Policy, spec_of

__all__ = ["InformationGreedy", "GeometricGreedy", "greedy_policy", "range_gain",
           "greedy_kernel"]

#: what one :func:`greedy_kernel` call computes (bits of ``mode``)
_GAINS, _UPDATE, _TARGET, _ELIGIBLE, _SURFACE = 1, 2, 4, 8, 16
_NO_W, _NO_HOLDS, _NO_START = np.ones((0, 0)), np.zeros((0, 0), np.int64), np.zeros(0, np.int64)


@njit(cache=True, nogil=True)
def greedy_kernel(obs, cols, scale, offset, params, w, holds, start, mode, gains, target, up,
                  cand, prio):
    """:class:`GeometricGreedy`'s arithmetic, every copy b of ``obs`` (B, D) float32.

    ``cols`` (the observation's columns, ``scale``/``offset`` their decoding): the CAUV's
    cov_sx, cov_sy, cov_rho, then n each: rel_x, rel_y, the FAUVs' cov_sx, cov_sy,
    cov_rho, p_deliver, position_std, time_since_contact, in_transit, surfaced; then
    time_remaining and budget_remaining. ``params``: los_weight, range_var, growth,
    threshold_m, max_away, event_cost, pace_events, hold, surfacing_budget, dive_time,
    observation_time, max_steps. ``mode`` bits: ``_GAINS`` the gains into ``gains`` (B, n)
    (``_UPDATE``: the weights ``w`` (B, n) advance one slot first, in place), ``_TARGET``
    the argmax into ``target`` (B,), ``_ELIGIBLE`` the FAUVs that may start an event and
    their priority (``cand``, ``prio``), ``_SURFACE`` the slot's surfacing commands into
    ``up`` (B, n) and the event holds ``holds`` (B, n) advanced in place (``start`` (B,)
    forces the event started, else the greedy's own choice).
    """
    n = gains.shape[1]
    x, v, f = np.empty(cols.shape[0]), np.empty(n), np.empty(n)
    just = np.empty(n, np.bool_)
    order, hp = np.empty(n, np.int64), np.empty(n)
    a, r_var, growth = params[0], params[1], params[2]
    budget, dive, max_steps = params[8], params[9], params[11]
    finite = np.isfinite(budget)
    P = 3 + 5 * n  # p_deliver's first column, then std, age, transit, surfaced, time, budget
    for b in range(obs.shape[0]):
        for j in range(cols.shape[0]):  # ObservationSpec.decode (raw flags: scale 1)
            x[j] = np.float64(obs[b, cols[j]]) * scale[j] + offset[j]
        k = np.int64(np.rint((1.0 - x[P + 5 * n]) * max_steps))  # ObservationSpec.slot_index
        used = budget * (1.0 - min(max(x[P + 5 * n + 1], 0.0), 1.0)) if finite else 0.0
        if mode & _GAINS:
            sx, sy, rho = x[0], x[1], x[2]
            for i in range(n):
                rx, ry, fx, fy, fr = x[3 + i], x[3 + n + i], x[3 + 2 * n + i], \
                    x[3 + 3 * n + i], x[3 + 4 * n + i]
                d = max(np.hypot(rx, ry), 1e-9)
                ux, uy = rx / d, ry / d
                c1, c2, e1, e2 = ux * sx, uy * sy, ux * fx, uy * fy
                v[i] = a * ((c1 * c1 + c2 * c2) + 2 * ux * uy * (rho * sx * sy)) \
                    + (1 - a) * 0.5 * (sx * sx + sy * sy)
                f[i] = a * ((e1 * e1 + e2 * e2) + 2 * ux * uy * fr * fx * fy) \
                    + (1 - a) * 0.5 * (fx * fx + fy * fy)
                just[i] = x[P + 2 * n + i] == 0.0 and k > 0
            if mode & _UPDATE:
                if k == 0:
                    w[b, :] = 1.0
                weights_row(w[b], v, f, r_var, growth, k > 0, just, w[b])
            for i in range(n):
                vi = w[b, i] * v[i]
                gains[b, i] = -np.inf if x[P + 3 * n + i] > 0.5 else \
                    x[P + i] * vi * vi / (vi + f[i] + r_var)
            if mode & _TARGET:
                best = _argmax(gains[b])
                target[b] = best + 1 if np.isfinite(gains[b, best]) else 0
        if mode & (_ELIGIBLE | _SURFACE) == 0:
            continue
        h = holds[b]
        busy = 0
        for i in range(n):  # away from depth (in transit or surfaced)
            just[i] = x[P + 3 * n + i] > 0.5 or x[P + 4 * n + i] > 0.5
            busy += just[i] or h[i] > 0
        s = start[b] if start.shape[0] else -1
        if mode & _ELIGIBLE or s < 0:  # coopnav_env.schedules.event_fits, paced
            fits = busy < params[4]
            if finite:
                fits &= used + dive * busy + params[5] <= budget + BUDGET_EPS
                fits &= used + params[5] <= budget * (k + 1) / max_steps + params[6] * params[5]
            for i in range(n):
                std = x[P + n + i]
                cand[b, i] = fits and h[i] <= 0 and std > params[3] and not just[i]
                prio[b, i] = x[P + i] * std if cand[b, i] else -np.inf
            if s < 0:
                best = _argmax(prio[b])
                s = best + 1 if cand[b, best] else 0
        if mode & _SURFACE == 0:
            continue
        if s > 0:
            h[s - 1] = np.int64(params[7])
        away = 0
        for i in range(n):
            up[b, i] = h[i] > 0
            hp[i] = h[i]
            away += just[i]
        if finite:
            shield_row(up[b], hp, just, used + dive * away, params[10], dive, budget, order)
        for i in range(n):  # coopnav_env.schedules.advance_holds
            h[i] = 0 if h[i] > 0 and up[b, i] != 1 else max(h[i] - 1, 0)


@njit(cache=True, nogil=True)
def _argmax(x):
    """np.argmax of a row: the first largest entry, or the first NaN."""
    best = 0
    for i in range(x.shape[0]):
        if x[i] != x[i]:
            return i
        if x[i] > x[best]:
            best = i
    return best


class _Greedy(Policy):
    """What both greedy heuristics share: the surfacing rule's parameters (checked), the
    event's hold and cost, the dead-reckoning growth per slot (m^2 per axis, from the CAUV's
    Q) and the per-copy state (event holds ``holds``, direction weights ``w``)."""

    name = "greedy"
    stateful = True

    def __init__(self, env: Any, threshold_m: float, dwell: int, max_away: int,
                 pace_events: float) -> None:
        super().__init__(env)
        number("threshold_m", threshold_m, 0.0)
        integer("dwell", dwell, 1)
        integer("max_away", max_away, 1, self.spec.n_fauvs)
        number("pace_events", pace_events, 0.0, allow_inf=True)
        self.threshold_m = float(threshold_m)
        self.max_away = max_away
        self.pace_events = float(pace_events)
        s = self.spec
        self.hold = s.event_hold(dwell)
        self.event_cost = s.event_cost(dwell)
        q = np.asarray(s.q, float).reshape(-1, 3)[0]
        self.growth = 0.5 * (q[0] + q[1]) * s.dt * s.observation_time
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.holds = np.zeros((0, self.spec.n_fauvs), np.int64)
        self.w = np.ones((0, self.spec.n_fauvs))

    def _state(self, obs: np.ndarray) -> None:
        self.holds = event_holds(self.holds, self.layout.slot_index(obs), self.spec.n_fauvs)


class InformationGreedy(_Greedy):
    """Information-greedy ranging + threshold surfacing within the budget (module docstring).

    Parameters
    ----------
    env : the env (or its config)
    threshold_m : float
        A FAUV surfaces when its own position std exceeds this (m). The
        defaults (1.0 m, ``pace_events=1``, ``dwell=1``) were picked on training
        seeds 0..199 with the Fig. 8 budget (a small grid; -5 % CAUV error vs
        Fig. 8 there), never on the evaluation seeds.
    dwell : int
        Slots at the surface per surfacing (after the ascent).
    max_away : int
        At most this many FAUVs away from depth at once.
    pace : bool
        Spread a finite budget over the mission (see the module docstring).
    pace_events : float
        How many events the spending may run ahead of the linear schedule.
    """

    def __init__(self, env: Any, threshold_m: float = 1.0, dwell: int = 1, max_away: int = 1,
                 pace: bool = True, pace_events: float = 1.0) -> None:
        super().__init__(env, threshold_m, dwell, max_away, pace_events)
        self.dwell = dwell
        self.pace = bool(pace)

    # ------------------------------------------------------------------ parts
    def _weights(self, obs: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The direction weights advanced by the last slot (growth everywhere, then the
        direction of the range just delivered shrinks; 1 at a copy's first slot)."""
        B = obs.shape[0]
        if self.w.shape[0] != B:
            self.w = np.ones((B, self.spec.n_fauvs))
        k = self.layout.slot_index(obs)
        self.w[k == 0] = 1.0
        started = (k > 0)[:, None]
        just = (self.layout.raw(obs, "cauv.fauv_{i}.time_since_contact") == 0.0) & started
        self.w = direction_weights(self.w, v, f, self.spec.range_var, self.growth, started, just)
        return self.w

    def _may_start(self, obs: np.ndarray, holds: np.ndarray, pace: float | None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(B, n) the FAUVs at depth and not holding whose std exceeds the threshold, where
        a whole event fits the budget (``pace``: events ahead of a linear schedule, None:
        unpaced); (B, n) their std and (B,) the FAUVs away or holding."""
        lay = self.layout
        std = lay.own(obs, "position_std")
        away = lay.in_transit(obs) | lay.surfaced(obs)
        holding = holds > 0
        fits = event_fits(self.spec, obs, away | holding, self.event_cost, pace)
        cand = ~away & ~holding & (std > self.threshold_m) & fits[:, None]
        return cand, std, (holding | away).sum(axis=1)

    def targets(self, obs: np.ndarray) -> np.ndarray:
        """(B,) the most informative FAUV not in transit (0 if all are)."""
        g = self.gains(obs)
        best = np.argmax(g, axis=1)
        ok = np.isfinite(g[np.arange(obs.shape[0]), best])
        return np.where(ok, best + 1, 0)

    def gains(self, obs: np.ndarray) -> np.ndarray:
        """(B, n) variance removed by a range to each FAUV (advances the weights one slot),
        from the CAUV's variance along each FAUV's direction and the FAUVs' (m^2)."""
        sf = self.layout.own(obs, "position_std")
        f = 0.5 * sf * sf
        half = np.maximum(0.5 * self.layout.own(obs, "position_std", "cauv") ** 2, 1e-12)[:, None]
        gain = range_gain(self._weights(obs, half, f) * half, f, self.spec.range_var)
        return np.where(self.layout.in_transit(obs), -np.inf, gain)

    def surfacing(self, obs: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Fill a[:, 1:] with the surfacing commands (and update the hold counters)."""
        n = self.spec.n_fauvs
        holding = self.holds > 0
        # a whole event (ascent, dwell, dive) must fit beside what is spent and owed
        cand, std, busy = self._may_start(obs, self.holds, self.pace_events if self.pace else None)
        cand &= (self.layout.budget_fraction(obs) > 0.0)[:, None]
        # serve the largest std first (the candidates lead the order), up to max_away FAUVs
        # away at once
        order = np.argsort(-np.where(cand, std, -np.inf), axis=1, kind="stable")
        start = cand & (np.argsort(order, axis=1) < (self.max_away - busy)[:, None])
        self.holds = np.where(start, self.hold, self.holds)
        a[:, 1:] = self.holds > 0
        prio = np.where(holding, 2.0, 1.0) * n + std / max(std.max(), 1e-9)
        a[:] = shield_surfacing(obs, a, self.spec, priority=prio)
        self.holds = advance_holds(self.holds, a[:, 1:] == 1)
        return a

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        self._state(obs)
        a = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = self.targets(obs)
        return self.surfacing(obs, a)


class GeometricGreedy(_Greedy):
    """Line-of-sight information-greedy ranging and paced surfacing events (module doc).

    Parameters
    ----------
    env : the env (or its config); its observations must carry the v1 geometry.
    threshold_m : float
        A FAUV may surface when its own position std exceeds this (m).
    dwell : int
        Slots at the surface per event (after the ascent and acquisition).
    max_away : int
        At most this many FAUVs away from depth at once.
    pace_events : float
        How many events the spending may run ahead of a linear schedule.
    los_weight : float
        The variances in the gain are ``los_weight`` times the variance along the
        line of sight plus ``1 - los_weight`` times the mean of the two axes (0: the
        v0 heuristic's isotropic model, 1: the line of sight alone). The default 0.5
        was picked on training seeds 0..99 of Paper, Spread, LargeTeam and
        Heterogeneous among 0, 0.5 and 1 (never the worst, best on average; the
        three are within 3 % of each other on Paper).
    """

    def __init__(self, env: Any, threshold_m: float = 1.0, dwell: int = 1, max_away: int = 1,
                 pace_events: float = 1.0, los_weight: float = 0.5) -> None:
        super().__init__(env, threshold_m, dwell, max_away, pace_events)
        self.los_weight = number("los_weight", los_weight, 0.0, 1.0)
        if not self.layout.has("cauv.fauv_1.rel_x"):
            raise ValueError(f"GeometricGreedy needs observations with geometry (v1), got "
                             f"{self.layout.version}; use InformationGreedy on v0")
        lay, s = self.layout, self.spec
        #: the columns :func:`greedy_kernel` reads (see there), their scales and offsets
        self._cols = np.concatenate(
            [lay.own_cols(f, "all")[:1] for f in ("cov_sx", "cov_sy", "cov_rho")]
            + [lay.table_cols(f) for f in ("rel_x", "rel_y")]
            + [lay.own_cols(f) for f in ("cov_sx", "cov_sy", "cov_rho")]
            + [lay.table_cols("p_deliver"), lay.own_cols("position_std"),
               lay.table_cols("time_since_contact"), lay.own_cols("in_transit"),
               lay.own_cols("surfaced"), lay.cols("cauv.time_remaining"),
               lay.cols("cauv.budget_remaining")]).astype(np.int64)
        decoded = 3 + 7 * s.n_fauvs  # the rest are read raw (ObservationSpec.raw)
        self._scale = np.array([lay.features[c].scale for c in self._cols[:decoded]]
                               + [1.0] * (len(self._cols) - decoded))
        self._offset = np.array([lay.features[c].offset for c in self._cols[:decoded]]
                                + [0.0] * (len(self._cols) - decoded))
        self._params = np.array([self.los_weight, s.range_var, self.growth, self.threshold_m,
                                 self.max_away, self.event_cost, self.pace_events, self.hold,
                                 s.surfacing_budget, s.dive_time, s.observation_time,
                                 s.max_steps], float)

    # ------------------------------------------------------------------ parts
    def gains(self, obs: np.ndarray, update: bool = True) -> np.ndarray:
        """(B, n) expected variance removed along the line of sight by a range to FAUV i
        (times its delivery probability); -inf for a FAUV in transit.

        The CAUV's variance along FAUV i's line of sight is scaled by a weight
        :math:`w_i` that keeps what the marginal covariances do not show: a range
        to FAUV i correlates the two, so the next range to the same FAUV tells less.
        Every slot the weights gain the dead-reckoning growth, the direction of the
        range just delivered (contact age 0) loses the scalar update, and they are
        renormalized to mean 1 (``update``: advance them by one slot).
        """
        return self._run(obs, _GAINS | (_UPDATE if update else 0))["gains"]

    def targets(self, obs: np.ndarray) -> np.ndarray:
        """(B,) the most informative FAUV not in transit (0 if all are; advances the
        weights one slot)."""
        return self._run(obs, _GAINS | _UPDATE | _TARGET)["target"]

    def eligible(self, obs: np.ndarray, holds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, n) FAUVs that may start an event now, and their priority p_i sigma_i."""
        r = self._run(obs, _ELIGIBLE, np.array(holds, np.int64, order="C"))
        return r["cand"], r["prio"]

    def surfacing(self, obs: np.ndarray, holds: np.ndarray,
                  start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(B, n) surfacing commands and the updated holds; ``start`` (B,) forces a choice
        of event to start (0: none, i: FAUV i), else the greedy's own choice."""
        holds = np.array(holds, np.int64, order="C")  # a copy: updated in place
        return self._run(obs, _SURFACE, holds, start)["up"], holds

    def slot(self, obs: np.ndarray, holds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The greedy's whole slot in one kernel call: (B,) range targets (the weights
        advance one slot) and (B, n) surfacing commands; ``holds`` (B, n) int64 is updated
        in place."""
        r = self._run(obs, _GAINS | _UPDATE | _TARGET | _SURFACE, holds)
        return r["target"], r["up"]

    def _run(self, obs: np.ndarray, mode: int, holds: np.ndarray | None = None,
             start: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One call of :func:`greedy_kernel` over the copies of ``obs``."""
        B, n = obs.shape[0], self.spec.n_fauvs
        w = _NO_W
        if mode & _UPDATE:
            if self.w.shape[0] != B:
                self.w = np.ones((B, n))
            w = self.w = np.ascontiguousarray(self.w, np.float64)  # advanced in place
        elif mode & _GAINS:  # read, not written: numpy's broadcasting rules
            w = self.w if self.w.shape == (B, n) and self.w.dtype == np.float64 and \
                self.w.flags.c_contiguous else np.array(np.broadcast_to(self.w, (B, n)), float)
        if holds is not None and (holds.shape != (B, n) or holds.dtype != np.int64
                                  or not holds.flags.c_contiguous):
            raise ValueError(f"event holds must be a C-contiguous int64 array of shape "
                             f"({B}, {n}), got {holds.dtype} {holds.shape}")
        if start is not None and np.shape(start) != (B,):
            raise ValueError(f"start must have shape ({B},), got {np.shape(start)}")
        out = {"gains": np.empty((B, n)), "target": np.empty(B, np.int64),
               "up": np.empty((B, n), np.int64), "cand": np.empty((B, n), bool),
               "prio": np.empty((B, n))}
        dtype = np.float64 if obs.dtype == np.float64 else np.float32  # values as given
        greedy_kernel(np.ascontiguousarray(obs, dtype), self._cols, self._scale,
                      self._offset, self._params, w, _NO_HOLDS if holds is None else holds,
                      _NO_START if start is None else np.ascontiguousarray(start, np.int64),
                      mode, out["gains"], out["target"], out["up"], out["cand"], out["prio"])
        return out

    def sync_events(self, events: SurfacingEvents | np.ndarray) -> None:
        """Set the policy's event holds (B, n: slots each FAUV's running event still
        holds its command) to those of the env's event tracker (a
        :class:`~coopnav_env.schedules.SurfacingEvents` or its ``holds_left``), e.g. when
        the events the env runs are another policy's (DAgger's student's)."""
        h = events.holds_left if isinstance(events, SurfacingEvents) else events
        h = np.asarray(h)
        if h.ndim != 2 or h.shape[1] != self.spec.n_fauvs or h.dtype.kind not in "iu" \
                or (h.size and h.min() < 0):
            raise ValueError(f"event holds must be non-negative integers of shape (B, "
                             f"{self.spec.n_fauvs}), got {h.dtype} {h.shape}")
        self.holds = np.array(h, np.int64, order="C")

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        self._state(obs)
        a = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        a[:, 0], a[:, 1:] = self.slot(obs, self.holds)
        return a


def greedy_policy(env: Any, **kwargs: Any) -> Policy:
    """The ``greedy`` policy of ``env``: :class:`GeometricGreedy` where the observations
    carry the geometry (v1), else :class:`InformationGreedy` (v0); ``kwargs`` go to its
    constructor."""
    if spec_of(env).layout.has("cauv.fauv_1.rel_x"):
        return GeometricGreedy(env, **kwargs)
    return InformationGreedy(env, **kwargs)
