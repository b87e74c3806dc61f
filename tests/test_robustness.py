"""Bad input, re-runs, memory and picklability of the envs and the command line.

One test (or a few) per defect: a conflicting ``task=`` for a registered id, re-runs
writing one output file, huge batches, checks that must run before any output exists,
pickled envs that continue their episode, the AEC view after a bad action, policy flags
a policy does not read, file modes, bounded render memory, non-finite observations and
unknown names in the observation spec.
"""

from __future__ import annotations

import ast
import json
import math
import os
import pickle
import stat
import tracemalloc
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from cli_fuzz import error_line, run_cli

import coopnav_env
from coopnav_env.env import env as aec_env
from coopnav_env.env import make_env_config, parallel_env
from coopnav_env.io import OutputDir, atomic_write_json, atomic_write_text
from coopnav_env.tasks import task_ids
from coopnav_env.vector_env import CoopNavVectorEnv
from coopnav_env.world import World, check_memory, run_bytes

TASKS = task_ids()


def _one_line(result: tuple[int, str, str]) -> str:
    code, _, err = result
    return error_line(code, err)


# ------------------------------------------------------------ a registered id's task
def test_registered_ids_refuse_a_task_that_contradicts_them():
    with pytest.raises(ValueError, match="coopnav/Spread-v1 fixes task 'coopnav/Spread-v1'; "
                                         "task='coopnav/Paper-v1' contradicts it"):
        gym.make("coopnav/Spread-v1", task="coopnav/Paper-v1")
    with pytest.raises(ValueError, match="fixes the v0 env"):
        gym.make("coopnav/Scheduling-v0", task="coopnav/Paper-v1")
    with pytest.raises(ValueError, match="contradicts"):
        gym.make_vec("coopnav/Spread-v1", num_envs=2, vectorization_mode="vector_entry_point",
                     task="coopnav/Paper-v1")
    with pytest.raises(ValueError, match="coopnav/spread_v1 fixes task"):
        pettingzoo.make("parallel", "coopnav/spread_v1", task="coopnav/Paper-v1")
    with pytest.raises(ValueError, match="task must be one of"):
        gym.make("coopnav/Spread-v1", task="nope")
    # the id's own task, in any of its spellings, is no conflict; other arguments still are
    # overrides as documented
    for same in ("coopnav/Spread-v1", "Spread-v1", "coopnav/spread_v1", None):
        e = gym.make("coopnav/Spread-v1", task=same, mission_time=100.0)
        assert e.unwrapped.config.task.id == "coopnav/Spread-v1"
        assert e.unwrapped.config.mission_time == 100.0
    assert gym.make("coopnav/Scheduling-v0").unwrapped.config.task is None
    assert pettingzoo.make("aec", "coopnav/paper_v1").unwrapped.config.task.id == \
        "coopnav/Paper-v1"


