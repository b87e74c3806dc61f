"""The task unit, the observation spec, and the look-ahead planners' information."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import coopnav_env  # noqa: F401  (registers the task ids)
from agents.evaluation import evaluate_policy, make_policy
from agents.planner import GeometricGreedy, LookaheadPlanner, PrivilegedReference
from coopnav_env.env import Core, make_env_config, parallel_env
from coopnav_env.observation import ObservationSpec, make_spec
from coopnav_env.tasks import Task, get_task, register_task, suite_tasks
from coopnav_env.vector_env import CoopNavVectorEnv
from coopnav_env.wrappers import SchedulingEnv

#: PettingZoo's api_test notes what the env does on purpose (the CAUV and the FAUVs
#: have different spaces)
pytestmark = pytest.mark.filterwarnings(
    "ignore:Agents have different action space sizes", "ignore:Observations are different shapes",
    "ignore:Agents have different observation space sizes",
    "ignore:We recommend agents to be named")

TASK_IDS = [t.id for t in suite_tasks()]
#: short episodes for the API checks (the checks step through whole episodes)
SHORT = 100.0


def short(task_id: str) -> dict:
    t = get_task(task_id)
    T = t.observation_time
    return {"task": task_id, "mission_time": max(T, T * round(SHORT / T))}


# --------------------------------------------------------------------------- the task unit
def test_suite_has_the_tasks_with_versioned_ids():
    assert {"coopnav/Paper-v1", "coopnav/LongCycle-v1", "coopnav/Spread-v1",
            "coopnav/Heterogeneous-v1", "coopnav/DeepSurfacing-v1",
            "coopnav/LargeTeam-v1"} <= set(TASK_IDS)
    assert get_task("LargeTeam-v1").n_auvs == 8
    assert get_task("coopnav/spread_v1") is get_task("coopnav/Spread-v1")
    with pytest.raises(ValueError, match="task must be one of"):
        get_task("coopnav/Nope-v1")


def test_registering_a_task_is_one_object():
    base = get_task("coopnav/Paper-v1")
    t = Task(name="TinyTest", version=3, description="a test task",
             scenario=base.scenario.with_(duration=50.0), surfacing_budget=40.0)
    register_task(t)
    assert get_task("coopnav/TinyTest-v3") is t
    env = gym.make("coopnav/TinyTest-v3")
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    import pettingzoo

    penv = pettingzoo.make("parallel", "coopnav/tinytest_v3")
    assert penv.config.task is t and penv.config.surfacing_budget == 40.0
    with pytest.raises(ValueError, match="already registered"):
        register_task(Task(name="TinyTest", version=3, description="other",
                           scenario=base.scenario))


def test_bad_task_fields_name_them():
    sc = get_task("coopnav/Paper-v1").scenario
    with pytest.raises(ValueError, match="task surfacing_budget"):
        Task(name="X", version=1, description="", scenario=sc, surfacing_budget=0.0)
    with pytest.raises(ValueError, match="task range_scale"):
        Task(name="X", version=1, description="", scenario=sc, range_scale=-1.0)
    with pytest.raises(ValueError, match="task name"):
        Task(name="not an id", version=1, description="", scenario=sc)
    with pytest.raises(ValueError, match="either task or scenario"):
        make_env_config(task="coopnav/Paper-v1", scenario="default")


def test_task_arguments_can_be_overridden():
    cfg = make_env_config(task="coopnav/Spread-v1", estimator="prediction",
                          surfacing_budget=100.0)
    assert cfg.estimator == "prediction" and cfg.surfacing_budget == 100.0
    assert cfg.task.id == "coopnav/Spread-v1" and cfg.observation == "v1"
    assert make_env_config().observation == "v0"


# --------------------------------------------------------------------------- the spec
def test_spec_names_are_unique_and_bounded():
    for version in ("v0", "v1"):
        spec = make_spec(version, 3, 10, 100.0, 50.0)
        names = [f.name for f in spec.features]
        assert len(set(names)) == len(names) == spec.dim
        assert (spec.low < spec.high).all()
        parts = [spec.agent_slice(a) for a in spec.agents]
        assert parts[0].start == 0 and parts[-1].stop == spec.dim
        assert all(a.stop == b.start for a, b in zip(parts, parts[1:]))
    v1 = make_spec("v1", 3, 10, 100.0, pos_scale=5.0)
    assert v1.features[v1.index("cauv.cov_sx")].scale == 5.0
    with pytest.raises(ValueError, match="unknown observation feature"):
        v1.index("cauv.nope")
    with pytest.raises(ValueError, match="observation version"):
        ObservationSpec("v9", 3, 10, mission_time=100.0)


def test_v0_spec_is_the_old_layout():
    spec = make_spec("v0", 3, 120, 600.0)
    assert spec.dim == 8 + 11 * 3
    assert spec.index("cauv.time_remaining") == 6 and spec.index("cauv.budget_remaining") == 7
    assert spec.index("cauv.fauv_2.time_since_contact") == 8 + 3 + 1
    assert spec.index("fauv_1.position_std") == 8 + 9


@pytest.mark.parametrize("task_id", ["coopnav/Paper-v1", "coopnav/Spread-v1"])
def test_v1_observations_come_from_beliefs(task_id):
    env = parallel_env(**short(task_id))
    obs, _ = env.reset(seed=3)
    spec = env._core.spec
    pol = GeometricGreedy(env)
    for _ in range(4):
        obs, *_ = env.step(pol.act(obs))
    core = env._core
    flat = core.obs
    mean, cov = core.est.beliefs()
    rel = spec.table(flat, "rel_x")[0], spec.table(flat, "rel_y")[0]
    want = core.report_pos[0] - mean[0, 0, :2]
    np.testing.assert_allclose(rel[0], want[:, 0], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(rel[1], want[:, 1], rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(spec.own(flat, "cov_sx", "cauv")[0],
                               np.sqrt(cov[0, 0, 0, 0]), rtol=1e-5)
    d = np.hypot(*want.T)
    p = core.cfg.acoustic.delivery_probability(d)
    np.testing.assert_allclose(spec.table(flat, "p_deliver")[0], p, rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------- the API checks
@pytest.mark.parametrize("task_id", TASK_IDS)
def test_pettingzoo_gymnasium_and_sb3_checks_pass(task_id):
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
    from pettingzoo.utils.conversions import parallel_to_aec

    kw = short(task_id)
    parallel_api_test(parallel_env(**kw), num_cycles=30)
    api_test(parallel_to_aec(parallel_env(**kw)), num_cycles=30)
    parallel_seed_test(lambda: parallel_env(**kw))
    check_env(SchedulingEnv(**kw), skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(SchedulingEnv(**kw))


@pytest.mark.parametrize("task_id", TASK_IDS)
def test_observations_stay_in_their_spaces_over_an_episode(task_id):
    venv = CoopNavVectorEnv(num_envs=3, **short(task_id))
    obs, _ = venv.reset(seed=1)
    pol = make_policy("greedy", venv)
    for _ in range(venv.config.max_steps):
        assert all(venv.single_observation_space.contains(o) for o in obs)
        obs, *_ = venv.step(pol.act(obs))


# --------------------------------------------------------------------------- the planners
def _core_after(task_id: str, steps: int, seed: int = 5) -> Core:
    cfg = make_env_config(**short(task_id))
    core = Core(cfg, 2)
    core.reset([np.random.SeedSequence(seed + b) for b in range(2)])
    pol = GeometricGreedy(cfg)
    for _ in range(steps):
        a = pol.act(core.obs)
        core.step(a[:, 0], a[:, 1:] == 1)
    return core


def test_planner_reads_no_truth():
    """The same beliefs with another truth give the same decisions."""
    core = _core_after("coopnav/Spread-v1", 3)
    a1 = LookaheadPlanner(core.config, samples=2, seed=4)
    first = a1.act(core.belief_view())
    core.world.pose = core.world.pose + 500.0  # move the true team far away
    core.world.bias = core.world.bias + 1.0
    a2 = LookaheadPlanner(core.config, samples=2, seed=4)
    np.testing.assert_array_equal(a2.act(core.belief_view()), first)


def test_privileged_reads_the_truth_now_but_not_the_episode_noise():
    """Calling the privileged reference leaves the episode's own streams untouched, and
    its decisions do depend on the true state."""
    ref = _core_after("coopnav/Spread-v1", 3)
    twin = _core_after("coopnav/Spread-v1", 3)
    pr = PrivilegedReference(ref.config, samples=2, seed=4)
    fixed = np.array([[1, 0, 0, 0], [2, 0, 0, 0]])
    for _ in range(3):
        pr.act(ref.privileged_view())  # looks ahead, but the episode keeps its fixed actions
        for c in (ref, twin):
            c.step(fixed[:, 0], fixed[:, 1:] == 1)
    np.testing.assert_array_equal(ref.obs, twin.obs)
    np.testing.assert_array_equal(ref.err, twin.err)
    np.testing.assert_array_equal(ref.world.pose, twin.world.pose)


def test_planner_and_privileged_evaluate_within_the_budget():
    kw = short("coopnav/Paper-v1")
    budget = make_env_config(**kw).surfacing_budget
    for name in ("planner", "privileged"):
        r = evaluate_policy(make_policy(name, kw, samples=2), episodes=3, seed=10**9,
                            env_kwargs=kw, n_envs=3, name=name)
        assert np.all(r.per_episode["surfacing_seconds"] <= budget + 1e-6)
        assert np.all(np.isfinite(r.per_episode["cauv_error_m"]))
        assert r.decision_ms > 0 and r.task == "coopnav/Paper-v1"
    assert math.isfinite(budget)


def test_planner_refuses_observation_only_calls():
    pol = LookaheadPlanner(short("coopnav/Paper-v1"))
    with pytest.raises(ValueError, match=r"pass a view, policy.act\(venv.belief_view"):
        pol.act(np.zeros((1, pol.spec.obs_dim), np.float32))
    ref = PrivilegedReference(short("coopnav/Paper-v1"))
    core = _core_after("coopnav/Paper-v1", 1)
    with pytest.raises(ValueError, match="privileged reference: it decides from a "
                                         "PrivilegedView"):
        ref.act(core.belief_view())


def test_geometric_greedy_needs_geometry():
    with pytest.raises(ValueError, match="geometry"):
        GeometricGreedy(dict(estimator="prediction"))


@pytest.mark.parametrize("estimator", ["alg2", "cekf", "alg1", "ci", "prediction", "cona"])
def test_a_branched_core_continues_its_source_runs(estimator):
    """restart_from + Estimator.save_runs/load_runs: runs taken from a core (in any order)
    start with the same beliefs, joint state and observations, and keep finite beliefs."""
    cfg = make_env_config(task="coopnav/Spread-v1", estimator=estimator, mission_time=200.0)
    a = Core(cfg, 3)
    a.reset([np.random.SeedSequence(i) for i in range(3)])
    pol = GeometricGreedy(cfg)
    for _ in range(4):
        act = pol.act(a.obs)
        a.step(act[:, 0], act[:, 1:] == 1)
    b = Core(cfg, 3)
    b.reset([np.random.SeedSequence(99 + i) for i in range(3)])
    idx = np.array([2, 0, 0])
    b.restart_from(a.snapshot().take(idx), a.world.pose[idx], a.world.bias[idx])
    np.testing.assert_array_equal(b.obs, a.obs[idx])
    for name in ("mean", "cov", "P", "x"):
        if hasattr(a.est, name):
            np.testing.assert_array_equal(getattr(b.est, name), getattr(a.est, name)[idx])
    for _ in range(3):
        act = pol.act(b.obs)
        b.step(act[:, 0], act[:, 1:] == 1)
    assert np.isfinite(b.obs).all()
    with pytest.raises(ValueError, match="load_runs needs"):
        b.est.load_runs(Core(make_env_config(task="coopnav/Paper-v1"), 1).est, idx)
    with pytest.raises(ValueError, match="runs must be indices"):
        b.est.load_runs(a.snapshot().filters, np.array([3]))


def test_an_imagined_core_gives_the_same_runs_grouped_or_not_and_unobserved():
    """Imagined futures drawn per group (runs of one group share truth and odometry, spread
    over the runs into buffers the World keeps from slot to slot, at changing batch sizes)
    equal the same draws given to every run on its own; a slot stepped with
    ``observe=False`` leaves ``obs`` None and everything else as observed; ``errors="cauv"``
    computes the CAUV's error alone."""
    from coopnav_env.rng import DrawBuffer

    a = _core_after("coopnav/Spread-v1", 3)
    cfg, snap, pose = a.config, a.snapshot(), a.world.pose
    rng = np.random.default_rng(5)
    for rows in (np.array([0, 0, 1, 1, 1]), np.array([1, 0, 0])):  # the buffers shrink
        demand = a.world.noise_demand(a.steps * cfg.scenario.slot_steps, 3)
        draws = {k: rng.standard_normal((2, n, *shape)).astype(dt) for k, (n, shape, _, dt)
                 in demand.items()}
        draws["channel"] = rng.random(draws["channel"].shape)
        grouped, alone = Core(cfg, 1, errors="cauv"), Core(cfg, 1, errors=True)
        grouped.restart_from(snap.take(rows), pose[rows],
                             noise={k: DrawBuffer(v, rows) for k, v in draws.items()})
        alone.restart_from(snap.take(rows), pose[rows],
                           noise={k: DrawBuffer(v[rows]) for k, v in draws.items()})
        assert grouped.world._groups is not None and alone.world._groups is None
        for h in range(3):
            target = np.arange(len(rows)) % 3 + 1
            surface = np.zeros((len(rows), 3), bool)
            surface[0, h % 3] = True
            grouped.step(target, surface, observe=h < 2)
            alone.step(target, surface)
            for name in ("pos_std", "reward", "cauv_mask", "fauv_mask", "table_std"):
                np.testing.assert_array_equal(getattr(grouped, name), getattr(alone, name))
            # errors="cauv": the CAUV's error alone, bit for bit
            np.testing.assert_array_equal(grouped.err[:, 0], alone.err[:, 0])
            assert np.isnan(grouped.err[:, 1:]).all() and np.isfinite(alone.err).all()
            np.testing.assert_array_equal(grouped.est.beliefs()[1], alone.est.beliefs()[1])
            if h < 2:
                np.testing.assert_array_equal(grouped.obs, alone.obs)
        assert grouped.obs is None and np.isfinite(alone.obs).all()
    with pytest.raises(ValueError, match="errors must be True, False or 'cauv'"):
        Core(cfg, 1, errors="fauvs")


