r"""An information-greedy scheduler computed from the estimator beliefs in the observation.

**Ranging.** In every slot the CAUV ranges the FAUV whose range would most
reduce its expected position covariance. A range to FAUV i is a scalar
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
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coopnav_env.schedules import event_fits, shield_surfacing

from .base import Policy, check_surfacing_rule

__all__ = ["InformationGreedy", "range_gain"]


def range_gain(v: np.ndarray, f: np.ndarray, r_var: float) -> np.ndarray:
    """Variance removed along a direction by one range: v^2 / (v + f + R) (scalar Kalman)."""
    return v * v / (v + f + r_var)


class InformationGreedy(Policy):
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

    name = "greedy"
    stateful = True

    def __init__(self, env: Any, threshold_m: float = 1.0, dwell: int = 1, max_away: int = 1,
                 pace: bool = True, pace_events: float = 1.0) -> None:
        super().__init__(env)
        check_surfacing_rule(self.spec, threshold_m, dwell, max_away, pace_events)
        self.threshold_m = float(threshold_m)
        self.dwell = dwell
        self.max_away = max_away
        self.pace = bool(pace)
        self.pace_events = float(pace_events)
        s = self.spec
        self.hold = s.event_hold(dwell)
        self.event_cost = s.event_cost(dwell)
        # per-axis dead-reckoning variance growth per slot (m^2), from Q
        self.growth = 0.5 * (s.q[0] + s.q[1]) * s.dt * s.observation_time
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._w = np.zeros((0, self.spec.n_fauvs))
        self._hold_left = np.zeros((0, self.spec.n_fauvs), np.int64)

    # ------------------------------------------------------------------ parts
    def _state(self, B: int, k: np.ndarray) -> None:
        n = self.spec.n_fauvs
        if self._w.shape[0] != B:
            self._w = np.ones((B, n))
            self._hold_left = np.zeros((B, n), np.int64)
        fresh = k == 0
        self._w[fresh] = 1.0
        self._hold_left[fresh] = 0

    def direction_variances(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v, f) (B, n): CAUV variance along each FAUV direction and the FAUVs' (m^2).

        Updates the direction weights with the last slot's delivered range.
        """
        lay, s = self.layout, self.spec
        sc2 = lay.own(obs, "position_std", "cauv") ** 2
        sf = lay.own(obs, "position_std")
        f = 0.5 * sf * sf
        k = lay.slot_index(obs)
        w = self._w
        half = np.maximum(0.5 * sc2, 1e-12)[:, None]
        # the last slot: growth everywhere, then the delivered direction shrinks
        started = (k > 0)[:, None]
        v_prev = w * half
        v_prev = v_prev + np.where(started, self.growth, 0.0)
        just = (lay.raw(obs, "cauv.fauv_{i}.time_since_contact") == 0.0) & started
        v_post = np.where(just, v_prev - range_gain(v_prev, f, s.range_var), v_prev)
        w_new = v_post / np.maximum(v_post.mean(axis=1, keepdims=True), 1e-12)
        self._w = np.where(started, w_new, w)
        return self._w * half, f

    def targets(self, obs: np.ndarray) -> np.ndarray:
        """(B,) the most informative FAUV not in transit (0 if all are)."""
        v, f = self.direction_variances(obs)
        gain = range_gain(v, f, self.spec.range_var)
        gain = np.where(self.layout.in_transit(obs), -np.inf, gain)
        best = np.argmax(gain, axis=1)
        ok = np.isfinite(gain[np.arange(obs.shape[0]), best])
        return np.where(ok, best + 1, 0)

    def surfacing(self, obs: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Fill a[:, 1:] with the surfacing commands (and update the hold counters)."""
        lay, s = self.layout, self.spec
        B, n = obs.shape[0], s.n_fauvs
        std = lay.own(obs, "position_std")
        away = lay.in_transit(obs) | lay.surfaced(obs)
        holding = self._hold_left > 0
        busy = (holding | away).sum(axis=1)
        # a whole event (ascent, dwell, dive) must fit beside what is spent and owed
        budget_ok = (lay.budget_fraction(obs) > 0.0) & event_fits(
            s, obs, away | holding, self.event_cost, self.pace_events if self.pace else None)
        cand = (~away) & (~holding) & (std > self.threshold_m) & budget_ok[:, None]
        # serve the largest std first, up to max_away FAUVs away at once
        order = np.argsort(-np.where(cand, std, -np.inf), axis=1, kind="stable")
        start = np.zeros((B, n), bool)
        room = self.max_away - busy
        b = np.arange(B)
        for j in range(n):
            i = order[:, j]
            ok = cand[b, i] & (room > 0)
            start[b[ok], i[ok]] = True
            room = room - ok
        self._hold_left = np.where(start, self.hold, self._hold_left)
        up = self._hold_left > 0
        a[:, 1:] = up
        prio = np.where(holding, 2.0, 1.0) * n + std / max(std.max(), 1e-9)
        a[:] = shield_surfacing(obs, a, s, priority=prio)
        dropped = up & (a[:, 1:] == 0)
        self._hold_left = np.where(dropped, 0, np.maximum(self._hold_left - 1, 0))
        return a

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        B = obs.shape[0]
        self._state(B, self.layout.slot_index(obs))
        a = np.zeros((B, 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = self.targets(obs)
        return self.surfacing(obs, a)
