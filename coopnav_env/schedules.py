"""Fixed schedules and surfacing events: the one implementation the World and the policies share.

* Ranging, :func:`round_robin`: slot ``k`` ranges FAUV ``1 + k mod n`` or the next allowed
  one (the World allows all; :mod:`agents.schedules` skips FAUVs in transit).
* Events: a FAUV commanded up holds the command for the ascent, the GPS acquisition and
  ``dwell`` slots (:func:`event_hold`), away from depth for at most :func:`event_cost`
  vehicle-seconds; :class:`EventSchedule` places them at fixed slots (Fig. 8: the World
  with ``gps.schedule = "random_every"`` and :class:`agents.schedules.Fig8Schedule`).
* Event holds, the one event tracker: per copy and FAUV the slots its running event still
  holds the command, cleared at every episode start (:func:`event_holds`) and advanced
  after each slot, a command the shield refused ending its event (:func:`advance_holds`):
  :class:`SurfacingEvents` (the learned policies and training), both greedy heuristics and
  the planner's rollouts.
* Budget: :func:`budget_committed` (spent, from the observation, plus the dives owed);
  an event or a slot is affordable while ``committed + cost <= budget + BUDGET_EPS``
  (:func:`shield_surfacing`, :class:`SurfacingEvents`, the heuristic); :func:`fig8_budget`,
  the budget at Fig. 8's rate (the tasks' budgets and the ``fig8`` marker).
* Ranging heuristics: :func:`range_gain` and :func:`direction_weights`, the greedy
  heuristics' per-direction model of the CAUV's variance.

The policy-side functions take a ``spec`` with the attributes of
:class:`agents.base.PolicySpec`; nothing here imports :mod:`agents`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numba.extending import register_jitable

from estimators.validation import integer

__all__ = ["round_robin", "event_hold", "event_cost", "event_holds", "advance_holds",
           "EventSchedule", "BUDGET_EPS", "budget_used", "budget_committed", "event_fits",
           "fig8_budget", "shield_surfacing", "SurfacingEvents", "range_gain",
           "direction_weights", "shield_row", "weights_row", "pairwise_sum"]

#: slack of every budget comparison (vehicle-seconds): float rounding, never a real margin
BUDGET_EPS = 1e-6


# ------------------------------------------------------------------ ranging
def round_robin(k: np.ndarray, n: int, allowed: np.ndarray | None = None) -> np.ndarray:
    """(B,) range targets of slots ``k`` (B,): FAUV ``1 + k mod n``, or the next allowed one
    in the cycle (``allowed`` (B, n) bool; None: every FAUV); 0 (silence) if none is."""
    start = 1 + np.asarray(k, np.int64) % n
    if allowed is None:
        return start
    out, b = np.zeros(start.shape[0], np.int64), np.arange(start.shape[0])
    for j in range(n - 1, -1, -1):  # last assignment wins: scan backwards
        t = (start - 1 + j) % n  # 0-based candidate
        out = np.where(allowed[b, t], t + 1, out)
    return out


# ------------------------------------------------------------------ surfacing events
def event_hold(observation_time: float, ascent_time: float, acquisition_time: float = 0.0,
               dwell: int = 1) -> int:
    """Slots a surfacing event holds its command: the ascent and the GPS acquisition,
    then ``dwell`` slots at the surface."""
    return int(math.ceil((ascent_time + acquisition_time) / observation_time - 1e-9)) + int(dwell)


def event_cost(observation_time: float, ascent_time: float, acquisition_time: float,
               dive_time: float, dwell: int = 1) -> float:
    """Vehicle-seconds away from depth of one event, at most: the held slots plus the dive."""
    return event_hold(observation_time, ascent_time, acquisition_time, dwell) * observation_time \
        + dive_time


def event_holds(holds: np.ndarray | None, k: np.ndarray, n: int) -> np.ndarray:
    """The event hold counters (B, n) int64 for copies at slots ``k`` (B,): ``holds`` with
    the copies that start an episode (``k == 0``) cleared; zeros when ``holds`` is None or
    of another batch (a new batch size). Returns a new array."""
    B = k.shape[0]
    if holds is None or holds.shape != (B, n):
        return np.zeros((B, n), np.int64)
    return np.where((k == 0)[:, None], 0, holds)


def advance_holds(holds: np.ndarray, sent: np.ndarray | None = None) -> np.ndarray:
    """The hold counters (B, n) after a slot: every running event holds one slot less; with
    ``sent`` (B, n) bool (the surfacing commands that went out, after the shield), an event
    whose command was refused ends (its FAUV stays at depth, nothing more is owed)."""
    out = np.maximum(holds - 1, 0)
    if sent is None:
        return out
    return np.where((holds > 0) & ~sent, 0, out)


class EventSchedule:
    """Surfacing events at slots ``e * every`` (e = 1, 2, ..), each held for ``hold`` slots.

    Event e surfaces one FAUV: with ``pick="cyclic"`` FAUV ``1 + (e - 1) mod n``,
    with ``pick="random"`` the one the caller's ``draw`` gives when the event
    starts (kept for its hold window, per copy of a batch; :meth:`reset` forgets).
    """

    def __init__(self, n: int, every: int, hold: int, pick: str = "cyclic") -> None:
        self.every = integer("every", every, 1)
        self.hold = integer("hold", hold, 1)
        if pick not in ("cyclic", "random"):
            raise ValueError(f"pick must be 'cyclic' or 'random', got {pick!r}")
        self.n, self.pick = int(n), pick
        self.reset()

    def reset(self) -> None:
        self._pick = np.zeros(0, np.int64)

    def window(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(active, e): slot k lies in the hold window of event e (1-based, at slot e*every)."""
        e = k // self.every
        active = (e >= 1) & (k - e * self.every < self.hold)
        return active, e

    def commands(self, k: np.ndarray, draw: Callable[[int], np.ndarray] | None = None
                 ) -> np.ndarray:
        """(B, n) bool surfacing commands of slots ``k`` (B,) (FAUV i in column i - 1);
        random picks call ``draw(B)`` -> (B,) FAUVs 1..n in slots where an event starts."""
        active, e = self.window(k)
        B = active.shape[0]
        if self.pick == "cyclic":
            f = 1 + (np.maximum(e, 1) - 1) % self.n
        else:
            if self._pick.shape[0] != B:
                self._pick = np.ones(B, np.int64)
            start = active & (k == e * self.every)
            if start.any():
                self._pick = np.where(start, draw(B), self._pick)
            f = self._pick
        up = np.zeros((B, self.n), bool)
        b = np.nonzero(active)[0]
        up[b, f[b] - 1] = True
        return up