def test_only_the_observation_module_indexes_observations_by_position():
    """No policy or driver decodes features by position: they go through the spec."""
    import pathlib
    import re

    root = pathlib.Path(__file__).resolve().parents[1]
    pattern = re.compile(r"\bobs\w*\[[^\]\n]*,\s*\d+\s*\]|\bN_OWN\b|\bN_TABLE\b|8 \+ 3 \* ")
    hits = []
    for folder in ("agents", "coopnav_env", "examples"):
        for path in (root / folder).rglob("*.py"):
            if path.name == "observation.py":
                continue
            for i, line in enumerate(path.read_text().splitlines(), 1):
                if pattern.search(line):
                    hits.append(f"{path.relative_to(root)}:{i}: {line.strip()}")
    assert not hits, "positional observation indexing outside the spec:\n" + "\n".join(hits)


@pytest.mark.parametrize("task_id", ["coopnav/Spread-v1", "coopnav/LargeTeam-v1"])
def test_spread_layouts_start_in_formation(task_id):
    """The lanes and stations layouts need the mission's nominal headings (a random
    initial heading would rotate each vehicle's pattern and cross the lanes)."""
    t = get_task(task_id)
    assert t.scenario.initial.random_heading is False
    core = Core(make_env_config(task=task_id), 8)
    core.reset([np.random.SeedSequence(i) for i in range(8)])
    p = core.world.pose
    spread = np.ptp(p[..., 1], axis=1) if t.scenario.mission.kind == "lanes" else \
        np.ptp(p[..., 0], axis=1)
    assert (spread > 0.9 * t.scenario.mission.spacing).all()