# ------------------------------------------------------------ re-runs (one output file)
def test_rerunning_a_command_replaces_its_output_file(tmp_path):
    out = tmp_path / "r.json"
    argv = ["evaluate", "--policy", "round_robin", "--episodes", "2", "--mission-time", "10",
            "--estimator", "prediction", "--quiet", "--out", str(out)]
    assert run_cli(argv)[0] == 0
    out.write_text("stale")
    code, _, err = run_cli(argv)
    assert code == 0, err
    assert json.loads(out.read_text())["episodes"] == 2
    cons = tmp_path / "c.json"
    argv = ["consistency", "--runs", "2", "--estimators", "prediction", "--quiet", "--config",
            str(_short_config(tmp_path)), "--out", str(cons)]
    for _ in range(2):
        code, _, err = run_cli(argv)
        assert code == 0, err
    assert json.loads(cons.read_text())["runs"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json", "r.json", "short.toml"]


def test_an_existing_folder_is_still_no_output_file(tmp_path):
    case = run_cli(["evaluate", "--policy", "round_robin", "--out", str(tmp_path)])
    assert "is an existing folder, expected a file name" in _one_line(case)


def _short_config(tmp_path: Path) -> Path:
    p = tmp_path / "short.toml"
    p.write_text('preset = "paper_table1"\nduration = 20.0\n')
    return p


# ------------------------------------------------------------ memory
def test_huge_batches_are_refused_before_allocation_naming_the_largest_that_fits():
    with pytest.raises(ValueError, match=r"num_envs=100000000 needs about .* the largest "
                                         r"num_envs that fits is \d+"):
        CoopNavVectorEnv(num_envs=10**8)
    cfg = coopnav_env.preset("default")
    with pytest.raises(ValueError, match=r"batch=100000000 needs .* largest batch"):
        World(cfg, seeds=0, batch=10**8)
    with pytest.raises(ValueError, match=r"^duration=1e\+06 s needs"):
        World(coopnav_env.preset("default", n_auvs=64, duration=1e6), seeds=0)
    with pytest.raises(ValueError, match=r"mission_time=1e\+06 s needs .* largest mission_time"):
        CoopNavVectorEnv(num_envs=1, n_fauvs=63, mission_time=1e6)
    case = run_cli(["evaluate", "--policy", "round_robin", "--episodes", "100000000",
                    "--n-envs", "100000000"])
    assert "--n-envs 100000000 needs about" in _one_line(case)


def test_check_memory_names_the_largest_value_that_fits():
    check_memory("n", 10, 100, fixed=200, available=1500)  # 1200 of 1200 allowed
    with pytest.raises(ValueError, match=r"^n=11 needs about 1\.3 kB of memory \(100 B per "
                                         r"copy\) but 1\.5 kB is available: the largest n "
                                         r"that fits is 10$"):
        check_memory("n", 11, 100, fixed=200, available=1500)
    with pytest.raises(ValueError, match="--runs 3 needs .* not even one fits"):
        check_memory("--runs", 3, 100, fixed=2000, available=1500)
    with pytest.raises(ValueError, match=r"^d=18 s needs .* the largest d that fits is 16 s$"):
        check_memory("d", 9, 100, scale=2.0, unit="s", available=1000)


@pytest.mark.parametrize("kw", [dict(task="coopnav/Paper-v1"), dict(task="coopnav/LargeTeam-v1"),
                                dict(estimator="cekf_fej_so"),
                                dict(estimator="alg2", n_fauvs=15, observation_time=20.0)])
def test_bytes_per_copy_estimate_bounds_the_measured_peak(kw):
    """The estimate is above the measured per-copy peak (tracemalloc: construction, reset
    and two slots at two batch sizes) and within 2.5x of it."""
    def peak(B):
        tracemalloc.start()
        v = CoopNavVectorEnv(num_envs=B, **kw)
        v.reset(seed=0)
        for _ in range(2):
            v.step(np.zeros((B, v.n_fauvs + 1), np.int64))
        p = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return p

    peak(2)  # caches and kernels
    measured = (peak(24) - peak(4)) / 20
    est = run_bytes(make_env_config(**kw).scenario)
    assert measured < est < 2.5 * measured, (measured, est)


# ------------------------------------------------------------ checks before any output
def test_command_checks_run_before_any_output_exists(tmp_path):
    for flags in (["--surfacing-cost", "-1"], ["--surfacing-cost", "nan"],
                  ["--mission-time", "7"], ["--estimator", "nope"]):
        out = tmp_path / "runs" / "a" / "b"
        _one_line(run_cli(["train", "--task", "coopnav/Paper-v1", "--out", str(out)] + flags))
        assert not (tmp_path / "runs").exists(), flags
    for flags in (["--mission-time", "7"], ["--estimator", "nope"]):
        _one_line(run_cli(["evaluate", "--policy", "round_robin", "--out",
                           str(tmp_path / "new" / "r.json")] + flags))
    for argv in (["simulate", "--estimator", "nope"], ["simulate", "--config", "missing.toml"],
                 ["replay", "mrclam", str(tmp_path), "--estimator", "nope"],
                 ["sweep", str(tmp_path / "missing.toml")]):
        _one_line(run_cli(argv + ["--out", str(tmp_path / "d" / "e")]))
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "afile").write_text("")
    case = run_cli(["consistency", "--runs", "2", "--plot", str(tmp_path / "afile" / "x.png"),
                    "--out", str(tmp_path / "c.json")])
    assert "--plot" in _one_line(case) and not (tmp_path / "c.json").exists()