# ------------------------------------------------------------------ budget
def budget_used(spec: Any, obs: np.ndarray) -> np.ndarray:
    """(B,) vehicle-seconds spent so far (from the observation's budget feature)."""
    return spec.surfacing_budget * (1.0 - np.clip(spec.layout.budget_fraction(obs), 0.0, 1.0))


def budget_committed(spec: Any, obs: np.ndarray, busy: np.ndarray) -> np.ndarray:
    """(B,) :func:`budget_used` plus a ``dive_time`` owed by every ``busy`` (B, n) FAUV."""
    return budget_used(spec, obs) + spec.dive_time * busy.sum(axis=1)


def event_fits(spec: Any, obs: np.ndarray, busy: np.ndarray, event_cost: float,
               pace_events: float | None = None) -> np.ndarray:
    """(B,) whether a whole surfacing event of ``event_cost`` vehicle-seconds fits the
    budget beside what is spent and owed (:func:`budget_committed` of the ``busy`` (B, n)
    FAUVs); with ``pace_events``, also whether the spending stays within that many events
    of a linear schedule over the episode. All True for an unlimited budget."""
    if not math.isfinite(spec.surfacing_budget):
        return np.ones(obs.shape[0], bool)
    ok = budget_committed(spec, obs, busy) + event_cost <= spec.surfacing_budget + BUDGET_EPS
    if pace_events is not None:
        line = spec.surfacing_budget * (spec.layout.slot_index(obs) + 1) / spec.max_steps
        ok &= budget_used(spec, obs) + event_cost <= line + pace_events * event_cost
    return ok


def fig8_budget(observation_time: float, n_slots: int, ascent_time: float,
                acquisition_time: float, dive_time: float, interval: float = 100.0,
                dwell: int = 1) -> float:
    """Team vehicle-seconds away from depth at Fig. 8's rate: one FAUV surfacing event every
    ``interval`` s (slots ``0 < k < n_slots`` with ``k % every == 0``), each at most
    :func:`event_cost` (the ascent, the acquisition, ``dwell`` slots and a full dive: the
    bound the budget shield uses)."""
    every = max(1, int(round(interval / observation_time)))
    events = (int(n_slots) - 1) // every
    return float(events * event_cost(observation_time, ascent_time, acquisition_time,
                                     dive_time, dwell))


