r"""Geometry-aware greedy scheduling and belief-space look-ahead planners.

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

:class:`LookaheadPlanner` (``planner``) is a *rollout* planner in belief space.
Every slot, for each copy it scores candidate first decisions (the range target
and whether to start a surfacing event, jointly) by simulating ``samples``
imagined futures over ``horizon`` slots on a World of its own, with its own
random streams, continuing with the greedy policy after the first slot, and
keeps the decision with the lowest mean CAUV error over the horizon (plus a
terminal term on the team's uncertainty). Imagined truths are drawn from the
estimator beliefs, N(mean, P) per vehicle: the planner reads beliefs, the
contact table and the schedule state of the env (:meth:`coopnav_env.env.Core.snapshot`),
**never the truth**. The same ``samples`` futures are shared by every
candidate (common random numbers), so candidates are compared on equal
futures. Channel losses follow the task's delivery model (range-dependent
where the task has one). Cost per decision: ``candidates x samples x horizon``
simulated slots (``decision_ms`` in ``coopnav evaluate``).

**Batch dependence.** Unlike the env and the other policies, the search is not
independent of the batch it runs in: one generator draws the imagined truths of
every copy, the imagined worlds' streams run on from decision to decision, and a
batch weighs surfacing over the long horizon as soon as one of its copies may start
an event. The same episode therefore gets slightly different decisions in batches
of different sizes (on DeepSurfacing, 20-min episodes, per-episode CAUV errors
within 4 % of each other in batches of 1, 2 and 4). Results are reproducible for a
given batch size; the suite and the tables use batches of 100.

:class:`PrivilegedReference` (``privileged``) is the same search started from
the **true** state of the episode (poses and gyro biases), still averaging
over futures it samples itself: it never reads the episode's own future
noise. It measures what perfect knowledge of the present would be worth (a
reference for better sensors, not a target for causal policies).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from coopnav_env.schedules import event_fits
from estimators.validation import integer, number

from .base import Policy, check_surfacing_rule, shield_surfacing

__all__ = ["GeometricGreedy", "LookaheadPlanner", "PrivilegedReference"]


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


class LookaheadPlanner(GeometricGreedy):
    """Rollout planner in belief space (module docstring).

    Parameters
    ----------
    env : the env or its config (v1 observations)
    horizon : int, optional
        Slots simulated per candidate (default: one surfacing event plus 4 slots,
        at least 6).
    samples : int
        Imagined futures per candidate (shared by all candidates). With the belief
        cost 2 are enough: on Spread-v1 (training seeds 0..29) 4 samples gave -10.7 %
        against greedy, 2 samples -9.7 %, at half the cost.
    targets : int
        Range targets considered (the best by the greedy gain).
    surface_options : int
        Surfacing events considered besides "none" (the best by the greedy priority).
    terminal_weight : float
        Weight of the team's mean position std at the horizon end, per slot of the
        episode left after the horizon (capped at ``horizon``).
    range_horizon : int
        Slots simulated when only range targets are compared (no copy may start a
        surfacing event this slot): ranging pays off within a few slots.
    surface_stride : int, optional
        Surfacing events are considered every this many slots (default: a third of
        an event's held slots, at least 1); in between only range targets.
    cost : "belief" or "error"
        What a rollout scores per slot: the CAUV's belief position std
        sqrt(P_xx + P_yy) at the slot end (``belief``, the default: the filter's
        expected error, far less noisy than one sampled future's) or its error
        against the imagined truth over the slot (``error``).
    seed : int
        Seeds the planner's own streams (never the episode's).
    **greedy : the :class:`GeometricGreedy` parameters of the rollout policy.
    """

    name = "planner"
    #: decides from the env's beliefs (``act_core``), not from the observation alone
    uses_core = True
    source = "belief"
    default_cost = "belief"

    def __init__(self, env: Any, horizon: int | None = None, samples: int = 2,
                 targets: int = 3, surface_options: int = 2, terminal_weight: float = 0.2,
                 range_horizon: int = 3, surface_stride: int | None = None,
                 cost: str | None = None, seed: int = 0, **greedy: Any) -> None:
        self.seed = int(seed)
        super().__init__(env, **greedy)
        samples, targets = integer("samples", samples, 1), integer("targets", targets, 1)
        surface_options = integer("surface_options", surface_options, 0)
        if horizon is None:
            horizon = max(6, self.hold + int(math.ceil(self.spec.dive_time /
                                                       self.spec.observation_time)) + 4)
        horizon = integer("horizon (slots)", horizon, 1)
        terminal_weight = number("terminal_weight", terminal_weight, 0.0)
        if surface_stride is None:
            surface_stride = max(1, self.hold // 3)
        range_horizon = integer("range_horizon (slots)", range_horizon, 1)
        surface_stride = integer("surface_stride (slots)", surface_stride, 1)
        cost = self.default_cost if cost is None else cost
        if cost not in ("belief", "error"):
            raise ValueError(f"cost must be 'belief' or 'error', got {cost!r}")
        self.cost = cost
        self.horizon = horizon
        self.range_horizon = min(range_horizon, horizon)
        self.surface_stride = surface_stride
        self.samples = samples
        self.n_targets = min(targets, self.spec.n_fauvs)
        self.surface_options = min(surface_options, self.spec.n_fauvs)
        self.terminal_weight = float(terminal_weight)
        self._env_config = None
        self.decision_seconds = 0.0
        self.decisions = 0
        self.simulated_slots = 0

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._plan = None
        self._calls = 0
        self._rng = np.random.default_rng([self.seed, 0 if seed is None else int(seed)])

    # ------------------------------------------------------------------ the search
    def act_core(self, core: Any) -> np.ndarray:
        """Actions (B, 1 + n) for the copies of ``core`` (an env :class:`Core`)."""
        t0 = time.perf_counter()
        obs = core.obs
        self._state(obs)
        B, n = obs.shape[0], self.spec.n_fauvs
        snap = core.snapshot()
        truth = self._start_truth(core, snap)  # (B, M, N, 3)
        bias = self._start_bias(core)
        self.gains(obs)  # advance the greedy's weights by this slot
        tg = self._candidate_targets(obs)  # (B, Kt)
        sf = self._candidate_starts(obs)  # (B, Ks)
        if sf.shape[1] > 1 and core.steps % self.surface_stride:
            sf = sf[:, :1]  # surfacing is weighed every surface_stride slots
        horizon = self.horizon if sf.shape[1] > 1 else self.range_horizon
        Kt, Ks, M = tg.shape[1], sf.shape[1], self.samples
        K = Kt * Ks
        cand_t = np.repeat(tg, Ks, axis=1)  # (B, K)
        cand_s = np.tile(sf, (1, Kt))
        # imagined copies ordered (b, k, m); sample m shared by every candidate k
        idx = np.repeat(np.arange(B), K * M)
        plan = self._plan_core(core, B * K * M, M)
        tr = np.broadcast_to(truth[:, None], (B, K, M) + truth.shape[2:]).reshape(
            B * K * M, *truth.shape[2:])
        rep = lambda a: None if a is None else np.repeat(a, K * M, axis=0)
        plan.restart_from(snap.take(idx), tr, rep(bias), rep(self._start_current(core)))
        rollout = GeometricGreedy(plan.config, threshold_m=self.threshold_m,
                                  max_away=self.max_away, pace_events=self.pace_events,
                                  los_weight=self.los_weight)
        holds = np.repeat(self.holds, K * M, axis=0)
        rollout.w = np.repeat(self.w, K * M, axis=0)
        t_first = np.repeat(cand_t, M, axis=1).reshape(-1)
        s_first = np.repeat(cand_s, M, axis=1).reshape(-1)
        cost = np.zeros(B * K * M)
        steps = 0
        for h in range(horizon):
            if plan.truncated:
                break
            o = plan.obs
            if h == 0:
                target = np.where(plan.cauv_mask[np.arange(plan.B), t_first] == 1, t_first, 0)
                up, holds = rollout.surfacing(o, holds, start=s_first)
            else:
                target = rollout.targets(o)
                up, holds = rollout.surfacing(o, holds)
            plan.step(target, up == 1)
            cost += plan.err[:, 0] if self.cost == "error" else plan.pos_std[:, 0]
            steps += 1
        left = min(core.max_steps - core.steps - steps, horizon)
        if left > 0 and self.terminal_weight > 0:
            cost += self.terminal_weight * left * plan.pos_std.mean(axis=1)
        score = cost.reshape(B, K, M).mean(axis=2)
        #: the last decision's candidates and their scores (B, K) each: a student can
        #: learn the scores' differences, not only the winner (agents.training.distill)
        self.last_scores = {"target": cand_t, "start": cand_s, "score": score}
        best = np.argmin(score, axis=1)
        b = np.arange(B)
        a = np.zeros((B, 1 + n), np.int64)
        a[:, 0] = cand_t[b, best]
        a[:, 1:], self.holds = self.surfacing(obs, self.holds, start=cand_s[b, best])
        self.simulated_slots += B * K * M * steps
        self.decisions += B
        self.decision_seconds += time.perf_counter() - t0
        return a

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        raise ValueError(f"{type(self).__name__} decides from the env's beliefs: drive it "
                         f"with act_core(env core) (agents.evaluation.evaluate_policy does)")

    # ------------------------------------------------------------------ parts
    def _start_truth(self, core: Any, snap: Any) -> np.ndarray:
        """(B, M, N, 3) imagined true poses: N(mean, P) per vehicle (the beliefs)."""
        mean, cov = snap.mean, snap.cov
        B, N = mean.shape[:2]
        L = np.linalg.cholesky(cov + 1e-12 * np.eye(3))
        z = self._rng.standard_normal((B, self.samples, N, 3))
        return mean[:, None] + np.einsum("bnij,bmnj->bmni", L, z)

    def _start_bias(self, core: Any) -> np.ndarray | None:
        return None

    def _start_current(self, core: Any) -> np.ndarray | None:
        return None

    def _candidate_targets(self, obs: np.ndarray) -> np.ndarray:
        g = self.gains(obs, update=False)
        order = np.argsort(-g, axis=1, kind="stable")[:, :self.n_targets]
        ok = np.isfinite(np.take_along_axis(g, order, axis=1))
        return np.where(ok, order + 1, 0)

    def _candidate_starts(self, obs: np.ndarray) -> np.ndarray:
        cand, prio = self.eligible(obs, self.holds)
        if self.surface_options == 0 or not cand.any():
            return np.zeros((obs.shape[0], 1), np.int64)
        order = np.argsort(-prio, axis=1, kind="stable")[:, :self.surface_options]
        ok = np.take_along_axis(cand, order, axis=1)
        return np.concatenate([np.zeros((obs.shape[0], 1), np.int64),
                               np.where(ok, order + 1, 0)], axis=1)

    def _plan_core(self, core: Any, size: int, M: int) -> Any:
        """The planner's own Core of ``size`` copies (kept while the size holds)."""
        from coopnav_env.env import Core

        if self._plan is None or self._plan.B != size or self._plan.config is not core.config:
            plan = Core(core.config, size)
            self._calls += 1
            seeds = [np.random.SeedSequence([self.seed, self._calls], spawn_key=(i % M,))
                     for i in range(size)]
            plan.reset(seeds)
            self._plan = plan
        return self._plan

    def start_values(self) -> tuple[np.ndarray, np.ndarray]:
        """From the last decision: (B, n) how much lower the best score of starting FAUV
        i's event is than the best score of starting none (positive: the start is better),
        and (B, n) whether that start was a candidate at all (else the value is 0)."""
        ls = self.last_scores
        sc, st = ls["score"], ls["start"]
        B, n = sc.shape[0], self.spec.n_fauvs
        best = lambda m: np.where(m, sc, np.inf).min(axis=1)  # noqa: E731
        none = best(st == 0)
        value = np.zeros((B, n))
        cand = np.zeros((B, n), bool)
        for i in range(1, n + 1):
            m = st == i
            has = m.any(axis=1)
            cand[:, i - 1] = has
            value[has, i - 1] = (none - best(m))[has]
        return value, cand

    def weighs_surfacing(self, steps: int) -> bool:
        """Whether the planner considers starting a surfacing event in slot ``steps`` (every
        ``surface_stride`` slots; in between it compares range targets only, and its
        surfacing command is no decision)."""
        return int(steps) % self.surface_stride == 0

    def decision_ms(self) -> float:
        """Mean compute time per decision (one copy, one slot), in ms."""
        return 1e3 * self.decision_seconds / max(self.decisions, 1)


class PrivilegedReference(LookaheadPlanner):
    """The look-ahead search from the episode's *true* state (module docstring).

    A reference, not a causal policy: it reads the true poses and gyro biases
    of the episode now, never its future noise (its futures come from its own
    streams).
    """

    name = "privileged"
    source = "truth"
    #: it knows the true error now: score the imagined futures by the error itself
    default_cost = "error"

    def _start_truth(self, core: Any, snap: Any) -> np.ndarray:
        pose = core.world.pose  # privileged: the true poses now
        return np.repeat(pose[:, None], self.samples, axis=1)

    def _start_bias(self, core: Any) -> np.ndarray | None:
        return core.world.bias  # privileged: the true gyro biases

    def _start_current(self, core: Any) -> np.ndarray | None:
        return core.world.current  # privileged: the true ocean current (None: none)
