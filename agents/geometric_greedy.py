r"""Geometry-aware information-greedy scheduling (``greedy`` on v1 observations).

:class:`GeometricGreedy` (``greedy`` on v1 observations) ranges the FAUV whose
range most reduces the CAUV's expected position variance *along the estimated
line of sight*, weighted by the probability that the exchange is delivered:
with :math:`u_i` the unit vector from the CAUV to FAUV i's reported position,
:math:`v_i = u_i^T P_C u_i` and :math:`f_i = u_i^T P_i u_i` (the CAUV's and FAUV
i's position covariances from the observation) and :math:`p_i` the delivery
probability,

.. math:: g_i = p_i \frac{v_i^2}{v_i + f_i + R}

(a scalar Kalman update along :math:`u_i`). A FAUV starts a surfacing *event*
(ascent, GPS acquisition, ``dwell`` slots at the surface, dive; the command is
held until the event ends) when its position std exceeds ``threshold_m``, at
most ``max_away`` FAUVs are away, the whole event fits the budget beside the
dives still owed and the spending keeps to a linear pace; among candidates the
largest :math:`p_i \sigma_i` goes first (a FAUV the CAUV can reach afterwards).
Everything comes from the observation, read by name.

It is also the rollout policy of the look-ahead planners (:mod:`agents.planner`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coopnav_env.schedules import event_fits
from estimators.validation import number

from .base import Policy, check_surfacing_rule, shield_surfacing

__all__ = ["GeometricGreedy"]


class GeometricGreedy(Policy):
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

    name = "greedy"
    stateful = True

    def __init__(self, env: Any, threshold_m: float = 1.0, dwell: int = 1, max_away: int = 1,
                 pace_events: float = 1.0, los_weight: float = 0.5) -> None:
        super().__init__(env)
        self.los_weight = number("los_weight", los_weight, 0.0, 1.0)
        lay = self.layout
        if not lay.has("cauv.fauv_1.rel_x"):
            raise ValueError(f"GeometricGreedy needs observations with geometry (v1), got "
                             f"{lay.version}; use agents.heuristic.InformationGreedy on v0")
        check_surfacing_rule(self.spec, threshold_m, dwell, max_away, pace_events)
        self.threshold_m = float(threshold_m)
        self.max_away = max_away
        self.pace_events = float(pace_events)
        s = self.spec
        self.hold = s.event_hold(dwell)
        self.event_cost = s.event_cost(dwell)
        # per-axis dead-reckoning variance growth per slot (m^2), from the CAUV's Q
        q = np.asarray(s.q, float).reshape(-1, 3)[0]
        self.growth = 0.5 * (q[0] + q[1]) * s.dt * s.observation_time
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.holds = np.zeros((0, self.spec.n_fauvs), np.int64)
        self.w = np.ones((0, self.spec.n_fauvs))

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
        lay, R = self.layout, self.spec.range_var
        sx, sy = lay.own(obs, "cov_sx", "cauv"), lay.own(obs, "cov_sy", "cauv")
        rho = lay.own(obs, "cov_rho", "cauv")
        rx, ry = lay.table(obs, "rel_x"), lay.table(obs, "rel_y")
        d = np.maximum(np.hypot(rx, ry), 1e-9)
        ux, uy = rx / d, ry / d
        fx, fy, fr = lay.own(obs, "cov_sx"), lay.own(obs, "cov_sy"), lay.own(obs, "cov_rho")
        a = self.los_weight
        v_los = (ux * sx[:, None]) ** 2 + (uy * sy[:, None]) ** 2 \
            + 2 * ux * uy * (rho * sx * sy)[:, None]
        v = a * v_los + (1 - a) * 0.5 * (sx * sx + sy * sy)[:, None]
        f = a * ((ux * fx) ** 2 + (uy * fy) ** 2 + 2 * ux * uy * fr * fx * fy) \
            + (1 - a) * 0.5 * (fx * fx + fy * fy)
        v = self._weights(obs, v, f) * v if update else self.w * v
        g = lay.table(obs, "p_deliver") * v * v / (v + f + R)
        return np.where(lay.in_transit(obs), -np.inf, g)

    def _weights(self, obs: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
        B = obs.shape[0]
        if self.w.shape[0] != B:
            self.w = np.ones((B, self.spec.n_fauvs))
        k = self.layout.slot_index(obs)
        self.w[k == 0] = 1.0
        started = (k > 0)[:, None]
        v_prev = self.w * v + np.where(started, self.growth, 0.0)
        just = (self.layout.raw(obs, "cauv.fauv_{i}.time_since_contact") == 0.0) & started
        v_post = np.where(just, v_prev - v_prev * v_prev / (v_prev + f + self.spec.range_var),
                          v_prev)
        w = v_post / np.maximum(v, 1e-12)
        w = w / np.maximum(w.mean(axis=1, keepdims=True), 1e-12)
        self.w = np.where(started, w, self.w)
        return self.w

    def targets(self, obs: np.ndarray) -> np.ndarray:
        g = self.gains(obs)
        best = np.argmax(g, axis=1)
        ok = np.isfinite(g[np.arange(obs.shape[0]), best])
        return np.where(ok, best + 1, 0)

    def eligible(self, obs: np.ndarray, holds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, n) FAUVs that may start an event now, and their priority p_i sigma_i."""
        lay, s = self.layout, self.spec
        std = lay.own(obs, "position_std")
        away = lay.in_transit(obs) | lay.surfaced(obs)
        holding = holds > 0
        busy = (holding | away).sum(axis=1)
        ok = event_fits(s, obs, away | holding, self.event_cost, self.pace_events)
        ok &= busy < self.max_away
        cand = (~away) & (~holding) & (std > self.threshold_m) & ok[:, None]
        prio = lay.table(obs, "p_deliver") * std
        return cand, np.where(cand, prio, -np.inf)

    def surfacing(self, obs: np.ndarray, holds: np.ndarray,
                  start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(B, n) surfacing commands and the updated holds; ``start`` (B,) forces a choice
        of event to start (0: none, i: FAUV i), else the greedy's own choice."""
        B, n = holds.shape
        if start is None:
            cand, prio = self.eligible(obs, holds)
            best = np.argmax(prio, axis=1)
            start = np.where(cand[np.arange(B), best], best + 1, 0)
        holds = holds.copy()
        b = np.nonzero(start > 0)[0]
        holds[b, start[b] - 1] = self.hold
        up = holds > 0
        a = np.zeros((B, 1 + n), np.int64)
        a[:, 1:] = up
        a = shield_surfacing(obs, a, self.spec, priority=holds.astype(float))
        holds = np.where(up & (a[:, 1:] == 0), 0, np.maximum(holds - 1, 0))
        return a[:, 1:], holds

    def _state(self, obs: np.ndarray) -> None:
        B = obs.shape[0]
        if self.holds.shape[0] != B:
            self.holds = np.zeros((B, self.spec.n_fauvs), np.int64)
        self.holds[self.layout.slot_index(obs) == 0] = 0

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        self._state(obs)
        a = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = self.targets(obs)
        a[:, 1:], self.holds = self.surfacing(obs, self.holds)
        return a
