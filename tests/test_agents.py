"""Policies: the interface, the fixed schedules, the budget shield and the greedy heuristic."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from agents import (
    Fig7Schedule,
    Fig8Schedule,
    InformationGreedy,
    PeriodicSurfacing,
    RoundRobin,
    SurfacingEvents,
    fig8_budget,
    fig8_surface_seconds,
    shield_surfacing,
    spec_of,
)
from agents.evaluation import evaluate_policy, make_policy
from coopnav_env import parallel_env
from coopnav_env.schedules import round_robin
from coopnav_env.vector_env import CoopNavVectorEnv
from coopnav_env.wrappers import SchedulingEnv

FAST = dict(estimator="prediction")


def rollout(policy, B=4, seed=0, **kw):
    """Actions (steps, B, 4), observations before each step and infos of one episode."""
    venv = CoopNavVectorEnv(num_envs=B, **{**FAST, **kw})
    obs, info = venv.reset(seed=seed)
    acts, obs_seq, infos = [], [], []
    for _ in range(venv.config.max_steps):
        a = policy.act(obs)
        obs_seq.append(obs.copy())
        acts.append(a)
        obs, _, _, trunc, info = venv.step(a)
        infos.append(info.get("final_info", info))
        if trunc.all():
            obs_seq.append(np.stack(info["final_obs"]))
    return np.array(acts), np.array(obs_seq), infos


# --------------------------------------------------------------------------- interface
def test_import_agents_does_not_import_torch():
    code = "import agents, agents.training, agents.evaluation, sys; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_one_interface_for_dict_flat_and_batch():
    env = parallel_env(estimator="prediction", mission_time=50.0)
    obs, _ = env.reset(seed=3)
    pol = InformationGreedy(env, threshold_m=0.0)
    flat = env.state()
    a_dict = pol.act(obs)
    pol.reset()
    a_flat = pol.act(flat)
    pol.reset()
    a_batch = pol.act(np.stack([flat, flat]))
    assert set(a_dict) == set(env.possible_agents)
    assert all(isinstance(v, int) for v in a_dict.values())
    assert a_flat.shape == (4,) and a_batch.shape == (2, 4) and a_flat.dtype == np.int64
    np.testing.assert_array_equal([a_dict[a] for a in env.possible_agents], a_flat)
    np.testing.assert_array_equal(a_batch[0], a_flat)
    obs, *_ = env.step(a_dict)  # the env accepts the dict
    # observation-mode dicts are unwrapped
    env2 = parallel_env(estimator="prediction", mission_time=50.0, action_masks="observation")
    obs2, _ = env2.reset(seed=3)
    assert RoundRobin(env2).act(obs2) == {"cauv": 1, "fauv_1": 0, "fauv_2": 0, "fauv_3": 0}


def test_bad_observations_raise():
    pol = RoundRobin(dict(estimator="prediction"))
    with pytest.raises(ValueError, match="41 features"):
        pol.act(np.zeros(40, np.float32))
    with pytest.raises(ValueError, match="missing fauv_3"):
        pol.act({"cauv": np.zeros(17), "fauv_1": np.zeros(8), "fauv_2": np.zeros(8)})
    with pytest.raises(ValueError, match="shape"):
        pol.act(np.zeros((2, 2, 41)))
    with pytest.raises(ValueError, match="PolicySpec, an EnvConfig"):
        RoundRobin(42)
    with pytest.raises(ValueError, match=r"surfaced \(a FAUV index\) must be an integer in \[1, 3"):
        Fig7Schedule(dict(estimator="prediction"), surfaced=4)
    with pytest.raises(ValueError, match="interval must be a positive multiple"):
        Fig8Schedule(dict(estimator="prediction"), interval=12.0)
    with pytest.raises(ValueError, match="policy must be one of"):
        make_policy("nope", dict(estimator="prediction"))


def test_slot_index_from_observation_across_autoreset():
    venv = CoopNavVectorEnv(num_envs=2, estimator="prediction", mission_time=30.0)  # 6 steps
    lay = venv.config.obs_spec
    obs, _ = venv.reset(seed=0)
    seen = []
    for _ in range(13):
        seen.append(lay.slot_index(obs)[0])
        obs, *_ = venv.step(np.zeros((2, 4), np.int64))
    assert seen == [0, 1, 2, 3, 4, 5] * 2 + [0]


def test_round_robin_skips_disallowed():
    allowed = np.array([[True, True, True], [False, True, True], [False, False, True],
                        [False, False, False]])
    np.testing.assert_array_equal(round_robin(np.zeros(4), 3, allowed), [1, 2, 3, 0])
    np.testing.assert_array_equal(round_robin(np.full(4, 5), 3, allowed), [3, 3, 3, 0])
    np.testing.assert_array_equal(round_robin(np.arange(5), 3), [1, 2, 3, 1, 2])


# --------------------------------------------------------------------------- schedules
def test_round_robin_cycles_and_never_surfaces():
    acts, _, infos = rollout(RoundRobin(dict(FAST)), B=3, mission_time=60.0)
    assert (acts[:, :, 1:] == 0).all()
    np.testing.assert_array_equal(acts[:, :, 0], (1 + np.arange(12) % 3)[:, None].repeat(3, 1))
    assert all((i["surface_seconds"] == 0).all() for i in infos)
    assert all(i["range_delivered"].all() for i in infos)


def test_round_robin_skips_a_fauv_in_transit():
    spec = spec_of(dict(FAST))
    lay = spec.layout
    obs = np.zeros((1, spec.obs_dim), np.float32)
    obs[0, lay.index("cauv.time_remaining")] = 1.0  # slot 0: target 1 is due
    obs[0, lay.index("fauv_1.in_transit")] = 1.0  # ... but FAUV 1 is in transit
    assert RoundRobin(spec).act(obs)[0, 0] == 2
    obs[0, lay.index("fauv_2.in_transit")] = obs[0, lay.index("fauv_3.in_transit")] = 1.0
    assert RoundRobin(spec).act(obs)[0, 0] == 0  # everyone in transit: silence


def test_fig7_keeps_fauv1_surfaced():
    acts, obs, infos = rollout(Fig7Schedule(dict(FAST)), B=2, mission_time=100.0)
    lay = spec_of(dict(FAST, mission_time=100.0)).layout
    assert (acts[:, :, 1] == 1).all() and (acts[:, :, 2:] == 0).all()
    surf = obs[1:, :, lay.index("fauv_1.surfaced")]  # at each slot end
    # the ascent takes gps.surface_time = 10 s = 2 slots, then FAUV 1 stays up
    assert (surf[:1] == 0).all() and (surf[1:] == 1).all()
    assert (obs[1:, :, lay.index("fauv_2.surfaced")] == 0).all()
    np.testing.assert_allclose(sum(i["surface_seconds"] for i in infos), 100.0)
    # the CAUV never targets FAUV 1 while it is in transit (slot 0 end = in transit)
    assert (acts[1, :, 0] != 1).all()


def test_fig8_surfaces_exactly_one_fauv_per_100_s():
    B = 16
    acts, obs, infos = rollout(Fig8Schedule(dict(FAST), seed=7), B=B, seed=1)
    lay = spec_of(dict(FAST)).layout
    up = acts[:, :, 1:]
    k = np.arange(120)
    window = (k >= 20) & ((k % 20) < 3)  # ascent (2 slots) + one slot at the surface
    assert (up[~window] == 0).all()
    assert (up[window].sum(axis=-1) == 1).all()  # exactly one FAUV per event
    for e in range(1, 6):
        sl = up[20 * e:20 * e + 3]
        assert (sl == sl[0]).all()  # the same FAUV for the whole window
    surf = obs[1:, :, lay.own_cols("surfaced")]  # surfaced at slot ends
    assert (surf.sum(axis=-1) <= 1).all()
    assert (surf[21::20].sum(axis=-1) == 1).all()  # at the surface at the end of the ascent
    # the same time away from depth in every episode: five events of 24.9 s
    total = sum(i["surface_seconds"] for i in infos)
    np.testing.assert_allclose(total, 124.5)
    assert fig8_surface_seconds(dict(FAST)) == pytest.approx(124.5)
    assert fig8_budget(dict(FAST)) == 125.0  # the shield's bound: 5 x (15 + 10)
    picks = np.argmax(up[20::20], axis=-1)  # (5, B)
    assert len(np.unique(picks)) == 3  # random: every FAUV gets picked somewhere
    acts2, _, _ = rollout(Fig8Schedule(dict(FAST), seed=7), B=B, seed=1)
    np.testing.assert_array_equal(acts, acts2)  # seeded
    acts3, _, _ = rollout(Fig8Schedule(dict(FAST), seed=8), B=B, seed=1)
    assert not np.array_equal(acts[:, :, 1:], acts3[:, :, 1:])


def test_fig8_with_instantaneous_surfacing_is_one_slot():
    kw = dict(FAST, gps__surface_time=0.0, gps__dive_time=0.0)
    acts, _, infos = rollout(Fig8Schedule(kw), B=2, **kw)
    up = acts[:, :, 1:].sum(axis=-1)
    np.testing.assert_array_equal(np.nonzero(up[:, 0])[0], [20, 40, 60, 80, 100])
    np.testing.assert_allclose(sum(i["surface_seconds"] for i in infos), 25.0)


def test_periodic_round_robin_surfacing_at_a_budget():
    kw = dict(FAST)
    pol = PeriodicSurfacing.from_budget(kw, surfacing_seconds_per_hour=900.0)
    # an event costs 3 slots + a 10 s dive = 25 s: 36 events per hour = every 20 slots
    assert pol.every == 20 and pol.hold == 3
    acts, _, infos = rollout(pol, B=2)
    starts = [k for k in range(120) if acts[k, 0, 1:].any() and not acts[k - 1, 0, 1:].any()]
    assert starts == [20, 40, 60, 80, 100]
    who = [int(np.argmax(acts[k, 0, 1:])) + 1 for k in starts]
    assert who == [1, 2, 3, 1, 2]
    # five events of 24.9 s (the first at 100 s): 900 s per hour of events after the first
    np.testing.assert_allclose(sum(i["surface_seconds"] for i in infos), 124.5)
    assert PeriodicSurfacing(kw, every=10, dwell=2).hold == 4
    with pytest.raises(ValueError, match="every must be an integer >= 1"):
        PeriodicSurfacing(kw, every=0)


# --------------------------------------------------------------------------- shield
def test_shield_keeps_random_surfacing_within_the_budget():
    class Random(RoundRobin):
        def __init__(self, env, p):
            super().__init__(env)
            self.p = p
            self.rng = np.random.default_rng(0)

        def act_batch(self, obs):
            a = super().act_batch(obs)
            a[:, 1:] = self.rng.random((obs.shape[0], 3)) < self.p
            return shield_surfacing(obs, a, self.spec)

    for budget in (30.0, 77.0, 124.5):
        for p in (0.1, 0.9):
            kw = dict(FAST, surfacing_budget=budget, mission_time=200.0)
            res = evaluate_policy(Random(kw, p), episodes=16, seed=5, env_kwargs=kw, n_envs=16)
            ss = res.per_episode["surfacing_seconds"]
            assert ss.max() <= budget + 1e-9
            assert ss.max() > budget - 40.0  # it does spend the budget
    # without the shield the env's mask alone lets the dives overrun the budget
    kw = dict(FAST, surfacing_budget=30.0, mission_time=200.0)

    class Unshielded(Random):
        def act_batch(self, obs):
            a = RoundRobin.act_batch(self, obs)
            a[:, 1:] = 1
            return a

    res = evaluate_policy(Unshielded(kw, 1.0), episodes=4, seed=5, env_kwargs=kw, n_envs=4)
    assert res.per_episode["surfacing_seconds"].min() > 30.0


def test_shield_on_hand_built_observations():
    spec = spec_of(dict(FAST, surfacing_budget=100.0))
    lay = spec.layout
    obs = np.zeros((3, spec.obs_dim), np.float32)
    obs[:, lay.index("cauv.time_remaining")] = 0.5
    left = lay.index("cauv.budget_remaining")
    obs[0, left] = 1.0  # nothing used: 2 new ascents cost 2 * (5 + 10) = 30 <= 100
    obs[1, left] = 0.2  # 80 used: one ascent (15) fits, a second does not
    obs[2, left] = 0.1  # 90 used, FAUV 3 at the surface (its dive: 10 reserved): nothing fits
    obs[2, lay.index("fauv_3.surfaced")] = 1.0
    a = np.array([[1, 1, 1, 0], [1, 1, 1, 0], [1, 1, 0, 1]])
    out = shield_surfacing(obs, a, spec)
    np.testing.assert_array_equal(out, [[1, 1, 1, 0], [1, 1, 0, 0], [1, 0, 0, 0]])
    assert out is not a and a[2, 3] == 1  # a copy
    np.testing.assert_array_equal(shield_surfacing(obs, a, spec_of(dict(FAST))), a)  # inf budget


# --------------------------------------------------------------------------- heuristic
def hand_obs(spec, cauv_std=1.0, fauv_std=(1.0, 1.0, 1.0), ages=(10.0, 10.0, 10.0),
             transit=(0, 0, 0), slot=10, budget=1.0):
    lay = spec.layout
    o = np.zeros((1, spec.obs_dim), np.float32)
    o[0, lay.index("cauv.position_std")] = cauv_std / 10
    o[0, lay.index("cauv.time_remaining")] = 1 - slot / spec.max_steps
    o[0, lay.index("cauv.budget_remaining")] = budget
    for i in range(spec.n_fauvs):
        o[0, lay.index(f"fauv_{i + 1}.position_std")] = fauv_std[i] / 10
        o[0, lay.index(f"fauv_{i + 1}.in_transit")] = transit[i]
        o[0, lay.index(f"fauv_{i + 1}.time_remaining")] = 1 - slot / spec.max_steps
        o[0, lay.index(f"fauv_{i + 1}.budget_remaining")] = budget
        o[0, lay.table_cols("time_since_contact")[i]] = ages[i] / 100
    return o


def test_greedy_ranges_the_most_informative_fauv():
    spec = spec_of(dict(FAST))
    pol = InformationGreedy(spec, threshold_m=100.0)
    # FAUV 2 just had GPS fixes: its small uncertainty makes its range the most informative
    assert pol.act(hand_obs(spec, fauv_std=(1.5, 0.3, 1.2)))[0, 0] == 2
    pol.reset()
    assert pol.act(hand_obs(spec, fauv_std=(1.5, 2.0, 1.2)))[0, 0] == 3
    pol.reset()
    # ... unless it is in transit (masked)
    assert pol.act(hand_obs(spec, fauv_std=(1.5, 0.3, 1.2), transit=(0, 1, 0)))[0, 0] == 3
    pol.reset()
    assert pol.act(hand_obs(spec, transit=(1, 1, 1)))[0, 0] == 0


def test_greedy_rotates_between_equal_fauvs():
    """A second range along the same direction tells little: the choice rotates."""
    venv = CoopNavVectorEnv(num_envs=1, estimator="alg2", mission_time=60.0)
    pol = InformationGreedy(venv, threshold_m=100.0)
    obs, _ = venv.reset(seed=2)
    targets = []
    for _ in range(12):
        a = pol.act(obs)
        targets.append(int(a[0, 0]))
        obs, *_ = venv.step(a)
    assert all(t1 != t2 for t1, t2 in zip(targets, targets[1:], strict=False))
    assert set(targets) == {1, 2, 3}


def test_greedy_surfaces_above_threshold_within_budget():
    spec = spec_of(dict(FAST, surfacing_budget=124.5))
    pol = InformationGreedy(spec, threshold_m=1.0, pace=False)
    a = pol.act(hand_obs(spec, fauv_std=(0.9, 1.4, 1.2)))
    np.testing.assert_array_equal(a[0, 1:], [0, 1, 0])  # the largest std above 1 m, one at a time
    pol.reset()
    a = pol.act(hand_obs(spec, fauv_std=(0.9, 1.4, 1.2), budget=0.05))  # 6 s left
    np.testing.assert_array_equal(a[0, 1:], [0, 0, 0])
    pol.reset()
    a = pol.act(hand_obs(spec, fauv_std=(0.5, 0.6, 0.7)))
    np.testing.assert_array_equal(a[0, 1:], [0, 0, 0])
    # pacing: in the first slot the budget line allows nothing yet
    paced = InformationGreedy(spec, threshold_m=1.0, pace=True, pace_events=0.0)
    assert paced.act(hand_obs(spec, fauv_std=(3.0, 3.0, 3.0), slot=0))[0, 1:].sum() == 0
    assert paced.act(hand_obs(spec, fauv_std=(3.0, 3.0, 3.0), slot=60))[0, 1:].sum() == 1


def test_greedy_in_the_env_holds_the_ascent_and_respects_the_budget():
    kw = dict(estimator="alg2", surfacing_budget=124.5)
    pol = InformationGreedy(kw)
    acts, obs, infos = rollout(pol, B=8, seed=11, **kw)
    total = sum(i["surface_seconds"] for i in infos)
    assert (total <= 124.5).all() and (total > 60).all()
    up = acts[:, :, 1:]
    assert (up.sum(axis=-1) <= 1).all()  # max_away = 1
    # every surfacing holds the command for the ascent and one slot at the surface
    for b in range(8):
        for i in range(3):
            u = np.concatenate([[0], up[:, b, i], [0]])
            starts = np.nonzero(np.diff(u) == 1)[0]
            ends = np.nonzero(np.diff(u) == -1)[0]
            assert ((ends - starts) == 3).all()


def test_greedy_in_parallel_env_episode():
    env = parallel_env(estimator="alg2", mission_time=100.0, surfacing_budget=50.0)
    pol = InformationGreedy(env, threshold_m=0.3)
    obs, _ = env.reset(seed=4)
    pol.reset()
    total = 0.0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(pol.act(obs))
        assert not any(i["invalid_action"] for i in infos.values())
        total += -rew["cauv"]
    assert math.isfinite(total)


def test_scheduling_env_single_flat_observations():
    env = SchedulingEnv(estimator="prediction", mission_time=50.0)
    obs, _ = env.reset(seed=0)
    pol = Fig8Schedule(env, interval=20.0)
    seen = []
    for _ in range(10):
        a = pol.act(obs)
        assert a.shape == (4,) and env.action_space.contains(a)
        seen.append(a[1:].sum())
        obs, *_ = env.step(a)
    assert seen == [0, 0, 0, 0, 1, 1, 1, 0, 1, 1]


# --------------------------------------------------------------------------- events
class Wish(RoundRobin):
    """Wishes every FAUV in ``who`` up in every slot."""

    def __init__(self, env, who, events):
        super().__init__(env)
        self.who = list(who)
        self.events = events

    def act_batch(self, obs):
        a = super().act_batch(obs)
        a[:, self.who] = 1
        return self.events(obs, a)


def test_surfacing_events_hold_the_ascent_and_wait_for_the_dive():
    kw = dict(FAST, mission_time=100.0)
    ev = SurfacingEvents(spec_of(kw))
    assert ev.hold == 3 and ev.event_cost == 25.0
    acts, obs, infos = rollout(Wish(kw, [1], ev), B=2, **kw)
    # up for the ascent + one slot, down while diving (2 slots), then the next event
    np.testing.assert_array_equal(acts[:, 0, 1], [1, 1, 1, 0, 0] * 4)
    assert (acts[:, :, 2:] == 0).all()
    # at most max_away = 1 FAUV away: the wishes of FAUV 2 wait for FAUV 1
    ev2 = SurfacingEvents(spec_of(kw))
    acts2, *_ = rollout(Wish(kw, [1, 2], ev2), B=1, **kw)
    assert (acts2[:, 0, 1:].sum(axis=-1) <= 1).all()
    assert acts2[:, 0, 2].sum() == 0  # FAUV 1 (first in index order) restarts every time
    both = SurfacingEvents(spec_of(kw), max_away=0)  # no limit: both go up
    acts3, *_ = rollout(Wish(kw, [1, 2], both), B=1, **kw)
    assert acts3[0, 0, 1] == acts3[0, 0, 2] == 1


def test_surfacing_events_start_only_if_the_whole_event_fits():
    kw = dict(FAST, mission_time=200.0, surfacing_budget=60.0)
    ev = SurfacingEvents(spec_of(kw))
    acts, obs, infos = rollout(Wish(kw, [3], ev), B=2, **kw)
    total = sum(i["surface_seconds"] for i in infos)
    # two whole events of 24.9 s fit in 60 s; a third (25 s bound) does not
    np.testing.assert_allclose(total, 2 * 24.9)
    up = acts[:, 0, 3]
    np.testing.assert_array_equal(np.nonzero(np.diff(np.r_[0, up]) == 1)[0], [0, 5])
    with pytest.raises(ValueError, match="dwell must be an integer >= 1"):
        SurfacingEvents(spec_of(kw), dwell=0)