def test_the_cli_runs_a_commands_check_first_and_removes_folders_a_failure_left_empty(
        tmp_path, monkeypatch):
    import types

    from coopnav_env import cli

    calls = []

    def check(args):
        calls.append("check")
        if args.fail == "check":
            raise ValueError("--fail: refused by check")

    def run(args):
        calls.append("run")
        (Path(args.out) / "logs" / "deep").mkdir(parents=True)
        if args.fail == "run":
            raise ValueError("--fail: refused by run")
        return 0

    def add_arguments(p):
        p.add_argument("--out", required=True)
        p.add_argument("--fail", choices=("check", "run", "no"), default="no")

    mod = types.SimpleNamespace(NAME="probe", HELP="test command", OUT_KIND="dir-add",
                                USES_KERNELS=False, add_arguments=add_arguments, check=check,
                                run=run)
    monkeypatch.setitem(cli.COMMANDS._items, "probe", mod)
    out = tmp_path / "x" / "y"
    assert "refused by check" in _one_line(run_cli(["probe", "--out", str(out),
                                                     "--fail", "check"]))
    assert calls == ["check"] and not (tmp_path / "x").exists()
    assert "refused by run" in _one_line(run_cli(["probe", "--out", str(out), "--fail", "run"]))
    assert calls == ["check", "check", "run"] and not (tmp_path / "x").exists()
    assert run_cli(["probe", "--out", str(out)])[0] == 0
    assert (out / "logs" / "deep").is_dir()  # a success keeps what it made
    mine = tmp_path / "mine"
    mine.mkdir()
    run_cli(["probe", "--out", str(mine), "--fail", "run"])
    assert mine.is_dir()  # existed before: never removed


def test_argparse_errors_are_one_line():
    case = run_cli(["evaluate", "--policy", "round_robin", "--episodes", "0"])
    line = _one_line(case)
    assert line == ("coopnav: error: evaluate: argument --episodes: must be a positive "
                    "integer, got '0' (see coopnav evaluate --help)")
    assert "invalid choice" in _one_line(run_cli(["nope"]))


# ------------------------------------------------------------ pickling
def _random_actions(env, rng):
    return {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}


@pytest.mark.parametrize("task", [None] + TASKS)
def test_parallel_env_pickles_mid_episode_and_continues_bit_for_bit(task):
    kw = {} if task is None else {"task": task}
    env = parallel_env(**kw)
    env.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(_random_actions(env, rng))
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(4):
        acts = _random_actions(env, rng)
        a, b = env.step(acts), copy.step(acts)
        for x, y in zip(a, b):
            assert x.keys() == y.keys()
            for k in x:
                assert np.array_equal(x[k], y[k]) if isinstance(x[k], np.ndarray) else \
                    _same(x[k], y[k])
    # the next unseeded episode is drawn from the same generator state too
    assert np.array_equal(env.reset()[0]["cauv"], copy.reset()[0]["cauv"])


def _same(x, y) -> bool:
    if isinstance(x, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    if isinstance(x, np.ndarray):
        return np.array_equal(x, y)
    return x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))