def shield_surfacing(obs: np.ndarray, actions: np.ndarray, spec: Any,
                     priority: np.ndarray | None = None) -> np.ndarray:
    """Drop surfacing commands that could overrun the team budget (returns a copy).

    Worst case of the plan "these commands for one slot, then everyone dives":
    a FAUV commanded up is away for at most ``observation_time`` this slot and
    then needs at most ``dive_time`` to get down; a FAUV away from depth
    (surfaced or in transit) needs at most ``dive_time``. Starting from
    :func:`budget_committed`, the commands are accepted in ``priority`` order
    (default: FAUVs already away first, then by index) while the committed
    seconds stay within ``surfacing_budget``. Since every later slot re-checks
    the same bound, the team's time away from depth never exceeds the budget.
    No-op for an unlimited budget.

    Parameters
    ----------
    obs : (B, D) flat observations.
    actions : (B, 1 + n) int MultiDiscrete actions.
    priority : (B, n) float, optional
        Larger first among the FAUVs commanded up.
    """
    budget = spec.surfacing_budget
    if not math.isfinite(budget):
        return actions
    lay = spec.layout
    a = np.array(actions, dtype=np.int64, copy=True)
    n = spec.n_fauvs
    away = lay.in_transit(obs) | lay.surfaced(obs)
    committed = budget_committed(spec, obs, away)
    if priority is None:
        priority = away.astype(float) * n + (n - np.arange(n))[None, :]
    prio = np.ascontiguousarray(np.broadcast_to(np.asarray(priority, float), away.shape))
    _shield_kernel(a, prio, np.ascontiguousarray(away), committed, spec.observation_time,
                   spec.dive_time, budget)
    return a


@njit(cache=True, nogil=True)
def _shield_kernel(a, priority, away, committed, observation_time, dive_time, budget):
    order = np.empty(a.shape[1] - 1, np.int64)
    for b in range(a.shape[0]):
        shield_row(a[b, 1:], priority[b], away[b], committed[b], observation_time, dive_time,
                   budget, order)


@njit(cache=True, nogil=True)
def shield_row(up, priority, away, committed, observation_time, dive_time, budget, order):
    """One copy of :func:`shield_surfacing`, in place: ``up`` (n,) int64 surfacing commands
    (1: up), ``priority`` (n,), ``away`` (n,) bool, ``committed`` the copy's
    :func:`budget_committed`; ``order`` (n,) int64 scratch. The commands are visited by
    ``priority``, largest first (equals: by index; NaN last), and a command is dropped when
    its slot and its dive would overrun ``budget``."""
    n = up.shape[0]
    for i in range(n):  # a stable insertion sort
        j = i
        while j > 0 and (priority[i] > priority[order[j - 1]] or (
                priority[order[j - 1]] != priority[order[j - 1]] and priority[i] == priority[i])):
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    for j in range(n):
        i = order[j]
        if up[i] == 1:
            extra = observation_time + (0.0 if away[i] else dive_time)
            if committed + extra <= budget + BUDGET_EPS:
                committed = committed + extra
            else:
                up[i] = 0


