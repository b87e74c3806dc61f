"""The extension points the README's "Extending coopnav" section describes, exercised the
way a user would: a new estimator, a new task and a new policy, each without editing any
file of the package."""

from __future__ import annotations

import numpy as np
import pytest

import coopnav_env  # noqa: F401
from agents import Policy
from agents.evaluation import evaluate_policy, make_policy, policy_names, register_policy
from coopnav_env import parallel_env, preset, run_monte_carlo
from coopnav_env.tasks import Task, get_task, register_task
from estimators import available, make_estimator, register_estimator
from estimators.alg2_slam_ekf import ESTIMATORS as ALG2


class InflatedAlg2(ALG2["alg2"]):
    """Alg2 that assumes four times the odometry noise (a toy variant)."""

    name = "alg2_inflated_test"

    def __init__(self, n_vehicles, dt, q, range_var, **kwargs) -> None:
        super().__init__(n_vehicles, dt, 4.0 * np.asarray(q, float), range_var, **kwargs)


def test_a_new_estimator_runs_everywhere(tmp_path, capsys):
    register_estimator("alg2_inflated_test", InflatedAlg2)
    assert "alg2_inflated_test" in available()
    est = make_estimator("alg2_inflated_test", n_vehicles=3, dt=0.1, q=(0.02, 0.02, 1e-4),
                         range_var=0.5)
    np.testing.assert_allclose(np.asarray(est.q).ravel()[:3], [0.08, 0.08, 4e-4])
    cfg = preset("paper_table1", duration=50.0)
    res = run_monte_carlo(cfg, ["alg2", "alg2_inflated_test"], runs=4, seed=0, progress=False)
    a, b = res.err["alg2"][:, 0].mean(), res.err["alg2_inflated_test"][:, 0].mean()
    assert np.isfinite(b) and a != b  # it ran, and it is another filter
    env = parallel_env(estimator="alg2_inflated_test", mission_time=20.0)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step({"cauv": 1, "fauv_1": 0, "fauv_2": 0, "fauv_3": 0})
    assert env.observation_space("cauv").contains(obs["cauv"])
    # the replay of a recording, by name on the command line
    import json

    from test_replay import write_dataset

    from coopnav_env.cli import main
    from coopnav_env.reproduce import table1_estimators

    ds = write_dataset(tmp_path / "Synthetic_Dataset", duration=30.0)
    assert main(["replay", "mrclam", str(ds), "--estimator", "alg2", "alg2_inflated_test",
                 "--json", "--quiet"]) == 0
    robot = json.loads(capsys.readouterr().out)["robots"]["1"]
    assert robot["alg2_inflated_test"]["mean_error_m"] != robot["alg2"]["mean_error_m"]
    # a variant of alg2: an extra row of Table I and of coopnav consistency by default
    every = table1_estimators(variants=True)
    assert "alg2_inflated_test" not in table1_estimators()
    # in alg2's family, after the variants the package's own files register
    from estimators import family

    last_alg2 = max(i for i, n in enumerate(every)
                    if family(n) == "alg2" and n != "alg2_inflated_test")
    assert every.index("alg2_inflated_test") == last_alg2 + 1
    with pytest.raises(ValueError, match="already registered"):
        register_estimator("alg2", InflatedAlg2)
    with pytest.raises(ValueError, match="must subclass"):
        register_estimator("nope", object)


def test_a_new_task_is_one_object():
    base = get_task("coopnav/Paper-v1")
    t = register_task(Task(name="ExtendTest", version=1, description="a test task",
                           scenario=base.scenario.with_(duration=40.0), surfacing_budget=30.0))
    r = evaluate_policy(make_policy("greedy", {"task": t.id}), episodes=2, seed=10**9,
                        env_kwargs={"task": t.id}, n_envs=2)
    assert r.task == t.id and np.all(r.per_episode["surfacing_seconds"] <= 30.0 + 1e-6)


class AlwaysFirst(Policy):
    """Ranges FAUV 1 every slot, never surfaces."""

    name = "always_first_test"

    def act_batch(self, obs):
        a = np.zeros((obs.shape[0], 1 + self.spec.n_fauvs), np.int64)
        a[:, 0] = 1
        return a


def test_a_new_policy_is_one_registration(capsys):
    register_policy("always_first_test", AlwaysFirst)
    assert "always_first_test" in policy_names()
    pol = make_policy("always_first_test", {"task": "coopnav/Paper-v1"})
    r = evaluate_policy(pol, episodes=2, seed=10**9, env_kwargs={"task": "coopnav/Paper-v1",
                                                                   "mission_time": 30.0},
                        n_envs=2)
    assert r.mean("surfacing_seconds") == 0.0
    from coopnav_env.cli import main

    assert main(["evaluate", "--task", "coopnav/Paper-v1", "--policy", "always_first_test",
                 "--episodes", "2", "--mission-time", "30", "--json", "--quiet"]) == 0
    assert '"policy": "always_first_test"' in capsys.readouterr().out
    with pytest.raises(ValueError, match="already registered"):
        register_policy("greedy", AlwaysFirst)


def test_every_mission_kind_has_one_builder():
    from coopnav_env.config import MISSION_KINDS, MissionConfig
    from coopnav_env.missions import MISSIONS, make_mission

    assert sorted(MISSIONS.names()) == sorted(MISSION_KINDS)
    for kind in MISSION_KINDS:
        mission = make_mission(MissionConfig(kind=kind), 3)
        assert mission.nominal_start().shape == (3, 3)
    with pytest.raises(ValueError, match="mission.kind must be one of"):
        MISSIONS.get("zigzag")