@pytest.mark.parametrize("task", [None] + TASKS)
def test_gym_and_vector_envs_pickle_mid_episode_and_continue_bit_for_bit(task):
    env = gym.make(task or "coopnav/Scheduling-v0")
    env.reset(seed=5)
    act = env.action_space.sample()
    env.step(act)
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        a, b = env.step(act), copy.step(act)
        assert np.array_equal(a[0], b[0]) and a[1] == b[1] and _same(a[4], b[4])
    venv = CoopNavVectorEnv(num_envs=3, **({} if task is None else {"task": task}))
    venv.reset(seed=[1, 2, 3])
    acts = np.zeros((3, venv.n_fauvs + 1), np.int64)
    acts[:, 0] = [1, 2, 0]
    venv.step(acts)
    vcopy = pickle.loads(pickle.dumps(venv))
    for _ in range(3):
        a, b = venv.step(acts), vcopy.step(acts)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_a_rendering_env_pickles_after_render():
    env = parallel_env(estimator="prediction", render_mode="rgb_array", mission_time=50.0)
    env.reset(seed=0)
    env.step({a: 0 for a in env.agents})
    frame = env.render()
    copy = pickle.loads(pickle.dumps(env))
    assert np.array_equal(copy.render(), frame)


def _make_paper_env():
    return gym.make("coopnav/Paper-v1", mission_time=30.0)


def test_gymnasium_async_vector_env_runs_coopnav_envs():
    from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

    fns = [_make_paper_env] * 2
    sync, par = SyncVectorEnv(fns), AsyncVectorEnv(fns, context="spawn")
    try:
        acts = np.zeros((2, 4), np.int64)
        acts[:, 0] = [1, 2]
        a, b = sync.reset(seed=[3, 4]), par.reset(seed=[3, 4])
        assert np.array_equal(a[0], b[0])
        for _ in range(3):
            a, b = sync.step(acts), par.step(acts)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    finally:
        sync.close()
        par.close()


def test_sb3_subproc_vec_env_runs_coopnav_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [_make_paper_env] * 2
    dummy, sub = DummyVecEnv(fns), SubprocVecEnv(fns, start_method="spawn")
    try:
        dummy.seed(7)
        sub.seed(7)
        assert np.array_equal(dummy.reset(), sub.reset())
        acts = np.array([[1, 0, 0, 1], [3, 1, 0, 0]])
        for _ in range(3):
            a, b = dummy.step(acts), sub.step(acts)
            assert np.array_equal(a[0], b[0])
            assert np.array_equal(a[1], b[1].astype(np.float32))  # DummyVecEnv's buffer
    finally:
        dummy.close()
        sub.close()


# ------------------------------------------------------------ the AEC view
def test_aec_view_checks_each_action_at_its_turn_and_stays_usable():
    par = parallel_env(task="coopnav/Paper-v1")
    aec = aec_env(task="coopnav/Paper-v1")
    par.reset(seed=2)
    aec.reset(seed=2)
    rng = np.random.default_rng(1)
    rewards = []
    for _ in range(6):
        acts = _random_actions(par, rng)
        _, r, *_ = par.step(acts)
        for agent in list(aec.agents):
            assert aec.agent_selection == agent
            bad = 9 if agent == "cauv" else 2
            with pytest.raises(ValueError, match=f"action for '{agent}' must be an integer"):
                aec.step(bad)
            with pytest.raises(ValueError, match="must be an integer"):
                aec.step(1.5)
            assert aec.agent_selection == agent  # still this agent's turn
            aec.step(acts[agent])
        rewards.append((r["cauv"], aec.rewards["cauv"]))
    assert all(a == b for a, b in rewards)  # the same episode as the parallel env's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        from pettingzoo.test import api_test

        api_test(aec_env(task="coopnav/Paper-v1", mission_time=50.0), num_cycles=20)


