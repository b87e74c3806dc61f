"""The parameter-sharing view: one padded space for every agent, extra actions masked and
rejected, Tianshou's PettingZooEnv with one shared policy obeying the masks."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from pettingzoo.utils.conversions import parallel_to_aec

from coopnav_env.env import parallel_env
from coopnav_env.homogeneous import homogeneous_env

TASK = "coopnav/Spread-v1"


def test_every_agent_has_the_same_spaces_and_the_padded_observation():
    env = homogeneous_env(task=TASK)
    ref = parallel_env(task=TASK)
    n = env.n_fauvs
    first = env.observation_space("cauv")
    assert all(env.observation_space(a) == first for a in env.possible_agents)
    assert all(env.action_space(a).n == n + 1 for a in env.possible_agents)
    obs, infos = env.reset(seed=4)
    robs, rinfos = ref.reset(seed=4)
    for a in env.possible_agents:
        o = obs[a]["observation"]
        assert env.observation_space(a).contains(obs[a])
        assert o[0] == (1.0 if a == "cauv" else 0.0)
        k = robs[a].shape[0]
        assert np.array_equal(o[1:1 + k], robs[a]) and not o[1 + k:].any()
        mask = obs[a]["action_mask"]
        assert mask.shape == (n + 1,)
        if a != "cauv":
            assert not mask[2:].any()  # the padded actions are masked for every FAUV
        assert "action_mask" not in infos[a]  # masks kept out of the infos by default
        assert "cauv_error_m" not in infos[a]  # v1 task: no truth in the per-agent infos
    assert str(env) == "spread_v1_homogeneous"


def test_parallel_api():
    parallel_api_test(homogeneous_env(task="coopnav/LongCycle-v1"), num_cycles=30)
    parallel_api_test(homogeneous_env(task="coopnav/LongCycle-v1", action_masks="info"),
                      num_cycles=10)


def test_a_fauv_extra_action_is_rejected_or_a_flagged_no_op():
    env = homogeneous_env(task=TASK)
    env.reset(seed=1)
    acts = {a: 0 for a in env.agents} | {"fauv_2": 3}
    before = env.state()
    with pytest.raises(ValueError, match=r"'fauv_2' must be 0 \(stay at depth\) or 1"):
        env.step(acts)
    assert np.array_equal(env.state(), before)  # nothing changed
    noop = homogeneous_env(task=TASK, extra_actions="noop")
    same = homogeneous_env(task=TASK, extra_actions="noop")
    noop.reset(seed=1)
    same.reset(seed=1)
    o1, r1, _, _, i1 = noop.step(acts)
    o2, r2, _, _, i2 = same.step({a: 0 for a in same.agents})
    assert i1["fauv_2"]["invalid_action"] and not i2["fauv_2"]["invalid_action"]
    assert r1 == r2 and np.array_equal(noop.state(), same.state())
    with pytest.raises(ValueError, match="extra_actions"):
        homogeneous_env(task=TASK, extra_actions="clip")
    with pytest.raises(ValueError, match="action_masks"):
        homogeneous_env(task=TASK, action_masks="both")


def test_masks_in_the_infos_on_request():
    env = homogeneous_env(task=TASK, action_masks="info")
    obs, infos = env.reset(seed=0)
    assert isinstance(obs["cauv"], np.ndarray)
    assert {infos[a]["action_mask"].shape for a in env.agents} == {(env.n_fauvs + 1,)}


def test_tianshou_shared_policy_rollout_obeys_the_masks():
    pytest.importorskip("tianshou")
    from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
    from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    task = "coopnav/LongCycle-v1"
    inner = []

    def make():
        h = homogeneous_env(task=task)
        inner.append(h)
        return PettingZooEnv(parallel_to_aec(h))

    env = make()
    shared = MARLRandomDiscreteMaskedOffPolicyAlgorithm(env.action_space).policy
    policy = MultiAgentPolicy({a: shared for a in env.agents})  # one policy for all
    venv = DummyVectorEnv([make])
    venv.seed(0)
    buf = VectorReplayBuffer(2000, 1)
    collector = Collector(policy, venv, buf)
    collector.reset()
    stats = collector.collect(n_episode=1)
    steps = inner[-1].env.config.max_steps
    assert stats.n_collected_episodes == 1
    assert stats.n_collected_steps == steps * len(env.agents)  # one AEC step per agent
    batch = buf.sample(0)[0]
    picked = batch.obs.mask[np.arange(len(batch.act)), batch.act]
    assert picked.all()  # every action was allowed by its mask
    fauv = batch.obs.agent_id != "cauv"
    assert (batch.act[fauv] <= 1).all()


def test_supersuit_padding_turns_a_fauvs_padded_action_into_stay_at_depth():
    """What the README says of the SuperSuit route: the padded actions never reach the env."""
    ss = pytest.importorskip("supersuit")
    padded = ss.pad_action_space_v0(ss.pad_observations_v0(parallel_env(task=TASK)))
    ref = parallel_env(task=TASK)
    padded.reset(seed=0)
    ref.reset(seed=0)
    _, r1, _, _, infos = padded.step({a: 0 for a in ref.possible_agents} | {"fauv_1": 3})
    _, r2, _, _, _ = ref.step({a: 0 for a in ref.possible_agents})
    assert not infos["fauv_1"]["invalid_action"]  # silently played as 0
    assert r1 == r2 and np.array_equal(padded.unwrapped.state(), ref.state())
