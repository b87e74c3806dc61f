"""Fixed schedules: the paper's experiments as policies (baselines for the learned ones).

All of them range the FAUVs **round robin**: in slot ``k`` the CAUV ranges
FAUV ``1 + k mod n``; if that FAUV is in transit (masked) the next one in the
cycle that is not, and silence if every FAUV is in transit. They differ in who
surfaces when:

``round_robin``  nobody surfaces (the paper's Table I setting).
``fig7``         FAUV 1 is always commanded to the surface (Fig. 7).
``fig8``         every ``interval`` s (100 s; slots k = 20, 40, ...) one FAUV
                 drawn at random (keyed by the policy's seed, the episode and the
                 event: the same in any batch) goes up for the
                 ascent plus one slot (3 slots with the env defaults, 1 with the
                 paper's instantaneous surfacing), then dives (Fig. 8).
``periodic``     every ``every`` slots the next FAUV in turn goes up for the
                 ascent plus ``dwell`` slots; ``every`` may come from a budget
                 per hour (:meth:`PeriodicSurfacing.from_budget`).

They are the policy face of :mod:`coopnav_env.schedules` (the World drives the
same round robin and Fig. 8 events), with the slot index read from the
observation (:meth:`coopnav_env.observation.ObservationSpec.slot_index`): correct
for single envs, batches and across the vector env's autoresets.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coopnav_env import schedules
from coopnav_env.schedules import EventSchedule, round_robin
from coopnav_env.views import BeliefView
from estimators.validation import integer, number

from .base import Policy, spec_of

__all__ = ["RoundRobin", "Fig7Schedule", "Fig8Schedule", "PeriodicSurfacing",
           "fig8_surface_seconds", "fig8_budget"]


class RoundRobin(Policy):
    """Table I: round-robin ranging, nobody surfaces."""

    name = "round_robin"

    def targets(self, obs: np.ndarray) -> np.ndarray:
        k = self.layout.slot_index(obs)
        return round_robin(k, self.spec.n_fauvs, ~self.layout.in_transit(obs))

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        a = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = self.targets(obs)
        return a


class Fig7Schedule(RoundRobin):
    """Fig. 7: round-robin ranging, FAUV ``surfaced`` (default 1) always at the surface."""

    name = "fig7"

    def __init__(self, env: Any, surfaced: int = 1) -> None:
        super().__init__(env)
        self.surfaced = integer("surfaced (a FAUV index)", surfaced, 1, self.spec.n_fauvs)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        a = super().act_batch(obs)
        a[:, self.surfaced] = 1
        return a


class _EventSurfacing(RoundRobin):
    """Round-robin ranging plus the surfacing events of a
    :class:`coopnav_env.schedules.EventSchedule` (k > 0, k % every == 0; ascent + dwell)."""

    pick = "cyclic"
    draw = None  # random picks: (B,) the FAUVs of events starting now

    def __init__(self, env: Any, every: int, dwell: int = 1) -> None:
        super().__init__(env)
        self.dwell = integer("dwell", dwell, 1)
        self.hold = self.spec.event_hold(self.dwell)
        self.events = EventSchedule(self.spec.n_fauvs, every, self.hold, self.pick)
        self.every = self.events.every

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        a = super().act_batch(obs)
        a[:, 1:] = self.events.commands(self.layout.slot_index(obs), self.draw)
        return a


class Fig8Schedule(_EventSurfacing):
    """Fig. 8: every ``interval`` s one random FAUV surfaces for one slot (plus the ascent).

    Parameters
    ----------
    env : the env (or its config)
    interval : float
        Seconds between surfacing events (default 100; a multiple of the slot).
    seed : int, optional
        The schedule's own seed (None: a fresh one). Given a
        :class:`~coopnav_env.views.BeliefView`, event e of an episode surfaces the FAUV
        drawn from the generator keyed by (seed, the episode's key, e): the same in any
        batch, at any place of an evaluation. Given observations only (no episode key)
        the picks come from one generator seeded with ``seed``, in call order (one
        single env's episodes are reproducible, a batch's depend on the batch).
        :meth:`reset` with a seed replaces it.
    """

    name = "fig8"
    stateful = True
    pick = "random"
    _keys: np.ndarray | None = None

    def __init__(self, env: Any, interval: float = 100.0, seed: int | None = 0) -> None:
        spec = spec_of(env)
        ratio = interval / spec.observation_time if isinstance(interval, (int, float)) else -1
        if not ratio >= 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"interval must be a positive multiple of observation_time="
                             f"{spec.observation_time:g} s, got {interval!r}")
        super().__init__(spec, every=int(round(ratio)), dwell=1)
        self.interval = float(interval)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Forget the running events; ``seed`` (if given) becomes the schedule's seed."""
        if seed is not None or not hasattr(self, "seed"):
            self.seed = int(np.random.SeedSequence().entropy) if seed is None else \
                integer("seed", seed, 0)
        self.rng = np.random.default_rng(self.seed)
        self.events.reset()

    def act_view(self, view: BeliefView) -> np.ndarray:
        self._keys = view.episode_key
        try:
            return super().act_view(view)
        finally:
            self._keys = None

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        self._event = self.layout.slot_index(obs) // self.every
        return super().act_batch(obs)

    def draw(self, B: int) -> np.ndarray:
        n = self.spec.n_fauvs
        if self._keys is None:  # observations only: one generator, in call order
            return self.rng.integers(1, n + 1, size=B)
        return np.array([np.random.default_rng([self.seed, int(k[0]), int(k[1]), int(e)])
                         .integers(1, n + 1) for k, e in zip(self._keys, self._event)],
                        np.int64)


class PeriodicSurfacing(_EventSurfacing):
    """Round-robin surfacing: every ``every`` slots the next FAUV goes up (ascent + dwell).

    Event e (at slot ``e * every``, e = 1, 2, ..) surfaces FAUV ``1 + (e - 1) mod n``.
    """

    name = "periodic"

    @classmethod
    def from_budget(cls, env: Any, surfacing_seconds_per_hour: float,
                    dwell: int = 1) -> PeriodicSurfacing:
        """Events spaced so the team spends about ``surfacing_seconds_per_hour``
        vehicle-seconds away from depth per hour (ascent, dwell and dive)."""
        spec = spec_of(env)
        number("surfacing_seconds_per_hour", surfacing_seconds_per_hour, 0.0, lo_open=True)
        hold = spec.event_hold(dwell)
        per_event = spec.event_cost(dwell)
        events_per_hour = surfacing_seconds_per_hour / per_event
        every = max(hold + int(math.ceil(spec.dive_time / spec.observation_time)),
                    int(round(3600.0 / spec.observation_time / events_per_hour)))
        return cls(spec, every=every, dwell=dwell)


def fig8_budget(env: Any, interval: float = 100.0) -> float:
    """The surfacing budget "as much as Fig. 8": its events times the worst-case cost
    of one event (ascent + one slot held, ``hold * observation_time``, plus a full
    ``dive_time``), the same bound the budget shield uses.

    125 s with the env defaults (5 events of 15 + 10 s); Fig. 8 itself measures
    124.5 s (:func:`fig8_surface_seconds`: the last sub-step of each dive is
    already at depth). A policy held to this budget by the shield spends at
    most 124.5 s in whole events; the evaluation reports the measured seconds.
    """
    s = spec_of(env)
    return schedules.fig8_budget(s.observation_time, s.max_steps, s.surface_time,
                                 s.acquisition_time, s.dive_time, interval)


def fig8_surface_seconds(env: Any, interval: float = 100.0) -> float:
    """Vehicle-seconds away from depth of one Fig. 8 episode, measured in the env.

    The schedule is deterministic in time (only *which* FAUV is random), so one
    episode with the cheap ``prediction`` estimator gives the exact figure
    (124.5 s with the env defaults: five events of 10 s ascent, 5 s at the
    surface and a 9.9 s dive, the last sub-step of the dive being at depth).
    This is the budget the other policies must not exceed.
    """
    from coopnav_env.vector_env import CoopNavVectorEnv

    spec = spec_of(env)
    venv = CoopNavVectorEnv(num_envs=1, estimator="prediction", n_fauvs=spec.n_fauvs,
                            observation_time=spec.observation_time,
                            mission_time=spec.max_steps * spec.observation_time,
                            gps__surface_time=spec.surface_time, gps__dive_time=spec.dive_time,
                            gps__period=spec.gps_period)
    pol = Fig8Schedule(venv, interval=interval, seed=0)
    obs, _ = venv.reset(seed=0)
    total = 0.0
    for _ in range(spec.max_steps):
        obs, _, _, _, info = venv.step(pol.act(obs))
        total += float(info.get("final_info", info)["surface_seconds"][0])
    return total