# ------------------------------------------------------------ policy flags
@pytest.mark.parametrize("flags,msg", [
    (["--policy", "periodic", "--surfacing-per-hour", "-1"],
     "--surfacing-per-hour must be a finite number > 0, got -1.0"),
    (["--policy", "periodic", "--task", "coopnav/Paper-v1", "--surfacing-per-hour", "-1"],
     "--surfacing-per-hour must be a finite number > 0"),
    (["--policy", "greedy", "--surfacing-per-hour", "500"],
     "--surfacing-per-hour applies to --policy periodic only, got --policy greedy"),
    (["--policy", "fig8", "--threshold", "2"],
     "--threshold applies to --policy greedy only, got --policy fig8"),
    (["--policy", "greedy", "--threshold", "nan"], "--threshold must be a finite number >= 0"),
])
def test_policy_flags_are_used_or_refused(flags, msg, tmp_path):
    case = run_cli(["evaluate", "--episodes", "1", "--out", str(tmp_path / "r.json")] + flags)
    assert msg in _one_line(case)
    assert list(tmp_path.iterdir()) == []


def test_periodic_rate_given_with_a_task_is_used():
    import argparse

    from agents.commands import evaluate

    p = argparse.ArgumentParser()
    evaluate.add_arguments(p)
    base = ["--policy", "periodic", "--task", "coopnav/Paper-v1"]
    assert evaluate._setup(p.parse_args(base))[3] == {"surfacing_seconds_per_hour": "budget"}
    args = p.parse_args(base + ["--surfacing-per-hour", "300"])
    assert evaluate._setup(args)[3] == {"surfacing_seconds_per_hour": 300.0}
    args = p.parse_args(["--policy", "periodic"])
    assert evaluate._setup(args)[3] == {"surfacing_seconds_per_hour": 750.0}


# ------------------------------------------------------------ file modes
@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_output_files_honour_the_umask(mask, mode, tmp_path):
    old = os.umask(mask)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        atomic_write_json(tmp_path / "b.json", {"a": 1})
        with OutputDir(tmp_path / "run") as out:
            out.write_json("r.json", {})
    finally:
        os.umask(old)
    for p in (tmp_path / "a.txt", tmp_path / "b.json", tmp_path / "run" / "r.json"):
        assert stat.S_IMODE(p.stat().st_mode) == mode, p
    assert stat.S_IMODE((tmp_path / "run").stat().st_mode) == 0o777 & ~mask


def test_replacing_a_file_keeps_its_mode(tmp_path):
    p = tmp_path / "r.json"
    p.write_text("{}")
    os.chmod(p, 0o640)
    atomic_write_json(p, {"b": 2})
    assert stat.S_IMODE(p.stat().st_mode) == 0o640 and json.loads(p.read_text()) == {"b": 2}


# ------------------------------------------------------------ render memory
def test_render_trail_has_a_fixed_size_over_10000_steps():
    env = parallel_env(estimator="prediction", render_mode="rgb_array", n_fauvs=1,
                       observation_time=2.0, mission_time=20000.0)
    env.reset(seed=0)
    trail = env._core.history[0]
    size = trail.nbytes
    acts = {a: 0 for a in env.possible_agents}
    acts["cauv"] = 1
    for _ in range(10000):
        env.step(acts)
    assert env._core.history[0] is trail and trail.nbytes == size
    assert trail.count == trail.capacity == 36001  # the last hour of 0.1 s sub-steps
    truth, est = env._core.frame(0)["truth"], env._core.frame(0)["est"]
    assert truth.shape == est.shape == (36001, 2, 3)
    # the trail ends at the current true pose, in time order
    assert np.array_equal(truth[-1], env._core.world.pose[0])
    step = np.hypot(*np.diff(truth[:, 0, :2], axis=0).T)
    assert step.max() < 0.2  # consecutive 0.1 s sub-steps of a 1 m/s vehicle


def test_render_memory_does_not_grow_once_the_trail_is_full(monkeypatch):
    from coopnav_env import render

    monkeypatch.setattr(render, "TRAIL_SECONDS", 50.0)
    env = parallel_env(estimator="prediction", render_mode="rgb_array", mission_time=6000.0)
    env.reset(seed=0)
    acts = {a: 0 for a in env.possible_agents}
    for _ in range(20):  # the trail (50 s) is full after 10 steps
        env.step(acts)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(500):
        env.step(acts)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert grown < 100_000, grown  # the full history grew ~9.6 kB per step (4.8 MB here)
    frame = env.render()
    assert frame.shape[2] == 3 and env._core.frame(0)["truth"].shape[0] == 501


