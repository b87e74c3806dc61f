"""The compiled greedy (:func:`agents.greedy.greedy_kernel`) and the budget shield's and
direction weights' row kernels make the decisions of their numpy reference, bit for bit.

The reference below is the numpy arithmetic the kernels replaced (the v1 greedy's gains,
eligible events and surfacing, :func:`coopnav_env.schedules.shield_surfacing` and
:func:`coopnav_env.schedules.direction_weights`): the kernels must reproduce it exactly,
since the planner's rollouts and the greedy policy's evaluations are compared bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.greedy import GeometricGreedy
from coopnav_env.env import Core, make_env_config
from coopnav_env.rng import run_seeds
from coopnav_env.schedules import (
    BUDGET_EPS,
    advance_holds,
    budget_committed,
    direction_weights,
    event_fits,
    pairwise_sum,
    range_gain,
    shield_surfacing,
)


# ------------------------------------------------------------------ the numpy reference
def ref_shield(obs, actions, spec, priority=None):
    budget = spec.surfacing_budget
    if not math.isfinite(budget):
        return actions
    lay = spec.layout
    a = np.array(actions, dtype=np.int64, copy=True)
    B, n = a.shape[0], spec.n_fauvs
    away = lay.in_transit(obs) | lay.surfaced(obs)
    committed = budget_committed(spec, obs, away)
    up = a[:, 1:] == 1
    if priority is None:
        priority = away.astype(float) * n + (n - np.arange(n))[None, :]
    order = np.argsort(-np.asarray(priority, float), axis=1, kind="stable")
    b = np.arange(B)
    for j in range(n):
        i = order[:, j]
        want = up[b, i]
        extra = spec.observation_time + np.where(away[b, i], 0.0, spec.dive_time)
        ok = want & (committed + extra <= budget + BUDGET_EPS)
        committed = committed + np.where(ok, extra, 0.0)
        a[b[want & ~ok], 1 + i[want & ~ok]] = 0
    return a


def ref_weights(w, v, f, r_var, growth, started, just):
    v_prev = w * v + np.where(started, growth, 0.0)
    v_post = np.where(just, v_prev - range_gain(v_prev, f, r_var), v_prev)
    rel = v_post if v.shape[1] == 1 else v_post / np.maximum(v, 1e-12)
    return np.where(started, rel / np.maximum(rel.mean(axis=1, keepdims=True), 1e-12), w)


class RefGreedy:
    """The numpy v1 greedy (its weights ``w`` and the policy's parameters)."""

    def __init__(self, pol: GeometricGreedy) -> None:
        self.p, self.w = pol, np.ones((0, pol.spec.n_fauvs))

    def gains(self, obs, update=True):
        p, lay, R, n = self.p, self.p.layout, self.p.spec.range_var, self.p.spec.n_fauvs
        x = lay.decode(obs, p._cols[:3 + 6 * n])
        sx, sy, rho = x[..., 0], x[..., 1], x[..., 2]
        rx, ry, fx, fy, fr, pd = (x[..., 3 + k * n:3 + (k + 1) * n] for k in range(6))
        d = np.maximum(np.hypot(rx, ry), 1e-9)
        ux, uy = rx / d, ry / d
        a = p.los_weight
        v_los = (ux * sx[:, None]) ** 2 + (uy * sy[:, None]) ** 2 \
            + 2 * ux * uy * (rho * sx * sy)[:, None]
        v = a * v_los + (1 - a) * 0.5 * (sx * sx + sy * sy)[:, None]
        f = a * ((ux * fx) ** 2 + (uy * fy) ** 2 + 2 * ux * uy * fr * fx * fy) \
            + (1 - a) * 0.5 * (fx * fx + fy * fy)
        if update:
            B = obs.shape[0]
            if self.w.shape[0] != B:
                self.w = np.ones((B, n))
            k = lay.slot_index(obs)
            self.w[k == 0] = 1.0
            started = (k > 0)[:, None]
            just = (lay.raw(obs, "cauv.fauv_{i}.time_since_contact") == 0.0) & started
            self.w = ref_weights(self.w, v, f, R, p.growth, started, just)
        v = self.w * v
        g = pd * v * v / (v + f + R)
        return np.where(lay.in_transit(obs), -np.inf, g)

    def targets(self, obs):
        g = self.gains(obs)
        best = np.argmax(g, axis=1)
        ok = np.isfinite(g[np.arange(obs.shape[0]), best])
        return np.where(ok, best + 1, 0)

    def eligible(self, obs, holds):
        p, lay = self.p, self.p.layout
        std = lay.own(obs, "position_std")
        away = lay.in_transit(obs) | lay.surfaced(obs)
        holding = holds > 0
        fits = event_fits(p.spec, obs, away | holding, p.event_cost, p.pace_events)
        cand = ~away & ~holding & (std > p.threshold_m) & fits[:, None]
        cand &= ((holding | away).sum(axis=1) < p.max_away)[:, None]
        return cand, np.where(cand, lay.table(obs, "p_deliver") * std, -np.inf)

    def surfacing(self, obs, holds, start=None):
        B, n = holds.shape
        if start is None:
            cand, prio = self.eligible(obs, holds)
            best = np.argmax(prio, axis=1)
            start = np.where(cand[np.arange(B), best], best + 1, 0)
        holds = holds.copy()
        b = np.nonzero(start > 0)[0]
        holds[b, start[b] - 1] = self.p.hold
        a = np.zeros((B, 1 + n), np.int64)
        a[:, 1:] = holds > 0
        a = ref_shield(obs, a, self.p.spec, priority=holds.astype(float))
        return a[:, 1:], advance_holds(holds, a[:, 1:] == 1)


# ------------------------------------------------------------------ observations
def _episodes(task: str, B: int = 6, slots: int = 40, **kw):
    """Observations of B copies driven by a jittered greedy (random targets and surfacing
    now and then, so that events, transits and budget limits all occur)."""
    cfg = make_env_config(task=task, **kw)
    core = Core(cfg, B)
    core.reset(run_seeds(11, B))
    pol = GeometricGreedy(cfg)
    rng = np.random.default_rng(5)
    out = [core.obs.copy()]
    for _ in range(min(slots, cfg.max_steps - 1)):
        a = pol.act_batch(core.obs)
        n = cfg.obs_spec.n
        jitter = rng.random(B) < 0.3
        a[jitter, 0] = rng.integers(0, n + 1, jitter.sum())
        a[:, 1:] |= rng.random((B, n)) < 0.05
        core.step(a[:, 0] * (core.cauv_mask[np.arange(B), a[:, 0]] == 1), a[:, 1:] == 1)
        out.append(core.obs.copy())
    return cfg, out


TASKS = ["coopnav/Paper-v1", "coopnav/LargeTeam-v1", "coopnav/Heterogeneous-v1",
         "coopnav/DeepSurfacing-v1"]


@pytest.mark.parametrize("task", TASKS)
def test_the_kernel_makes_the_numpy_greedys_decisions(task):
    cfg, frames = _episodes(task)
    pol = GeometricGreedy(cfg)
    ref = RefGreedy(pol)
    n = cfg.obs_spec.n
    rng = np.random.default_rng(3)
    holds = np.zeros((frames[0].shape[0], n), np.int64)
    started = 0
    for obs in frames:
        B = obs.shape[0]
        w_prev = pol.w.copy()
        if ref.w.shape[0] == B:  # the same weights through the episode, bit for bit
            np.testing.assert_array_equal(pol.gains(obs, update=False),
                                          ref.gains(obs, update=False))
        t_ref = ref.targets(obs)
        np.testing.assert_array_equal(pol.targets(obs), t_ref)
        np.testing.assert_array_equal(pol.w, ref.w)
        w_next = ref.w.copy()
        for h in (holds, rng.integers(0, 4, holds.shape) * (rng.random(holds.shape) < 0.2)):
            for got, want in zip(pol.eligible(obs, h), ref.eligible(obs, h)):
                np.testing.assert_array_equal(got, want)
        forced = rng.integers(0, n + 1, B)
        for got, want in zip(pol.surfacing(obs, holds, start=forced),
                             ref.surfacing(obs, holds, start=forced)):
            np.testing.assert_array_equal(got, want)
        up_ref, holds_ref = ref.surfacing(obs, holds)
        for got, want in zip(pol.surfacing(obs, holds), (up_ref, holds_ref)):
            np.testing.assert_array_equal(got, want)
        # the whole slot in one call: the targets, the weights and the greedy's own events
        pol.w = w_prev
        target, up = pol.slot(obs, holds)  # holds advanced in place
        np.testing.assert_array_equal(target, t_ref)
        np.testing.assert_array_equal(pol.w, w_next)
        np.testing.assert_array_equal(up, up_ref)
        np.testing.assert_array_equal(holds, holds_ref)
        started += int((holds_ref > 0).sum())
    assert started > 0  # events did start


def test_the_shield_kernel_drops_what_the_numpy_shield_drops():
    cfg, frames = _episodes("coopnav/Paper-v1", B=8)
    spec = GeometricGreedy(cfg).spec
    rng = np.random.default_rng(1)
    dropped = 0
    for obs in frames:
        B, n = obs.shape[0], spec.n_fauvs
        a = np.zeros((B, 1 + n), np.int64)
        a[:, 1:] = rng.random((B, n)) < 0.6
        for prio in (None, rng.integers(0, 3, (B, n)).astype(float),
                     np.where(rng.random((B, n)) < 0.2, np.nan, rng.random((B, n)))):
            out = shield_surfacing(obs, a, spec, priority=prio)
            np.testing.assert_array_equal(out, ref_shield(obs, a, spec, priority=prio))
            dropped += int((out != a).sum())
    assert dropped > 0


def test_the_weights_kernel_is_numpys_arithmetic():
    rng = np.random.default_rng(2)
    for n in (1, 3, 7, 8, 9, 17, 40):
        B = 12
        w = rng.random((B, n)) + 0.5
        f = rng.random((B, n))
        started = (rng.random(B) < 0.8)[:, None]
        just = (rng.random((B, n)) < 0.3) & started
        for v in (rng.random((B, n)) * 3, rng.random((B, 1)) * 3):
            np.testing.assert_array_equal(direction_weights(w, v, f, 0.5, 0.01, started, just),
                                          ref_weights(w, v, f, 0.5, 0.01, started, just))
        x = rng.standard_normal(n) * 10 ** rng.uniform(-3, 3, n)
        assert pairwise_sum(x) == np.add.reduce(x)


def test_state_of_another_batch_is_an_error_and_float64_observations_read_as_given():
    cfg, frames = _episodes("coopnav/Paper-v1", B=3, slots=3)
    obs, n = frames[-1], cfg.obs_spec.n
    pol = GeometricGreedy(cfg)
    with pytest.raises(ValueError):  # no weights of this batch to read (numpy's rule)
        pol.gains(obs, update=False)
    with pytest.raises(ValueError, match="holds"):
        pol.eligible(obs, np.zeros((2, n), np.int64))
    with pytest.raises(ValueError, match="start"):
        pol.surfacing(obs, np.zeros((3, n), np.int64), start=np.zeros(2, np.int64))
    ref, wide = RefGreedy(pol), GeometricGreedy(cfg)
    np.testing.assert_array_equal(wide.targets(obs.astype(np.float64)), ref.targets(obs))
    np.testing.assert_array_equal(wide.w, ref.w)