class SurfacingEvents:
    """Turn per-slot surfacing wishes into whole surfacing *events* (a stateful adapter).

    A FAUV commanded up for a single slot gets no GPS fix when the ascent
    takes longer than a slot (10 s vs 5 s with the env defaults): it only
    wastes budget. With this adapter a ``1`` for a FAUV at depth *starts an
    event*: the command is then held for the ascent plus ``dwell`` slots at
    the surface (:func:`event_hold`) and released (dive) afterwards; further
    ``1``\\ s are ignored until the FAUV is back at depth. An event starts only
    if all of it (:func:`event_cost`) fits the budget beside what is committed,
    and at most ``max_away`` FAUVs are away at once (0 = no limit). Per-copy
    state is cleared at slot 0.

    The learned policies act through it (training env and
    :class:`agents.training.ModelPolicy` alike); the CAUV's action passes
    through unchanged.
    """

    def __init__(self, spec: Any, dwell: int = 1, max_away: int = 1) -> None:
        self.spec = spec
        self.dwell = integer("dwell", dwell, 1)
        self.max_away = integer("max_away", max_away, 0, spec.n_fauvs) or spec.n_fauvs
        self.hold = spec.event_hold(self.dwell)
        self.event_cost = spec.event_cost(self.dwell)
        self.reset()

    def reset(self) -> None:
        self._left = np.zeros((0, self.spec.n_fauvs), np.int64)

    @property
    def holds_left(self) -> np.ndarray:
        """(B, n) slots each FAUV's running event still holds its command (0: none)."""
        return self._left

    def __call__(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(B, D) observations, (B, 1 + n) wishes -> (B, 1 + n) actions (a copy)."""
        s, lay = self.spec, self.spec.layout
        a = np.array(actions, dtype=np.int64, copy=True)
        B, n = a.shape[0], s.n_fauvs
        self._left = event_holds(self._left, lay.slot_index(obs), n)
        away = lay.in_transit(obs) | lay.surfaced(obs)
        holding = self._left > 0
        want = (a[:, 1:] == 1) & ~holding & ~away
        committed = budget_committed(s, obs, away | holding) \
            if math.isfinite(s.surfacing_budget) else np.full(B, -np.inf)
        room = self.max_away - (away | holding).sum(axis=1)
        for i in range(n):  # FAUVs in index order
            start = want[:, i] & (room > 0) & \
                (committed + self.event_cost <= s.surfacing_budget + BUDGET_EPS)
            self._left[start, i] = self.hold
            committed = committed + np.where(start, self.event_cost, 0.0)
            room = room - start
        up = self._left > 0
        a[:, 1:] = up
        # a command the shield refuses stays held: with at most one FAUV away and whole
        # events admitted only within the budget, the shield does not refuse one
        self._left = advance_holds(self._left)
        return shield_surfacing(obs, a, s, priority=up.astype(float))


# ------------------------------------------------------------------ ranging heuristics
@register_jitable
def range_gain(v: np.ndarray, f: np.ndarray, r_var: float) -> np.ndarray:
    """Variance removed along a direction by one range: v^2 / (v + f + R) (scalar Kalman;
    arrays, or scalars in a kernel)."""
    return v * v / (v + f + r_var)


def direction_weights(w: np.ndarray, v: np.ndarray, f: np.ndarray, r_var: float,
                      growth: float, started: np.ndarray, just: np.ndarray) -> np.ndarray:
    r"""The greedy heuristics' direction weights (B, n) after the last slot.

    The CAUV's variance along FAUV i's direction is :math:`w_i v_i`, with ``v`` (B, n)
    what the marginal covariances show (or (B, 1): one isotropic variance) and the weight
    :math:`w_i` what they do not: a range to FAUV i correlates the two vehicles, so the
    next range to it tells less. Over the last slot every direction gains the
    dead-reckoning ``growth`` (m^2), the direction of a range just delivered (``just``
    (B, n)) loses the scalar update :func:`range_gain` (FAUV variance ``f``), and the
    weights are renormalized to mean 1: relative to ``v`` per direction, or for an
    isotropic ``v`` the carried variances themselves (the same weights; the v0 heuristic's
    form, kept so that its decisions stay bit-identical). Copies that have not
    ``started`` (B, 1) keep ``w``. Returns a new array (:func:`weights_row` per copy).
    """
    out = np.empty(w.shape)
    _weights_kernel(np.ascontiguousarray(w, float), np.ascontiguousarray(v, float),
                    np.ascontiguousarray(np.broadcast_to(f, w.shape), float), float(r_var),
                    float(growth), np.ascontiguousarray(started[:, 0]),
                    np.ascontiguousarray(np.broadcast_to(just, w.shape)), out)
    return out


@njit(cache=True, nogil=True)
def _weights_kernel(w, v, f, r_var, growth, started, just, out):
    for b in range(w.shape[0]):
        weights_row(w[b], v[b], f[b], r_var, growth, started[b], just[b], out[b])


@njit(cache=True, nogil=True)
def weights_row(w, v, f, r_var, growth, started, just, out):
    """One copy of :func:`direction_weights` into ``out`` (n,): ``v`` (n,) or (1,)
    (isotropic), ``started`` a bool. The mean is numpy's (pairwise beyond 8 FAUVs)."""
    n = w.shape[0]
    if not started:
        out[:] = w
        return
    iso = v.shape[0] == 1
    for i in range(n):
        vi = v[0] if iso else v[i]
        vp = w[i] * vi + growth
        if just[i]:
            vp = vp - range_gain(vp, f[i], r_var)
        out[i] = vp if iso else vp / _maximum(vi, 1e-12)
    m = _maximum(pairwise_sum(out) / n, 1e-12)
    for i in range(n):
        out[i] = out[i] / m


@register_jitable
def _maximum(x, y):
    """np.maximum of two floats (NaN wins)."""
    return x if x >= y or x != x else y


@njit(cache=True, nogil=True)
def pairwise_sum(a):
    """numpy's sum of a contiguous float64 row (its pairwise summation, up to 128 items)."""
    n = a.shape[0]
    if n < 8:
        res = -0.0
        for i in range(n):
            res += a[i]
        return res
    r = a[:8].copy()
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[i]
        i += 1
    return res
