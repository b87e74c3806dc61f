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

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopnav_env.rng import DrawBuffer, KeyedDraws
from coopnav_env.schedules import SurfacingEvents, event_fits
from coopnav_env.views import BeliefView, PrivilegedView
from coopnav_env.world import World
from estimators.validation import integer, number

from .base import Policy, check_surfacing_rule, shield_surfacing

__all__ = ["GeometricGreedy", "LookaheadPlanner", "PrivilegedReference", "PlannerDecision"]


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


@dataclass(frozen=True, eq=False)
class PlannerDecision:
    """The candidates of the planner's last decision and their scores (flat over copies).

    Candidate ``c`` belongs to copy ``copy[c]`` (ascending; each copy's candidates in
    order: range targets by the greedy gain, then for each the surfacing starts, "none"
    first) and is the first decision (``target[c]``, ``start[c]``: 0 for no event, i
    for FAUV i's). ``score[c]`` is its mean cost over the samples (lower is better);
    NaN where the copy had one candidate only (nothing to decide: not simulated).
    Per copy: ``chosen`` (B,) the index of its choice in the flat arrays, ``horizon``
    (B,) the slots simulated (0: not simulated) and ``weighs_surfacing`` (B,) whether
    this slot was one where it may weigh starting an event (every ``surface_stride``
    slots of its own episode).
    """

    copy: np.ndarray
    target: np.ndarray
    start: np.ndarray
    score: np.ndarray
    chosen: np.ndarray
    horizon: np.ndarray
    weighs_surfacing: np.ndarray

    def padded(self, fill: float = np.inf) -> dict[str, np.ndarray]:
        """``target``, ``start`` and ``score`` as (B, K) arrays, K the largest candidate
        count of a copy; the missing entries are -1, -1 and ``fill``."""
        B = len(self.chosen)
        counts = np.bincount(self.copy, minlength=B)
        pos = np.arange(len(self.copy)) - np.repeat(np.cumsum(counts) - counts, counts)
        K = int(counts.max()) if B else 0
        out = {"target": np.full((B, K), -1, np.int64), "start": np.full((B, K), -1, np.int64),
               "score": np.full((B, K), fill)}
        for name in out:
            out[name][self.copy, pos] = getattr(self, name)
        return out