def test_a_whole_episode_is_in_the_trail_when_it_fits():
    from coopnav_env.render import Trail

    rng = np.random.default_rng(0)
    first = rng.normal(size=(3, 3))
    blocks = [rng.normal(size=(5, 3, 3)) for _ in range(7)]
    whole = np.concatenate([first[None]] + blocks)
    t = Trail(first, -first, 36)
    for b in blocks:
        t.add(b, -b)
    truth, est = t.arrays()
    assert np.array_equal(truth, whole) and np.array_equal(est, -whole)
    small = Trail(first, first, 12)
    for b in blocks:
        small.add(b, b)
    assert np.array_equal(small.arrays()[0], whole[-12:])
    small.add(np.ones((20, 3, 3)), np.ones((20, 3, 3)))  # more than it holds at once
    assert np.array_equal(small.arrays()[0], np.ones((12, 3, 3)))


def test_render_module_reads_no_private_attribute_of_another_object():
    tree = ast.parse(Path(coopnav_env.render.__file__).read_text())
    bad = [n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
           and n.attr.startswith("_") and not n.attr.startswith("__")
           and not (isinstance(n.value, ast.Name) and n.value.id == "self")]
    assert bad == []


# ------------------------------------------------------------ minor
@pytest.mark.parametrize("name", ["round_robin", "fig7", "fig8", "periodic", "greedy",
                                  "planner", "privileged", "pretrained",
                                  "pretrained-decentralized"])
def test_non_finite_observations_are_a_value_error_for_every_policy(name):
    from agents.evaluation import make_policy

    pol = make_policy(name, {"task": "coopnav/Spread-v1"}, seed=0)
    env = parallel_env(task="coopnav/Spread-v1")
    obs, _ = env.reset(seed=0)
    if not getattr(pol, "uses_core", False):  # the planners decide from the env's core
        pol.act(obs)  # finite: fine
    for bad in (np.nan, np.inf, -np.inf):
        broken = {a: o.copy() for a, o in obs.items()}
        broken["fauv_2"][1] = bad
        with pytest.raises(ValueError, match="observations must be finite; got 1 NaN or "
                                             "infinite entries"):
            pol.act(broken)
        flat = np.full((2, pol.spec.obs_dim), bad, np.float32)
        with pytest.raises(ValueError, match="observations must be finite"):
            pol.act(flat)


def test_observation_spec_names_the_known_features_agents_and_vehicles():
    spec = make_env_config(task="coopnav/Spread-v1").obs_spec
    obs = np.zeros((2, spec.dim), np.float32)
    with pytest.raises(ValueError, match="unknown own feature 'nope'; allowed: position_std"):
        spec.own(obs, "nope", "cauv")
    with pytest.raises(ValueError, match="unknown agent 'fauv_9'; agents are cauv, fauv_1, "
                                         "fauv_2, fauv_3"):
        spec.agent_slice("fauv_9")
    with pytest.raises(ValueError, match="vehicle must be 'fauvs' or 'cauv', got 'bogus'"):
        spec.own(obs, "surfaced", vehicle="bogus")
    with pytest.raises(ValueError, match="vehicles must be 'fauvs' or 'all', got 'cauv'"):
        spec.own_cols("surfaced", "cauv")
    obs[:, spec.index("cauv.surfaced")] = 1.0
    obs[:, spec.index("fauv_2.surfaced")] = 1.0
    assert spec.own(obs, "surfaced", "cauv").tolist() == [1.0, 1.0]
    assert spec.own(obs, "surfaced").tolist() == [[0.0, 1.0, 0.0]] * 2
    assert spec.agent_slice("fauv_1").start == spec.agent_slice("cauv").stop
