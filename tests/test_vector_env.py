"""The batched vector env and its SB3 adapter: same results as B single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from coopnav_env.vector_env import CoopNavVectorEnv
from coopnav_env.wrappers import SchedulingEnv
from estimators import available

ESTIMATORS = [n for n in ("prediction", "alg1", "alg2", "cekf", "ci") if n in available()]


def action_seq(B, steps, seed, surface=True):
    rng = np.random.default_rng(seed)
    a = np.zeros((steps, B, 4), np.int64)
    a[..., 0] = rng.integers(0, 4, (steps, B))
    if surface:
        a[..., 1:] = rng.integers(0, 2, (steps, B, 3))
    return a


def run_vector(venv, seed, actions):
    obs, _ = venv.reset(seed=seed)
    Os, R, T, F = [obs], [], [], []
    for a in actions:
        obs, rew, term, trunc, info = venv.step(a)
        assert not term.any()
        Os.append(obs)
        R.append(rew)
        T.append(trunc)
        F.append(info.get("final_obs"))
    return Os, R, T, F


def run_single(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    Os, R, T, F = [obs], [], [], []
    for a in actions:
        obs, rew, term, trunc, _ = env.step(a)
        F.append(obs if trunc else None)
        if trunc:
            obs, _ = env.reset()
        Os.append(obs)
        R.append(rew)
        T.append(trunc)
    return Os, R, T, F


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_vector_equals_single_envs_bit_identical_without_gps(estimator):
    """Two and a half episodes (autoreset twice); no surfacing: bit-identical."""
    seeds = [3, 17, 17, 99, 123456789]
    kw = dict(estimator=estimator, mission_time=40.0)  # 8 steps
    acts = action_seq(len(seeds), 20, 0, surface=False)
    acts[:, 2] = acts[:, 1]
    Os, R, T, F = run_vector(CoopNavVectorEnv(num_envs=len(seeds), **kw), seeds, acts)
    for b, s in enumerate(seeds):
        o, r, t, f = run_single(SchedulingEnv(**kw), s, acts[:, b])
        for k in range(len(o)):
            np.testing.assert_array_equal(Os[k][b], o[k])
        for k in range(len(r)):
            assert R[k][b] == r[k]
            assert T[k][b] == t[k]
            if t[k]:
                np.testing.assert_array_equal(F[k][b], f[k])
    assert sum(x.all() for x in T) == 2  # the copies end together
    # equal seeds give equal copies, different seeds different ones
    np.testing.assert_array_equal([r[1] for r in R], [r[2] for r in R])
    assert R[5][0] != R[5][1] and R[5][1] != R[5][3]


GPS_ESTIMATORS = [n for n in ("prediction", "alg1", "alg2", "cekf", "ci", "cona",
                                "cona_modified") if n in available()]


@pytest.mark.parametrize("estimator", GPS_ESTIMATORS)
def test_vector_equals_single_envs_with_gps(estimator):
    """With surfacing, copy b equals a single env seeded s_b bit for bit: a GPS fix in
    another copy does not split this copy's dead-reckoning window (Estimator.advance
    with ``runs``). Copies surface at different times (the fixes of one event cover
    some copies only), over an episode and a half."""
    seeds = [1, 2, 3, 4, 5]
    kw = dict(estimator=estimator, mission_time=60.0)
    acts = action_seq(len(seeds), 18, 1)
    acts[:, 4, 1:] = 0  # one copy never surfaces: every fix event is someone else's
    Os, R, T, F = run_vector(CoopNavVectorEnv(num_envs=len(seeds), **kw), seeds, acts)
    mixed = 0
    for b, s in enumerate(seeds):
        o, r, t, f = run_single(SchedulingEnv(**kw), s, acts[:, b])
        for k in range(len(o)):
            np.testing.assert_array_equal(Os[k][b], o[k])
        assert [x[b] for x in R] == r
        assert [bool(x[b]) for x in T] == t
    surfacing = acts[..., 1:].any(axis=2)  # (steps, B)
    mixed = int((surfacing.any(axis=1) & ~surfacing.all(axis=1)).sum())
    assert mixed >= 10  # most steps: some copies surface and others do not


def test_int_seed_convention_and_autoreset_infos():
    B = 3
    kw = dict(estimator="prediction", mission_time=20.0)  # 4 steps
    venv = CoopNavVectorEnv(num_envs=B, **kw)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, info = venv.reset(seed=10)
    assert obs.shape == (B, 41) and obs.dtype == np.float32
    assert venv.observation_space.contains(obs)
    assert info["action_mask"].shape == (B, 4 + 6)
    singles = [SchedulingEnv(**kw) for _ in range(B)]
    for b, e in enumerate(singles):
        np.testing.assert_array_equal(obs[b], e.reset(seed=10 + b)[0])
    a = np.array([[1, 1, 0, 0], [2, 0, 0, 0], [0, 0, 1, 1]])
    for _ in range(4):
        obs, rew, term, trunc, info = venv.step(a)
        assert rew.shape == (B,) and rew.dtype == np.float64
        single = [e.step(a[b]) for b, e in enumerate(singles)]
        np.testing.assert_allclose(rew, [s[1] for s in single], atol=1e-12)
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["_final_info"].all()
    for b, e in enumerate(singles):
        np.testing.assert_array_equal(info["final_obs"][b], single[b][0])
        assert info["final_info"]["cauv_error_m"][b] == pytest.approx(
            single[b][4]["cauv_error_m"], abs=1e-12)
        # the returned observation already belongs to the next episode
        np.testing.assert_array_equal(obs[b], e.reset()[0])
    assert (obs[:, 6] == 1.0).all()  # time remaining: a fresh episode
    np.testing.assert_array_equal(info["action_mask"][:, :4], 1)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((2, 4), np.int64), "shape \\(3, 4\\).*got shape \\(2, 4\\)"),
    (np.zeros((3, 4)), "got dtype float64"),
    (np.array([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 5, 0]]), "actions\\[2, 2\\] \\(fauv_2\\)"),
    (np.array([[0, 0, 0, 0], [9, 0, 0, 0], [0, 0, 0, 0]]), "actions\\[1, 0\\] \\(cauv\\) must "
                                                            "be in 0..3"),
    (np.array([[0, 0, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 0]]), "actions\\[1, 0\\]"),
])
def test_invalid_actions_raise_and_leave_env_usable(bad, match):
    kw = dict(estimator="prediction", mission_time=20.0)
    venv, ref = CoopNavVectorEnv(num_envs=3, **kw), CoopNavVectorEnv(num_envs=3, **kw)
    venv.reset(seed=0)
    ref.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        venv.step(bad)
    good = np.array([[1, 0, 0, 0], [2, 1, 0, 0], [3, 0, 0, 1]])
    o1, r1, *_ = venv.step(good)
    o2, r2, *_ = ref.step(good)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)


def test_bad_vector_arguments():
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        CoopNavVectorEnv(num_envs=0, estimator="prediction")
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        CoopNavVectorEnv(num_envs=2, estimator="prediction", render_mode="human")
    venv = CoopNavVectorEnv(num_envs=2, estimator="prediction")
    with pytest.raises(ValueError, match="seed must be None, a non-negative integer or a list "
                                         "of 2 seeds"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="seed\\[1\\] must be None or a non-negative integer"):
        venv.reset(seed=[1, -2])


def test_make_vec_and_render():
    venv = gym.make_vec("coopnav/Scheduling-v0", num_envs=2,
                        vectorization_mode="vector_entry_point", estimator="prediction",
                        mission_time=20.0, render_mode="rgb_array")
    assert isinstance(venv.unwrapped, CoopNavVectorEnv)
    venv.reset(seed=0)
    venv.step(np.array([[1, 0, 0, 0], [3, 0, 0, 0]]))
    (frame,) = venv.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    np.testing.assert_array_equal(venv.unwrapped.action_masks(),
                                  np.ones((2, 10), bool))
    venv.close()


# --------------------------------------------------------------------------- SB3
def test_sb3_vecenv_adapter():
    from stable_baselines3.common.vec_env import VecEnv

    from coopnav_env.vector_env import SB3VecEnv

    kw = dict(estimator="prediction", mission_time=20.0)
    venv = SB3VecEnv(num_envs=3, **kw)
    assert isinstance(venv, VecEnv) and venv.num_envs == 3
    assert venv.seed(5) == [5, 6, 7]
    obs = venv.reset()
    singles = [SchedulingEnv(**kw) for _ in range(3)]
    for b, e in enumerate(singles):
        np.testing.assert_array_equal(obs[b], e.reset(seed=5 + b)[0])
    a = np.array([[1, 0, 0, 0], [2, 1, 0, 0], [0, 0, 0, 1]])
    for _ in range(4):
        obs, rew, dones, infos = venv.step(a)
        assert rew.dtype == np.float32 and len(infos) == 3
        single = [e.step(a[b]) for b, e in enumerate(singles)]
        np.testing.assert_allclose(rew, [s[1] for s in single], rtol=1e-6)
    assert dones.all()
    for b in range(3):
        assert infos[b]["TimeLimit.truncated"] is True
        np.testing.assert_array_equal(infos[b]["terminal_observation"], single[b][0])
    masks = venv.env_method("action_masks")
    assert len(masks) == 3 and masks[0].dtype == bool and masks[0].shape == (10,)
    assert venv.get_attr("render_mode") == [None] * 3
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 3
    venv.close()


def test_sb3_ppo_with_seed_on_the_native_vec_env():
    """The SuperSuit vec env crashes with PPO(seed=...); the native adapter has seed()."""
    from stable_baselines3 import PPO

    from coopnav_env.vector_env import SB3VecEnv

    def train():
        venv = SB3VecEnv(num_envs=4, estimator="prediction", mission_time=40.0)
        model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=3,
                    device="cpu")
        model.learn(64)
        return model.predict(venv.reset(), deterministic=True)[0]

    a1, a2 = train(), train()
    assert a1.shape == (4, 4)
    np.testing.assert_array_equal(a1, a2)  # seeded through the env: reproducible