class LookaheadPlanner(GeometricGreedy):
    """Rollout planner in belief space (module docstring).

    Parameters
    ----------
    env : the env or its config (v1 observations)
    horizon : int, optional
        Slots simulated per candidate when a copy weighs starting a surfacing event
        (default: one event plus 4 slots, at least 6).
    samples : int
        Imagined futures per candidate (shared by all candidates of a copy). With the
        belief cost 2 are enough: on Spread-v1 (training seeds 0..29) 4 samples gave
        -10.7 % against greedy, 2 samples -9.7 %, at half the cost.
    targets : int
        Range targets considered (the best by the greedy gain).
    surface_options : int
        Surfacing events considered besides "none" (the best by the greedy priority).
    terminal_weight : float
        Weight of the team's mean position std at the horizon end, per slot of the
        episode left after the horizon (capped at the horizon).
    range_horizon : int
        Slots simulated for a copy that compares range targets only (no event may start
        this slot): ranging pays off within a few slots.
    surface_stride : int, optional
        Surfacing events are considered every this many slots of a copy's episode
        (default: a third of an event's held slots, at least 1); in between only range
        targets.
    cost : "belief" or "error"
        What a rollout scores per slot: the CAUV's belief position std
        sqrt(P_xx + P_yy) at the slot end (``belief``, the default: the filter's
        expected error, far less noisy than one sampled future's) or its error
        against the imagined truth over the slot (``error``).
    seed : int
        The planner's own seed: with each copy's episode key and slot it keys the
        imagined futures (never the episode's streams, never the batch).
    **greedy : the :class:`GeometricGreedy` parameters of the rollout policy.
    """

    name = "planner"
    needs_view = True
    #: compatibility for drivers written before the views (``agents.training``): the
    #: planner can be driven with :meth:`act_core` (it builds the view itself)
    uses_core = True
    default_cost = "belief"

    def __init__(self, env: Any, horizon: int | None = None, samples: int = 2,
                 targets: int = 3, surface_options: int = 2, terminal_weight: float = 0.2,
                 range_horizon: int = 3, surface_stride: int | None = None,
                 cost: str | None = None, seed: int = 0, **greedy: Any) -> None:
        self.seed = integer("seed", seed, 0)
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
        self.decision_seconds = 0.0
        self.decisions = 0
        self.simulated_slots = 0
        self._plan = None
        self._rollout = None
        self._draws = KeyedDraws()
        self._keys: dict[tuple[int, int], np.ndarray] = {}
        self._last: PlannerDecision | None = None

    def reset(self, seed: int | None = None) -> None:
        """Clear the per-copy state (``seed``, if given, becomes the planner's seed)."""
        super().reset(seed)
        if seed is not None:
            self.seed = integer("seed", seed, 0)
            self._keys = {}
        self._last = None

    # ------------------------------------------------------------------ the search
    def act_view(self, view: BeliefView) -> np.ndarray:
        """Actions (B, 1 + n) for the copies of ``view``: the candidate with the lowest
        mean imagined cost (module docstring)."""
        t0 = time.perf_counter()
        obs = view.obs
        self._state(obs)
        B = obs.shape[0]
        self.gains(obs)  # advance the greedy's weights by this slot
        tg, tv = self._candidate_targets(obs)  # (B, Kt) targets, which are candidates
        weigh = view.slot % self.surface_stride == 0
        sf, sv = self._candidate_starts(obs, weigh)  # (B, Ks) starts (0 first)
        cb, ct, cs = np.nonzero(tv[:, :, None] & sv[:, None, :])  # ragged, (copy, t, s)
        cand_t, cand_s = tg[cb, ct], sf[cb, cs]
        counts = np.bincount(cb, minlength=B)
        horizon = np.where(sv[:, 1:].any(axis=1), self.horizon, self.range_horizon)
        horizon = np.where(counts > 1, np.minimum(horizon, self.spec.max_steps - view.slot), 0)
        score = np.full(len(cb), np.nan)
        sim = np.nonzero(horizon[cb] > 0)[0]
        if len(sim):
            score[sim] = self._scores(view, cb[sim], cand_t[sim], cand_s[sim], horizon)
        first = np.cumsum(counts) - counts
        dec = PlannerDecision(copy=cb, target=cand_t, start=cand_s, score=score,
                              chosen=first, horizon=horizon, weighs_surfacing=weigh)
        chosen = first + np.argmin(dec.padded(np.inf)["score"], axis=1) if len(sim) else first
        chosen = np.where(counts > 1, chosen, first)
        self._last = dec = dataclasses.replace(dec, chosen=chosen)
        a = np.zeros((B, 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = cand_t[chosen]
        a[:, 1:], self.holds = self.surfacing(obs, self.holds, start=cand_s[chosen])
        self.decisions += B
        self.decision_seconds += time.perf_counter() - t0
        return a

    def _scores(self, view: BeliefView, cb: np.ndarray, ct: np.ndarray, cs: np.ndarray,
                horizon: np.ndarray) -> np.ndarray:
        """Mean imagined cost of candidates (copy ``cb``, first target ``ct``, start
        ``cs``): one batched rollout of every (candidate, sample) per horizon and slot."""
        M = self.samples
        out = np.empty(len(cb))
        groups = view.slot[cb] * (self.horizon + 1) + horizon[cb]
        for g in np.unique(groups):
            ci = np.nonzero(groups == g)[0]
            out[ci] = self._rollouts(view, cb[ci], ct[ci], cs[ci], int(horizon[cb[ci[0]]]),
                                     int(view.slot[cb[ci[0]]])).reshape(len(ci), M).mean(1)
        return out

    def _rollouts(self, view: BeliefView, cb: np.ndarray, ct: np.ndarray, cs: np.ndarray,
                  H: int, slot: int) -> np.ndarray:
        """(C * M,) costs of candidates at one slot over H slots (rows (c, m))."""
        M = self.samples
        plan = self._plan_core(view.config)
        copies, inv = np.unique(cb, return_inverse=True)
        rows = np.repeat(cb, M)  # the copy of each imagined run
        group = np.repeat(inv * M, M) + np.tile(np.arange(M), len(cb))  # its (copy, sample)
        noise, z = self._noise(plan, view, copies, slot, H)
        truth, bias, current = self._start(view, copies, z)
        buffers = {k: DrawBuffer(v, group) for k, v in noise.items()}
        pick = lambda a: None if a is None else a[group]  # noqa: E731
        plan.restart_from(view.state.take(rows), truth[group], pick(bias), pick(current),
                          noise=buffers)
        rollout = self._rollout_policy()
        holds = self.holds[rows]
        rollout.w = self.w[rows]
        t_first, s_first = np.repeat(ct, M), np.repeat(cs, M)
        cost = np.zeros(len(rows))
        for h in range(H):
            o = plan.obs
            if h == 0:
                target = np.where(plan.cauv_mask[np.arange(plan.B), t_first] == 1, t_first, 0)
                up, holds = rollout.surfacing(o, holds, start=s_first)
            else:
                target = rollout.targets(o)
                up, holds = rollout.surfacing(o, holds)
            plan.step(target, up == 1)
            cost += plan.err[:, 0] if self.cost == "error" else plan.pos_std[:, 0]
        left = min(self.spec.max_steps - slot - H, H)  # 0 where the episode ends first
        if left > 0 and self.terminal_weight > 0:
            cost += self.terminal_weight * left * plan.pos_std.mean(axis=1)
        self.simulated_slots += len(rows) * H
        return cost

    # ------------------------------------------------------------------ parts
    def _noise(self, plan: Any, view: BeliefView, copies: np.ndarray, slot: int, H: int
               ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Every random number of the imagined futures of ``copies`` at ``slot``, per
        (copy, sample) group: the World's streams for H slots and the start draws ``z``
        (``truth`` (G, N, 3) normals; ``bias`` (G, N), ``current`` (G, 2) where the
        scenario draws them). Group (copy b, sample m) reads the Philox stream keyed by
        (planner seed, b's episode key) from counter (0, slot, m, 0): its own episode,
        slot and sample decide it, nothing else."""
        M, N = self.samples, plan.N
        demand = plan.world.noise_demand(slot * plan.cfg.slot_steps, H)
        (_, bias_std), (_, cur_std) = plan.world.priors()
        G = len(copies) * M
        noise = {k: np.empty((G, n, *shape), dtype) for k, (n, shape, _, dtype)
                 in demand.items()}
        z = {"truth": np.empty((G, N, 3))}
        if np.any(bias_std > 0):
            z["bias"] = np.empty((G, N))
        if cur_std > 0:
            z["current"] = np.empty((G, 2))
        keys = view.episode_key
        for i, b in enumerate(copies.tolist()):
            key = self._episode_key(keys[b])
            for m in range(M):
                gen = self._draws.at(key, (0, slot, m, 0))
                g = i * M + m
                for name in z:
                    gen.standard_normal(out=z[name][g])
                for name, (_, _, kind, dtype) in demand.items():
                    if kind == "normal":
                        gen.standard_normal(out=noise[name][g], dtype=dtype)
                    else:
                        gen.random(out=noise[name][g], dtype=dtype)
        return noise, z

    def _episode_key(self, key: np.ndarray) -> np.ndarray:
        k = (int(key[0]), int(key[1]))
        hit = self._keys.get(k)
        if hit is None:
            if len(self._keys) > 4096:
                self._keys.clear()
            hit = self._keys[k] = KeyedDraws.key(self.seed, *k)
        return hit

    def _start(self, view: BeliefView, copies: np.ndarray, z: dict[str, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Per (copy, sample) group: the imagined true poses (G, N, 3), drawn from the
        beliefs N(mean, P) per vehicle, and the gyro biases and current drawn from the
        scenario's priors (None: their means)."""
        M = self.samples
        mean = np.repeat(view.mean[copies], M, axis=0)
        cov = np.repeat(view.cov[copies], M, axis=0)
        L = np.linalg.cholesky(cov + 1e-12 * np.eye(3))
        truth = mean + (L * z["truth"][:, :, None, :]).sum(axis=-1)
        world = self._plan.world
        (b_mean, b_std), (c_mean, c_std) = world.priors()
        bias = b_mean + b_std * z["bias"] if "bias" in z else None
        current = c_mean + c_std * z["current"] if "current" in z else None
        return truth, bias, current

    def _candidate_targets(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, Kt) the best range targets by the greedy gain and which are candidates:
        those not in transit, or silence alone when every FAUV is (no duplicates)."""
        g = self.gains(obs, update=False)
        order = np.argsort(-g, axis=1, kind="stable")[:, :self.n_targets]
        ok = np.isfinite(np.take_along_axis(g, order, axis=1))
        tg = np.where(ok, order + 1, 0)
        none = ~ok.any(axis=1)
        ok[none, 0] = True
        return tg, ok

    def _candidate_starts(self, obs: np.ndarray, weigh: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        """(B, 1 + Ks) "none" then the best eligible events by the greedy priority, and
        which are candidates (only in the slots that weigh surfacing, ``weigh`` (B,))."""
        B = obs.shape[0]
        none = (np.zeros((B, 1), np.int64), np.ones((B, 1), bool))
        if self.surface_options == 0:
            return none
        cand, prio = self.eligible(obs, self.holds)
        order = np.argsort(-prio, axis=1, kind="stable")[:, :self.surface_options]
        ok = np.take_along_axis(cand, order, axis=1) & weigh[:, None]
        return (np.concatenate([none[0], order + 1], axis=1),
                np.concatenate([none[1], ok], axis=1))

    def _plan_core(self, config: Any) -> Any:
        """The planner's own Core (kept while the env config holds; any batch size)."""
        from coopnav_env.env import Core

        if self._plan is None or self._plan.config is not config:
            self._plan = Core(config, 1)
            self._plan.world = World(config.scenario, seeds=[np.random.SeedSequence(0)])
        return self._plan

    def _rollout_policy(self) -> GeometricGreedy:
        if self._rollout is None:
            self._rollout = GeometricGreedy(self.spec, threshold_m=self.threshold_m,
                                            max_away=self.max_away,
                                            pace_events=self.pace_events,
                                            los_weight=self.los_weight)
        return self._rollout

    # ------------------------------------------------------------------ the results
    def last_decision(self) -> PlannerDecision | None:
        """The candidates and scores of the last decision (None before any)."""
        return self._last

    def sync_events(self, events: SurfacingEvents | np.ndarray) -> None:
        """Set the planner's event holds (B, n: slots each FAUV's running event still
        holds its command) to those of the env's event tracker (a
        :class:`~coopnav_env.schedules.SurfacingEvents` or its ``holds_left``), e.g. when
        the events the env runs are another policy's (DAgger)."""
        h = events.holds_left if isinstance(events, SurfacingEvents) else events
        h = np.asarray(h)
        if h.ndim != 2 or h.shape[1] != self.spec.n_fauvs or h.dtype.kind not in "iu" \
                or (h.size and h.min() < 0):
            raise ValueError(f"event holds must be non-negative integers of shape (B, "
                             f"{self.spec.n_fauvs}), got {h.dtype} {h.shape}")
        self.holds = h.astype(np.int64)

    def start_values(self) -> tuple[np.ndarray, np.ndarray]:
        """From the last decision: (B, n) how much lower the best score of starting FAUV
        i's event is than the best score of starting none (positive: the start is better),
        and (B, n) whether that start was a candidate at all (else the value is 0)."""
        ls = self._last.padded(np.inf)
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
        """Whether the planner considers starting a surfacing event in slot ``steps`` of an
        episode (every ``surface_stride`` slots; in between it compares range targets
        only, and its surfacing command is no decision)."""
        return int(steps) % self.surface_stride == 0

    def decision_ms(self) -> float:
        """Mean compute time per decision (one copy, one slot), in ms."""
        return 1e3 * self.decision_seconds / max(self.decisions, 1)

    # ------------------------------------------------------------------ compatibility
    @property
    def last_scores(self) -> dict[str, np.ndarray]:
        """Compatibility (``agents.training``, to be removed): :meth:`last_decision` as
        (B, K) ``target``, ``start`` and ``score`` arrays (padding -1, -1, inf)."""
        return self._last.padded(np.inf)

    def act_core(self, core: Any) -> np.ndarray:
        """Compatibility (``agents.training``, to be removed): ``act`` on the view of an
        env :class:`~coopnav_env.env.Core` (the privileged view for the reference)."""
        return self.act(core.privileged_view() if self.privileged else core.belief_view())


class PrivilegedReference(LookaheadPlanner):
    """The look-ahead search from the episode's *true* state (module docstring).

    A reference, not a causal policy: it decides from a
    :class:`~coopnav_env.views.PrivilegedView` and reads the true poses, gyro biases
    and current of the episode now, never its future noise (its futures come from its
    own keyed streams).
    """

    name = "privileged"
    privileged = True
    #: it knows the true error now: score the imagined futures by the error itself
    default_cost = "error"

    def _start(self, view: PrivilegedView, copies: np.ndarray, z: dict[str, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        M = self.samples
        rep = lambda a: None if a is None else np.repeat(a[copies], M, axis=0)  # noqa: E731
        return rep(view.true_pose), rep(view.true_bias), rep(view.true_current)
