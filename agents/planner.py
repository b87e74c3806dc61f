r"""Belief-space look-ahead planners: the ``planner`` and the ``privileged`` reference.

:class:`LookaheadPlanner` (``planner``) is a *rollout* planner in belief space.
Every slot, for each copy it scores candidate first decisions (the range target
and whether to start a surfacing event, jointly) by simulating ``samples``
imagined futures over a horizon on a Core of its own, continuing with the greedy
policy (:class:`~agents.greedy.GeometricGreedy`) after the first slot, and
keeps the decision with the lowest mean cost over the horizon (the CAUV's belief
std per slot, plus a terminal term on the team's uncertainty). Imagined truths are
drawn from the estimator beliefs, N(mean, P) per vehicle: the planner decides from
a :class:`~coopnav_env.views.BeliefView` (beliefs, contact table, schedule state and
a value-type snapshot of the filters it branches from), **never the truth**. The
``samples`` futures of a copy are shared by all its candidates (common random
numbers), so candidates are compared on equal futures. Channel losses follow the
task's delivery model (range-dependent where the task has one).

**Candidates and horizons, per copy.** A copy's candidates are its best range
targets by the greedy gain (FAUVs in transit are no candidates; silence only when
every FAUV is) times the surfacing starts it may weigh: "none", and every
``surface_stride`` slots of its episode the best eligible events by the greedy
priority. There are no duplicates. A copy that may start an event weighs them over
``horizon`` slots; the others compare range targets over ``range_horizon`` slots;
a copy with a single candidate is not simulated at all. All (copy, candidate,
sample) imagined runs of one slot and horizon are one batch of the core's kernels.
Cost per decision: ``candidates x samples x horizon`` simulated slots of that copy
(``decision_ms`` in ``coopnav evaluate``; :meth:`LookaheadPlanner.last_decision`
shows the candidates and their scores).

**Batch independence.** Every random number of an imagined future (the start truth,
the gyro biases and current where the scenario draws them, the odometry, range,
channel and GPS noise) comes from a counter-based stream keyed by (planner seed,
the copy's episode key, slot, sample) (:class:`coopnav_env.rng.KeyedDraws`): it
never runs on from one decision to the next, and it does not depend on how many
copies or candidates share the batch. The episode key is opaque
(:func:`coopnav_env.rng.episode_keys`): it cannot recreate the episode's own
streams. An episode's decisions therefore depend on its seed and the planner's seed
alone: bit-identical alone or in any batch, at any place of an evaluation.

:class:`PrivilegedReference` (``privileged``) is the same search started from the
**true** state of the episode (poses, gyro biases and current, from a
:class:`~coopnav_env.views.PrivilegedView`), scoring the imagined futures by the
error itself and still averaging over futures it samples itself: it never reads the
episode's own future noise. It measures what perfect knowledge of the present would
be worth (a reference for better sensors, not a target for causal policies).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from coopnav_env.rng import DrawBuffer, KeyedDraws
from coopnav_env.views import BeliefView, PrivilegedView
from coopnav_env.world import World
from estimators.validation import integer, number

from .decisions import PlannerDecision, first_min, ranked_targets
from .greedy import GeometricGreedy

__all__ = ["GeometricGreedy", "LookaheadPlanner", "PrivilegedReference", "PlannerDecision"]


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
    search : "joint" or "staged"
        How range targets and surfacing starts are weighed where an event may start:
        ``joint`` (the default) compares every (target, start) pair over ``horizon`` slots;
        ``staged`` compares the targets (no event) over ``range_horizon`` slots, then the
        starts over ``horizon``: "none" with the best target, FAUV i's event with the best
        target other than FAUV i (it is about to leave depth); targets short + starts long
        rollouts instead of targets x starts long ones. On Heterogeneous-v1 (training
        seeds 0..99) ``joint`` was 11.6 +- 7.1 % lower in CAUV error than ``staged``
        (benchmarks/RESULTS.md). Where no event may start, both compare the targets over
        ``range_horizon``.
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
    default_cost = "belief"

    def __init__(self, env: Any, horizon: int | None = None, samples: int = 2,
                 targets: int = 3, surface_options: int = 2, terminal_weight: float = 0.2,
                 range_horizon: int = 3, surface_stride: int | None = None,
                 search: str = "joint", cost: str | None = None, seed: int = 0,
                 **greedy: Any) -> None:
        self.seed = integer("seed", seed, 0)
        super().__init__(env, **greedy)
        n = self.spec.n_fauvs
        self.samples = integer("samples", samples, 1)
        self.n_targets = min(integer("targets", targets, 1), n)
        self.surface_options = min(integer("surface_options", surface_options, 0), n)
        if horizon is None:
            horizon = max(6, self.hold + int(math.ceil(self.spec.dive_time /
                                                       self.spec.observation_time)) + 4)
        self.horizon = integer("horizon (slots)", horizon, 1)
        self.terminal_weight = float(number("terminal_weight", terminal_weight, 0.0))
        self.range_horizon = min(integer("range_horizon (slots)", range_horizon, 1),
                                 self.horizon)
        self.surface_stride = integer("surface_stride (slots)", max(1, self.hold // 3)
                                      if surface_stride is None else surface_stride, 1)
        self.cost = self.default_cost if cost is None else cost
        if self.cost not in ("belief", "error"):
            raise ValueError(f"cost must be 'belief' or 'error', got {cost!r}")
        if search not in ("staged", "joint"):
            raise ValueError(f"search must be 'staged' or 'joint', got {search!r}")
        self.search = search
        self.decision_seconds = 0.0
        self.decisions = 0
        self.simulated_slots = 0
        self._plan = None
        #: the greedy that continues every imagined future after its first slot
        self._rollout = GeometricGreedy(self.spec, threshold_m=self.threshold_m,
                                        max_away=self.max_away, pace_events=self.pace_events,
                                        los_weight=self.los_weight)
        self._draws = KeyedDraws()
        self._last: PlannerDecision | None = None

    def reset(self, seed: int | None = None) -> None:
        """Clear the per-copy state (``seed``, if given, becomes the planner's seed)."""
        super().reset(seed)
        if seed is not None:
            self.seed = integer("seed", seed, 0)
        self._last = None

    # ------------------------------------------------------------------ the search
    def act_view(self, view: BeliefView) -> np.ndarray:
        """Actions (B, 1 + n) for the copies of ``view``: the candidate with the lowest
        mean imagined cost (module docstring)."""
        t0 = time.perf_counter()
        obs = view.obs
        self._state(obs)
        B = obs.shape[0]
        # (B, Kt) targets, which are candidates (the gains advance the weights by this slot)
        tg, tv = self._candidate_targets(self.gains(obs))
        weigh = view.slot % self.surface_stride == 0
        sf, sv = self._candidate_starts(obs, weigh)  # (B, Ks) starts (0 first)
        left = self.spec.max_steps - view.slot
        starts = sv[:, 1:].any(axis=1)  # copies with an event to weigh
        none = lambda cb: np.zeros(len(cb), np.int64)  # noqa: E731
        if self.search == "joint":  # every (target, start) pair over the long horizon
            cb, ti = np.nonzero(tv & ~starts[:, None])
            parts = [self._stage(view, cb, tg[cb, ti], none(cb), 0, left)]
            cb, ti, si = np.nonzero(tv[:, :, None] & sv[:, None, :] & starts[:, None, None])
            parts.append(self._stage(view, cb, tg[cb, ti], sf[cb, si], 1, left))
        else:  # the targets with no event, then the starts with the best of them
            cb, ti = np.nonzero(tv)
            parts = [self._stage(view, cb, tg[cb, ti], none(cb), 0, left)]
            ranked = ranked_targets(parts[0], B)
            cb, si = np.nonzero(sv & starts[:, None])
            s = sf[cb, si]
            # an event goes with the best target other than the FAUV that starts it (it
            # is about to leave depth); "none" with the best target of all
            R = ranked[cb]
            ok = (R >= 0) & (R != s[:, None])
            t = np.where(ok.any(axis=1), R[np.arange(len(cb)), np.argmax(ok, axis=1)],
                         R[:, 0])
            parts.append(self._stage(view, cb, t, s, 1, left))
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        order = np.argsort(cat["copy"], kind="stable")
        cat = {k: v[order] for k, v in cat.items()}
        final = cat["stage"] == starts[cat["copy"]]  # the starts where weighed, else targets
        idx = np.nonzero(final)[0]
        chosen = idx[first_min(cat["copy"][idx], cat["score"][idx], B)]
        self._last = PlannerDecision(chosen=chosen, weighs_surfacing=weigh, **cat)
        a = np.zeros((B, 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = cat["target"][chosen]
        a[:, 1:], self.holds = self.surfacing(obs, self.holds, start=cat["start"][chosen])
        self.decisions += B
        self.decision_seconds += time.perf_counter() - t0
        return a

    def _stage(self, view: BeliefView, cb: np.ndarray, t: np.ndarray, s: np.ndarray,
               stage: int, left: np.ndarray) -> dict[str, np.ndarray]:
        """One comparison of candidates (copy ``cb`` ascending, target ``t``, start ``s``):
        scored over the range horizon (stage 0) or the long one (stage 1), capped by the
        slots ``left`` (B,), where a copy has more than one (else not simulated)."""
        horizon = self.horizon if stage else self.range_horizon
        counts = np.bincount(cb, minlength=view.batch)
        h = np.where(counts > 1, np.minimum(horizon, left), 0)[cb]
        score = np.full(len(cb), np.nan)
        # the mean imagined cost: one batched rollout of every (candidate, sample) per slot
        # and horizon
        groups = np.where(h > 0, view.slot[cb] * (self.horizon + 1) + h, -1)
        for g in np.unique(groups[h > 0]):
            ci = np.nonzero(groups == g)[0]
            score[ci] = self._rollouts(view, cb[ci], t[ci], s[ci], int(h[ci[0]]),
                                       int(view.slot[cb[ci[0]]])
                                       ).reshape(len(ci), self.samples).mean(1)
        return {"copy": cb, "target": t, "start": s, "stage": np.full(len(cb), stage),
                "horizon": h, "score": score}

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
        rollout = self._rollout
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
                target, up = rollout.slot(o, holds)
            plan.step(target, up == 1, observe=h < H - 1)  # the last slot: no decision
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
            key = KeyedDraws.episode_key(self.seed, keys[b])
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
        (b_mean, b_std), (c_mean, c_std) = self._plan.world.priors()
        bias = b_mean + b_std * z["bias"] if "bias" in z else None
        current = c_mean + c_std * z["current"] if "current" in z else None
        return truth, bias, current

    def _candidate_targets(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, Kt) the best range targets by the greedy gains ``g`` (B, n) and which are
        candidates: those not in transit, or silence alone when every FAUV is (no
        duplicates)."""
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
            self._plan = Core(config, 1, errors="cauv" if self.cost == "error" else False)
            self._plan.world = World(config.scenario, seeds=[np.random.SeedSequence(0)])
        return self._plan

    # ------------------------------------------------------------------ the results
    def last_decision(self) -> PlannerDecision | None:
        """The candidates and scores of the last decision (None before any)."""
        return self._last

    def decision_ms(self) -> float:
        """Mean compute time per decision (one copy, one slot), in ms."""
        return 1e3 * self.decision_seconds / max(self.decisions, 1)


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
