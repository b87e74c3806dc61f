"""Behaviour of the coopnav parallel env: seeding, observations, masks, rewards, episodes."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from coopnav_env import parallel_env
from coopnav_env.bench import random_actions as bench_actions
from coopnav_env.observation import POS_SCALE, RANGE_SCALE, TIME_SCALE
from estimators import available

ESTIMATORS = [n for n in ("prediction", "alg1", "alg2", "cekf", "ci") if n in available()]
AGENTS = ["cauv", "fauv_1", "fauv_2", "fauv_3"]


def acts(cauv=0, f1=0, f2=0, f3=0):
    return {"cauv": cauv, "fauv_1": f1, "fauv_2": f2, "fauv_3": f3}


def random_actions(seed, steps):
    return [acts(*a) for a in bench_actions(steps, 1, 3, seed)[:, 0].tolist()]


def rollout(env, actions, seed=None):
    """Observations, rewards and infos of a reset followed by ``actions``."""
    obs, infos = env.reset(seed=seed)
    out = [(obs, None, infos)]
    for a in actions:
        if not env.agents:
            break
        obs, rew, _, _, infos = env.step(a)
        out.append((obs, rew, infos))
    return out


def assert_same(r1, r2):
    assert len(r1) == len(r2)
    for (o1, w1, i1), (o2, w2, i2) in zip(r1, r2, strict=True):
        assert w1 == w2
        for a in o1:
            np.testing.assert_array_equal(o1[a], o2[a])
            for k in i1[a]:
                np.testing.assert_array_equal(i1[a][k], i2[a][k])


# --------------------------------------------------------------------------- seeding
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_full_episode_bit_identical_for_same_seed(estimator):
    kw = dict(estimator=estimator, mission_time=200.0)
    actions = random_actions(0, 40)
    r1 = rollout(parallel_env(**kw), actions, seed=123)
    r2 = rollout(parallel_env(**kw), actions, seed=123)
    assert len(r1) == 41
    assert_same(r1, r2)
    r3 = rollout(parallel_env(**kw), actions, seed=124)
    assert r3[-1][1]["cauv"] != r1[-1][1]["cauv"]


def test_unseeded_reset_draws_from_env_rng():
    kw = dict(estimator="prediction", mission_time=50.0)
    actions = random_actions(1, 10)
    e1, e2 = parallel_env(**kw), parallel_env(**kw)
    a1 = rollout(e1, actions, seed=7)
    b1 = rollout(e2, actions, seed=7)
    a2 = rollout(e1, actions)  # seed drawn from the np_random seeded with 7
    b2 = rollout(e2, actions)
    assert_same(a1, b1)
    assert_same(a2, b2)
    assert a2[-1][1]["cauv"] != a1[-1][1]["cauv"]
    # a fresh unseeded env is random (and still works)
    c = rollout(parallel_env(**kw), actions)
    assert c[-1][1]["cauv"] != a1[-1][1]["cauv"]


def test_reset_seed_validated():
    env = parallel_env(estimator="prediction")
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer"):
        env.reset(seed=1.5)
    env.reset(seed=np.int64(3), options={"anything": 1})


# --------------------------------------------------------------------------- observations
def test_observations_are_the_estimators_beliefs():
    env = parallel_env(estimator="prediction", mission_time=100.0)
    obs, infos = env.reset(seed=3)
    for k, a in enumerate(random_actions(3, 15)):
        obs, _, _, _, infos = env.step(a)
        _, cov = env._core.est.beliefs()
        std = np.sqrt(cov[0, :, 0, 0] + cov[0, :, 1, 1])
        head = np.sqrt(cov[0, :, 2, 2])
        for v, ag in enumerate(AGENTS):
            o = obs[ag]
            assert env.observation_space(ag).contains(o)
            np.testing.assert_allclose(o[0], min(std[v] / POS_SCALE, 10), rtol=1e-6)
            np.testing.assert_allclose(o[1], min(head[v] / 0.1, 10), rtol=1e-6)
            assert infos[ag]["position_std_m"] == pytest.approx(std[v], rel=1e-12)
            np.testing.assert_allclose(o[6], 1 - (k + 1) / 20, rtol=1e-6)
            assert o[7] == 1.0  # unlimited budget
        # the truth-based diagnostics are consistent with the world
        assert infos["cauv"]["cauv_error_m"] == infos["fauv_2"]["cauv_error_m"]
    np.testing.assert_array_equal(env.state(), np.concatenate([obs[a] for a in AGENTS]))


def test_ranging_updates_the_cauv_table():
    env = parallel_env(estimator="prediction", mission_time=100.0)
    obs0, _ = env.reset(seed=11)
    obs, _, _, _, infos = env.step(acts(cauv=2))
    assert infos["cauv"]["range_delivered"] and infos["fauv_2"]["range_delivered"]
    assert not infos["fauv_1"]["range_delivered"]
    world = env._core.world
    true_d = np.linalg.norm(world.pose[0, 0, :2] - world.pose[0, 2, :2])
    c = obs["cauv"]
    table = c[8:].reshape(3, 3)
    # last range to FAUV 2: measured at the slot end minus the guard time (1 s); the
    # vehicles move < 1.2 m/s, the range noise std is 0.71 m
    assert abs(table[1, 2] * RANGE_SCALE - true_d) < 5.0
    assert table[0, 2] == 0 and table[2, 2] == 0  # never ranged
    assert table[1, 1] == 0.0 and table[0, 1] == pytest.approx(5.0 / TIME_SCALE)
    assert obs["fauv_2"][3] == 0.0 and obs["fauv_1"][3] == pytest.approx(5.0 / TIME_SCALE)
    assert c[3] == 0.0  # the CAUV took part in a range too
    obs, _, _, _, infos = env.step(acts(cauv=0))
    assert not infos["cauv"]["range_delivered"]
    assert obs["cauv"][8 + 3 + 1] == pytest.approx(5.0 / TIME_SCALE)


def test_surfacing_gives_gps_fixes():
    env = parallel_env(estimator="prediction", mission_time=200.0, surfacing_cost=0.02)
    env.reset(seed=2)
    for _ in range(10):  # 50 s at depth: the FAUV's uncertainty grows
        obs, *_ = env.step(acts())
    std_before = obs["fauv_1"][0]
    obs, rew, _, _, infos = env.step(acts(f1=1))  # ascent takes 10 s = 2 slots
    assert obs["fauv_1"][5] == 1.0 and obs["fauv_1"][4] == 0.0  # in transit
    assert infos["cauv"]["action_mask"].tolist() == [1, 0, 1, 1]  # cannot range it
    cauv_err = infos["cauv"]["cauv_error_m"]
    assert rew["cauv"] == pytest.approx(-cauv_err - 0.02 * 5.0, abs=1e-12)
    obs, rew, _, _, infos = env.step(acts(f1=1))
    assert obs["fauv_1"][4] == 1.0 and infos["fauv_1"]["surfaced"]
    obs, rew, _, _, infos = env.step(acts(f1=1))  # a full slot at the surface: 5 fixes
    assert obs["fauv_1"][2] == 0.0  # a fix at the slot end
    assert obs["fauv_1"][0] < std_before and obs["fauv_1"][0] * POS_SCALE < 1.5
    assert obs["fauv_2"][2] == pytest.approx(65.0 / TIME_SCALE)
    assert infos["cauv"]["action_mask"].tolist() == [1, 1, 1, 1]  # surfaced: rangeable
    obs, *_ = env.step(acts(f1=0))  # dive: in transit again
    assert obs["fauv_1"][5] == 1.0


# --------------------------------------------------------------------------- masks
def _twin(**kw):
    kw.setdefault("estimator", "prediction")
    kw.setdefault("mission_time", 100.0)
    a, b = parallel_env(**kw), parallel_env(**kw)
    a.reset(seed=21)
    b.reset(seed=21)
    return a, b


def test_masked_range_target_is_silence():
    a, b = _twin()
    for env in (a, b):
        env.step(acts(cauv=1, f3=1))  # FAUV 3 starts ascending
    oa, ra, _, _, ia = a.step(acts(cauv=3, f3=1))  # masked: FAUV 3 in transit
    ob, rb, _, _, ib = b.step(acts(cauv=0, f3=1))
    assert ia["cauv"]["invalid_action"] and not ib["cauv"]["invalid_action"]
    assert not ia["cauv"]["range_delivered"]
    assert ra == rb
    for ag in AGENTS:
        np.testing.assert_array_equal(oa[ag], ob[ag])
    # and the runs stay identical afterwards
    for _ in range(3):
        oa, ra, *_ = a.step(acts(cauv=2))
        ob, rb, *_ = b.step(acts(cauv=2))
        assert ra == rb


def test_surfacing_budget_masks_and_noop():
    a, b = _twin(surfacing_budget=20.0, surfacing_cost=0.1)
    for env in (a, b):
        obs, _, _, _, infos = env.step(acts(f1=1, f2=1))  # 2 vehicles x 5 s = 10 s used
    assert infos["fauv_1"]["action_mask"].tolist() == [1, 1]
    assert obs["fauv_1"][7] == pytest.approx(0.5)
    for env in (a, b):
        obs, _, _, _, infos = env.step(acts(f1=1, f2=1))  # 20 s used: budget exhausted
    assert obs["cauv"][7] == 0.0
    for ag in AGENTS[1:]:
        assert infos[ag]["action_mask"].tolist() == [1, 0]
    oa, ra, _, _, ia = a.step(acts(f1=1, f2=1))  # masked: treated as "stay at depth"
    ob, rb, _, _, ib = b.step(acts(f1=0, f2=0))
    assert ia["fauv_1"]["invalid_action"] and ia["fauv_2"]["invalid_action"]
    assert not ia["fauv_3"]["invalid_action"] and not ib["fauv_1"]["invalid_action"]
    assert ra == rb
    for ag in AGENTS:
        np.testing.assert_array_equal(oa[ag], ob[ag])


def test_masks_in_observation_match_infos():
    env = parallel_env(estimator="prediction", action_masks="observation", mission_time=50.0)
    obs, infos = env.reset(seed=0)
    for a in [acts(f2=1), acts(f2=1, cauv=2), acts(cauv=1)]:
        obs, _, _, _, infos = env.step(a)
        for ag in AGENTS:
            np.testing.assert_array_equal(obs[ag]["action_mask"], infos[ag]["action_mask"])
            assert obs[ag]["action_mask"].dtype == np.int8
            assert env.observation_space(ag).contains(obs[ag])
    assert obs["cauv"]["action_mask"].tolist() == [1, 1, 0, 1]


# --------------------------------------------------------------------------- rewards
def test_reward_error_mode_and_scale():
    env = parallel_env(estimator="prediction", mission_time=100.0, surfacing_cost=0.03)
    env.reset(seed=4)
    for a in random_actions(4, 20):
        _, rew, _, _, infos = env.step(a)
        assert len(set(rew.values())) == 1 and isinstance(rew["cauv"], float)
        core = env._core
        s = float(core.surface_seconds[0].sum())
        assert rew["fauv_2"] == pytest.approx(-infos["cauv"]["cauv_error_m"] - 0.03 * s,
                                              abs=1e-12)


def test_team_reward_and_uncertainty_mode():
    actions = random_actions(6, 15)
    env = parallel_env(estimator="prediction", mission_time=100.0, team_reward=True,
                       surfacing_cost=0.0)
    env.reset(seed=6)
    for a in actions:
        _, rew, _, _, infos = env.step(a)
        team = np.mean([infos[ag]["position_error_m"] for ag in AGENTS])
        assert rew["cauv"] == pytest.approx(-team, abs=1e-12)
    env = parallel_env(estimator="prediction", mission_time=100.0, reward_mode="uncertainty",
                       surfacing_cost=0.0)
    env.reset(seed=6)
    for a in actions:
        _, rew, _, _, infos = env.step(a)
        assert rew["cauv"] == pytest.approx(-infos["cauv"]["position_std_m"], abs=1e-12)
        assert rew["cauv"] != pytest.approx(-infos["cauv"]["cauv_error_m"])


def test_surfacing_cost_is_per_vehicle_second():
    actions = [acts(f1=1, f2=1)] * 6 + [acts()] * 4
    r0 = rollout(parallel_env(estimator="prediction", mission_time=100.0, surfacing_cost=0.0),
                 actions, seed=8)
    r1 = rollout(parallel_env(estimator="prediction", mission_time=100.0, surfacing_cost=0.5),
                 actions, seed=8)
    diffs = [w0["cauv"] - w1["cauv"] for (_, w0, _), (_, w1, _) in zip(r0[1:], r1[1:],
                                                                       strict=True)]
    # 2 vehicles away from depth for the whole slot while commanded up (5 s each) ...
    np.testing.assert_allclose(diffs[:6], 0.5 * 10.0, atol=1e-12)
    # ... and while diving back (10 s dive: 2 slots; the world counts the 0.1 s step in
    # which depth is reached as at depth), then nothing
    assert diffs[6] == pytest.approx(0.5 * 10.0, abs=1e-12)
    assert diffs[7] == pytest.approx(0.5 * 2 * 4.9, abs=1e-9)
    np.testing.assert_allclose(diffs[8:], 0.0, atol=1e-12)


# --------------------------------------------------------------------------- episodes
def test_truncation_at_mission_end():
    env = parallel_env(estimator="prediction")
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, terms, truncs, _ = env.step(acts(cauv=1 + steps % 3))
        steps += 1
        assert not any(terms.values())
        if env.agents:
            assert not any(truncs.values())
    assert steps == 120
    assert all(truncs.values()) and set(truncs) == set(AGENTS)


def test_non_finite_belief_raises():
    env = parallel_env(estimator="prediction", mission_time=50.0)
    env.reset(seed=0)
    env._core.est.cov[0, 1] = np.nan
    with pytest.raises(FloatingPointError, match="non-finite"):
        env.step(acts())


# --------------------------------------------------------------------------- rendering
def test_render_rgb_array_frames():
    env = parallel_env(estimator="prediction", render_mode="rgb_array", mission_time=50.0)
    env.reset(seed=0)
    f0 = env.render()
    assert f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    env.step(acts(cauv=1, f2=1))
    env.step(acts(cauv=3, f2=1))
    f1 = env.render()
    assert f1.shape == f0.shape and not np.array_equal(f0, f1)
    env.close()


def test_render_legend_does_not_cover_the_axes():
    """The legend sits below the plot: no part of it overlaps the tracks' axes."""
    from coopnav_env.render import Renderer

    env = parallel_env(estimator="prediction", render_mode="rgb_array", mission_time=50.0)
    env.reset(seed=0)
    env.step(acts(cauv=1))
    img = env.render()
    r = env._renderer.renderer
    assert isinstance(r, Renderer)
    ax = r.figure.axes[0]
    leg = ax.get_legend()
    assert leg is not None and img.shape[2] == 3
    a = ax.get_window_extent()
    b = leg.get_window_extent()
    assert b.y1 <= a.y0 or b.x0 >= a.x1 or b.x1 <= a.x0 or b.y0 >= a.y1
    env.close()


def test_render_human_without_display_and_no_mode():
    env = parallel_env(estimator="prediction", render_mode="human", mission_time=50.0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        env.reset(seed=0)
        assert env.render() is None
        env.step(acts(cauv=1))
    import matplotlib

    if matplotlib.get_backend().lower() == "agg":
        assert any("off-screen" in str(x.message) for x in w)
    env.close()
    env = parallel_env(estimator="prediction")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render\\(\\) called without a render_mode"):
        assert env.render() is None
