"""RLlib (new API stack): the multi-agent env, its masks under RLlib's key, the team return
counted once, and one PPO iteration of the example with one module per agent type."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

from coopnav_env.env import parallel_env  # noqa: E402
from coopnav_env.integrations.rllib import CoopNavRLlibEnv, policy_mapping_fn  # noqa: E402

TASK = "coopnav/LongCycle-v1"
ROOT = Path(__file__).resolve().parents[1]


def test_env_masks_under_rllibs_key_and_the_team_reward_split():
    env = CoopNavRLlibEnv({"task": TASK})
    ref = parallel_env(task=TASK)
    obs, infos = env.reset(seed=3)
    robs, rinfos = ref.reset(seed=3)
    rng = np.random.default_rng(0)
    total, ref_total = 0.0, 0.0
    while True:
        for a in env.possible_agents:
            assert env.observation_spaces[a].contains(obs[a])
            assert set(obs[a]) == {"observations", "action_mask"}
            assert np.array_equal(obs[a]["observations"], robs[a])
            assert np.array_equal(obs[a]["action_mask"], rinfos[a]["action_mask"])
            assert "cauv_error_m" not in infos[a]
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"])))
                for a in env.possible_agents}
        obs, rew, term, trunc, infos = env.step(acts)
        robs, rrew, _, rtrunc, rinfos = ref.step(acts)
        total += sum(rew.values())
        ref_total += rrew["cauv"]
        assert not any(infos[a]["invalid_action"] for a in env.possible_agents)
        if trunc["__all__"]:
            break
    assert total == pytest.approx(ref_total, rel=1e-12)  # the team return, once
    assert {policy_mapping_fn(a) for a in env.possible_agents} == {"cauv", "fauv"}
    copy = CoopNavRLlibEnv({"task": TASK, "team_reward": "copy"})
    copy.reset(seed=0)
    _, r, *_ = copy.step({a: 0 for a in copy.possible_agents})
    assert len(set(r.values())) == 1
    with pytest.raises(ValueError, match="team_reward"):
        CoopNavRLlibEnv({"task": TASK, "team_reward": "sum"})


def test_rllib_example_one_iteration():
    import ray

    spec = importlib.util.spec_from_file_location("rllib_ppo", ROOT / "examples/marl/rllib_ppo.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["rllib_ppo"] = mod
    spec.loader.exec_module(mod)
    ray.init(include_dashboard=False, ignore_reinit_error=True, log_to_driver=False,
             num_cpus=1)
    try:
        algo = mod.build_config(TASK, batch=720, minibatch=360, epochs=1).build_algo()
        res = algo.train()
        algo.stop()
    finally:
        ray.shutdown()
    env = res["env_runners"]
    ret, agents = env["episode_return_mean"], env["agent_episode_returns_mean"]
    assert env["episode_len_mean"] == 90
    assert set(agents) == {"cauv", "fauv_1", "fauv_2", "fauv_3"}
    assert ret == pytest.approx(sum(agents.values()), rel=1e-6)
    assert ret == pytest.approx(4 * agents["cauv"], rel=1e-6)  # each agent holds r / 4
    assert -20 * 90 < ret < 0  # metres per slot: a team return, not four
    assert set(env["module_episode_returns_mean"]) == {"cauv", "fauv"}
