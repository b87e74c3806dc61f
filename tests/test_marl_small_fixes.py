"""What MARL libraries read from the envs: per-task names, render modes that can work
without matplotlib, no truth in the per-agent infos of the v1 tasks, masks out of the infos
on request."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from coopnav_env.env import parallel_env
from coopnav_env.tasks import suite_tasks


@pytest.mark.parametrize("task", [t.id for t in suite_tasks()])
def test_metadata_name_and_str_are_per_task(task):
    from coopnav_env.tasks import get_task

    env = parallel_env(task=task)
    name = get_task(task).pettingzoo_id.split("/")[1]
    assert env.metadata["name"] == name == str(env)
    assert parallel_env().metadata["name"] == "coopnav_v0" == str(parallel_env())
    assert type(env).metadata["name"] == "coopnav_v0"  # the class keeps v0's


def test_check_env_without_matplotlib():
    """``pip install "coopnav[rl]"`` alone: no render mode is listed, check_env passes on
    every id, and asking for a render mode is one clear error."""
    code = textwrap.dedent("""
        import sys
        sys.modules["matplotlib"] = None          # as if matplotlib were not installed
        import gymnasium as gym
        from gymnasium.utils.env_checker import check_env
        import coopnav_env
        from coopnav_env.env import parallel_env
        ids = [k for k in gym.registry if k.startswith("coopnav/")]
        assert len(ids) >= 7, ids
        for i in ids:
            env = gym.make(i)
            assert env.metadata["render_modes"] == [], env.metadata
            check_env(env.unwrapped, skip_render_check=False)
        assert parallel_env().metadata["render_modes"] == []
        try:
            parallel_env(render_mode="rgb_array")
        except ValueError as e:
            assert "needs matplotlib" in str(e), e
        else:
            raise AssertionError("no error for a render mode without matplotlib")
        print("ok", len(ids))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith("ok")


def test_render_modes_listed_with_matplotlib():
    pytest.importorskip("matplotlib")
    assert parallel_env().metadata["render_modes"] == ["human", "rgb_array"]


def test_no_truth_in_the_per_agent_infos_of_v1_tasks():
    env = parallel_env(task="coopnav/Spread-v1")
    v0 = parallel_env()
    truth = {"cauv_error_m", "position_error_m"}
    for e in (env, v0):
        e.reset(seed=2)
    _, _, _, _, infos = env.step({a: 0 for a in env.agents})
    _, _, _, _, infos0 = v0.step({a: 0 for a in v0.agents})
    assert all(not truth & set(i) for i in infos.values())
    assert all(truth <= set(i) for i in infos0.values())  # the v0 ids keep their infos
    m = env.truth_metrics()
    assert set(m) == {"cauv_error_m", "team_error_m", "position_error_m"}
    assert m["cauv_error_m"] == m["position_error_m"]["cauv"] > 0
    kept = parallel_env(task="coopnav/Spread-v1", truth_infos=True)
    kept.reset(seed=2)
    _, _, _, _, ik = kept.step({a: 0 for a in kept.agents})
    assert ik["fauv_1"]["cauv_error_m"] == m["cauv_error_m"]
    assert ik["fauv_2"]["position_error_m"] == m["position_error_m"]["fauv_2"]
    with pytest.raises(ValueError, match="truth_infos"):
        parallel_env(truth_infos="no")


def test_masks_only_in_the_observation_on_request():
    env = parallel_env(task="coopnav/Paper-v1", action_masks="observation_only")
    obs, infos = env.reset(seed=0)
    for a in env.agents:
        assert "action_mask" not in infos[a]
        assert env.observation_space(a).contains(obs[a])
    ref = parallel_env(task="coopnav/Paper-v1", action_masks="observation")
    robs, rinfos = ref.reset(seed=0)
    for a in env.agents:
        assert np.array_equal(obs[a]["action_mask"], rinfos[a]["action_mask"])
        assert np.array_equal(obs[a]["observation"], robs[a]["observation"])
