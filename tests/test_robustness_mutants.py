"""Behaviour of the newer modules that the mutation sample found untested.

Each test pins down what a plausible slip in the planner, the observation spec, the tasks,
training and model loading would change (``benchmarks/mutation_sample.py --plan new``),
through public entry points only.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from agents.learned.config import TrainConfig
from agents.learned.config_files import read_config_file
from agents.learned.schema import metas
from agents.planner import LookaheadPlanner
from coopnav_env.cli import main as cli_main
from coopnav_env.env import Core, make_env_config
from coopnav_env.observation import POS_SCALE, RANGE_SCALE, TIME_SCALE, make_spec
from coopnav_env.tasks import Task, get_task, suite_tasks

TASK = "coopnav/Spread-v1"


# ---------------------------------------------------------------------- training configs
def test_an_unknown_key_lists_every_allowed_key_sorted(tmp_path):
    p = tmp_path / "cfg.toml"
    p.write_text(f'task = "{TASK}"\n[central]\ntimesteps = 10\nlearning_rat = 0.1\nseeed = 2\n')
    with pytest.raises(ValueError) as e:
        read_config_file(p, "central", None, TASK)
    msg = str(e.value)
    allowed = sorted(n for n, m in metas(TrainConfig).items() if m.toml)
    assert f"[central]: unknown keys learning_rat, seeed; allowed: {', '.join(allowed)}" in msg
    assert re.search(r"allowed: (\w+, )+\w+$", msg), msg


# ---------------------------------------------------------------------- the planner
def _core(task_id: str, copies: int = 3, seed: int = 5) -> Core:
    t = get_task(task_id)
    cfg = make_env_config(task=task_id, mission_time=t.observation_time * 40)
    core = Core(cfg, copies)
    core.reset([np.random.SeedSequence(seed + b) for b in range(copies)])
    return core


@pytest.mark.parametrize("task_id", ["coopnav/Spread-v1", "coopnav/Paper-v1"])
def test_staged_search_pairs_each_start_with_the_best_other_target(task_id):
    """``search="staged"``: a surfacing start goes with the best-ranked range target of the
    no-event comparison other than the FAUV that starts (it is about to leave depth)."""
    core = _core(task_id)
    pl = LookaheadPlanner(core.config, samples=2, seed=1, search="staged")
    n = core.config.n_fauvs
    for _ in range(39):  # until a slot where events are weighed
        a = pl.act(core.belief_view())
        d = pl.last_decision()
        assert a.shape == (3, 1 + n) and np.all((0 <= a[:, 0]) & (a[:, 0] <= n))
        starts = np.nonzero(d.stage == 1)[0]
        if set(d.start[starts].tolist()) > {0}:
            break
        core.step(a[:, 0], a[:, 1:] == 1)
    else:
        pytest.fail("no surfacing start was weighed in 39 slots")
    for c in starts:
        mine = np.nonzero((d.copy == d.copy[c]) & (d.stage == 0))[0]
        ranked = d.target[mine][np.lexsort((np.arange(len(mine)), d.score[mine]))]
        others = [t for t in ranked.tolist() if t != d.start[c]]
        assert d.target[c] == (others[0] if others else ranked[0]), (c, ranked, d.start[c])
    # a copy that weighed starts chose the lowest score among them
    for b in sorted(set(d.copy[starts].tolist())):
        mine = starts[d.copy[starts] == b]
        assert d.chosen[b] in mine and d.score[d.chosen[b]] == d.score[mine].min()


def test_imagined_futures_draw_the_gyro_biases_of_the_scenarios_prior():
    """The same beliefs under a prior with a small gyro-bias spread (0.05 rad/s) and
    without one: the imagined futures differ, so the candidates' scores do."""
    def decide(std):
        cfg = make_env_config(task="coopnav/Spread-v1", mission_time=200.0,
                              odometry__gyro_bias_std=std)
        core = Core(cfg, 2)
        core.reset([np.random.SeedSequence(5 + b) for b in range(2)])
        pl = LookaheadPlanner(cfg, samples=2, seed=1)
        pl.act(core.belief_view())
        return core.belief_view(), pl.last_decision()

    (v0, d0), (v1, d1) = decide(0.0), decide(0.05)
    np.testing.assert_array_equal(v0.mean, v1.mean)  # the same beliefs at the start
    np.testing.assert_array_equal(v0.cov, v1.cov)
    assert np.all(np.isfinite(d1.score)) and not np.array_equal(d0.score, d1.score)
    assert np.array_equal(decide(0.05)[1].score, d1.score)  # and it is the seeds' draw


def test_the_planner_counts_the_slots_it_imagines():
    core = _core("coopnav/Paper-v1", copies=2)
    pl = LookaheadPlanner(core.config, samples=3, seed=0)
    total = 0
    for _ in range(3):
        a = pl.act(core.belief_view())
        total += 3 * int(pl.last_decision().horizon.sum())  # slots x samples per candidate
        assert pl.simulated_slots == total > 0
        core.step(a[:, 0], a[:, 1:] == 1)


@pytest.mark.parametrize("kw,flag", [({"samples": 0}, "samples"), ({"targets": 0}, "targets"),
                                     ({"horizon": 0}, "horizon"), ({"seed": -1}, "seed"),
                                     ({"surface_stride": 0}, "surface_stride"),
                                     ({"range_horizon": 0}, "range_horizon")])
def test_planner_arguments_are_checked_by_name(kw, flag):
    with pytest.raises(ValueError, match=rf"^{flag}\b"):
        LookaheadPlanner(make_env_config(task="coopnav/Paper-v1"), **kw)


# ---------------------------------------------------------------------- the observation spec
UNITS = {"position_std": "m", "heading_std": "rad", "cov_sx": "m", "cov_sy": "m", "cov_rho": "",
         "report_sx": "m", "report_sy": "m", "report_rho": "", "time_since_fix": "s",
         "time_since_range": "s", "time_since_contact": "s", "last_range": "m", "rel_x": "m",
         "rel_y": "m", "p_deliver": "", "surfaced": "flag", "in_transit": "flag",
         "time_remaining": "s", "budget_remaining": "veh-s"}


@pytest.mark.parametrize("task_id", ["coopnav/Spread-v1", None])
def test_every_feature_has_the_unit_of_its_quantity(task_id):
    spec = make_env_config(**({"task": task_id} if task_id else {})).obs_spec
    for f in spec.to_dict()["features"]:
        assert f["unit"] == UNITS[f["name"].rsplit(".", 1)[-1]], f
    if task_id:  # the docs table: a probability and a correlation are unitless numbers
        table = spec.describe()
        assert table.splitlines()[:2] == ["| name | scale | min | max | meaning |",
                                          "|---|---|---|---|---|"]  # a Markdown table
        assert "| `cauv.fauv_1.p_deliver` | 1 | 0 | 1 | expected delivery" in table
        assert "| `cauv.cov_rho` | 1 | -1 | 1 | own position correlation" in table
        assert "| `cauv.fauv_1.rel_x` | " in table and " m | -10 | 10 | " in table


def test_the_observation_spec_as_a_dict_holds_every_bound_and_scale():
    spec = make_env_config(task="coopnav/Spread-v1").obs_spec
    d = spec.to_dict()
    assert (d["version"], d["n_fauvs"], d["dim"]) == ("v1", 3, spec.dim)
    feats = d["features"]
    assert [f["name"] for f in feats] == [f.name for f in spec.features]
    for key in ("low", "high", "scale", "offset"):
        assert [f[key] for f in feats] == [getattr(f, key) for f in spec.features], key
    np.testing.assert_array_equal([f["low"] for f in feats], spec.low)
    np.testing.assert_array_equal([f["high"] for f in feats], spec.high)


@pytest.mark.parametrize("version", ["v2", "V1", ""])
def test_an_unknown_observation_version_names_the_versions(version):
    with pytest.raises(ValueError, match=rf"observation version must be one of v0, v1, "
                                         rf"got '{version}'$"):
        make_spec(version, 3, 10, 100.0)


# ---------------------------------------------------------------------- distillation
def test_a_distillation_checkpoint_records_its_iteration_and_times(tmp_path):
    out = tmp_path / "d"
    code = cli_main(["train", "--task", TASK, "--method", "distill", "--out", str(out),
                     "--seed", "5", "--n-envs", "2", "--mission-time", "50",
                     "--distill-first-episodes", "1", "--distill-iterations", "1",
                     "--distill-episodes", "1", "--distill-epochs", "1", "--quiet"])
    assert code == 0
    states = [json.loads(p.read_text()) for p in sorted((out / "checkpoints").glob("*.json"))]
    assert [s["num_timesteps"] for s in states] == [10, 20]  # 2 copies x 5 slots per batch
    meta = json.loads((out / "model.json").read_text())
    for s, it in zip(states, meta["distill"]["iterations"]):
        assert s["iteration"] == it and s["episode_batches"] >= 1
        assert 0 < s["cpu_seconds"] <= meta["cpu_seconds"] and 0 < s["wall_seconds"]
    assert states[0]["cpu_seconds"] <= states[1]["cpu_seconds"]


# ---------------------------------------------------------------------- the tasks
def test_a_task_without_scales_of_its_own_observes_at_the_v0_scales():
    base = get_task("coopnav/Paper-v1")
    t = Task(name="ScalesProbe", version=1, description="default scales",
             scenario=base.scenario.with_(duration=50.0))
    assert (t.pos_scale, t.time_scale, t.range_scale) == (POS_SCALE, TIME_SCALE, RANGE_SCALE)
    assert (t.observation, t.estimator, t.surfacing_budget) == ("v1", "alg2", math.inf)
    assert (t.reward_mode, t.team_reward, t.surfacing_cost) == ("error", False, 0.0)


@pytest.mark.parametrize("task_id", [t.id for t in suite_tasks()])
def test_every_task_cites_its_sources(task_id):
    t = get_task(task_id)
    assert t.sources and all(isinstance(s, str) and len(s) > 20 for s in t.sources), t.sources
    assert len(set(t.sources)) == len(t.sources)


def test_spread_is_the_scenario_its_description_states():
    """A v1 task is frozen: its scenario is what its description and docstring say."""
    t = get_task("coopnav/Spread-v1")
    spacing, r50 = map(float, re.search(r"lanes (\d+) m apart.*50 % at (\d+) m",
                                        t.description).groups())
    sc = t.scenario
    assert (sc.mission.kind, sc.mission.spacing, sc.acoustic.range50) == ("lanes", spacing, r50)
    assert (sc.duration, sc.observation_time, sc.n_auvs) == (1800.0, 10.0, 4)
    assert (sc.mission.speed, sc.acoustic.range_width, sc.gps.acquisition_time) == \
        (1.5, 100.0, 30.0)


def test_every_training_progress_bar_ends_full(tmp_path, monkeypatch):
    """The warm start's and the distillation's bars count slots: each one's updates add up
    to the total it announced."""
    import coopnav_env.runner as runner
    from agents.learned.run import train

    bars = []

    class Bar:
        def __init__(self, total, desc, enabled):
            self.total, self.desc, self.done = total, desc, 0
            bars.append(self)

        def update(self, n=1):
            self.done += n

        def close(self):
            pass

    monkeypatch.setattr(runner, "progress_bar", Bar)
    base = dict(estimator="prediction", n_envs=2, n_steps=10, n_epochs=1, surfacing_budget=40.0,
                env_kwargs={"mission_time": 50.0}, checkpoint_every=20)
    train(TrainConfig(timesteps=20, out=str(tmp_path / "ppo"), warm_start="greedy",
                      warm_start_episodes=2, warm_start_epochs=1, **base), progress=True)
    train(TrainConfig(timesteps=0, out=str(tmp_path / "distill"), method="distill",
                      distill_teacher="greedy", distill_first_episodes=1, distill_iterations=1,
                      distill_episodes=1, distill_epochs=1, **base), progress=True)
    kinds = {b.desc.split(" (")[0] for b in bars}
    assert {"warm start", "distill"} <= kinds, [b.desc for b in bars]
    for b in bars:
        assert b.total > 0 and b.done == b.total, (b.desc, b.done, b.total)
    warm = next(b for b in bars if b.desc.startswith("warm start"))
    slots = make_env_config(mission_time=50.0).max_steps
    assert warm.total == 2 * slots * 2  # episodes x slots x copies


#: the v1 tasks' episode length, slot and team, as their docstrings state them
V1_TASKS = {"Paper": (600.0, 5.0, 4), "LongCycle": (1800.0, 20.0, 4),
            "Spread": (1800.0, 10.0, 4), "Heterogeneous": (1800.0, 10.0, 4),
            "LargeTeam": (1800.0, 10.0, 8), "DeepSurfacing": (3600.0, 20.0, 4)}


@pytest.mark.parametrize("name", sorted(V1_TASKS))
def test_a_v1_task_is_the_mission_its_docstring_states(name):
    import importlib

    t = get_task(f"coopnav/{name}-v1")
    duration, slot, team = V1_TASKS[name]
    sc = t.scenario
    assert (sc.duration, sc.observation_time, sc.n_auvs) == (duration, slot, team)
    module = re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()
    doc = importlib.import_module(f"coopnav_env.tasks.{module}").__doc__
    assert f"{duration:,.0f} s" in doc and f"{slot:.0f} s" in doc, (name, doc)


def test_a_resumed_run_logs_into_a_new_segment(tmp_path):
    """An interrupted run resumed from its checkpoint keeps the first segment's logs and
    writes its own beside them."""
    from agents.learned.run import train

    out = tmp_path / "run"
    cfg = dict(estimator="prediction", n_envs=2, n_steps=10, n_epochs=1, surfacing_budget=40.0,
               env_kwargs={"mission_time": 50.0}, checkpoint_every=20, out=str(out))
    train(TrainConfig(timesteps=40, **cfg), progress=False)
    first = {p.relative_to(out): p.read_bytes() for p in (out / "logs").rglob("*")
             if p.is_file()}
    assert {p.parts[1] for p in first} == {"segment_00"}
    for p in [out / "model.zip", out / "model.json",
              *sorted((out / "checkpoints").glob("step_0000000040.*"))]:
        p.unlink()  # as if stopped after the first checkpoint
    res = train(TrainConfig(timesteps=40, **cfg), resume=True, progress=False)
    assert res.resumed_from is not None and (out / "model.zip").is_file()
    segs = sorted(p.name for p in (out / "logs").iterdir())
    assert segs == ["segment_00", "segment_01"]
    assert {p: (out / p).read_bytes() for p in first} == first
    assert any((out / "logs" / "segment_01").iterdir())


# ---------------------------------------------------------------------- model loading
def test_a_models_env_arguments_keep_its_budget():
    from agents.learned.artifacts import env_arguments_of, model_meta, pretrained_path

    meta = model_meta(pretrained_path("coopnav/Spread-v1"))
    kw = env_arguments_of(meta)
    assert kw["surfacing_budget"] == meta["env_arguments"]["surfacing_budget"] < math.inf
    assert kw["task"] == "coopnav/Spread-v1"
    fig8 = env_arguments_of({"env_arguments": {"surfacing_budget": "fig8"}})
    assert 0 < fig8["surfacing_budget"] < math.inf  # the marker resolved in the v0 env
    assert env_arguments_of({"env_arguments": {}})["surfacing_budget"] == math.inf
    assert env_arguments_of({"env_arguments": {"surfacing_budget": "Infinity"}})[
        "surfacing_budget"] == math.inf


@pytest.mark.parametrize("shape,words", [((), "the model reads ? input features; this env "
                                                "gives"),
                                         ((7,), "the model reads 7 input features; this env "
                                                "gives")])
def test_a_model_of_another_input_size_is_named(shape, words):
    from types import SimpleNamespace

    from agents.learned.policy import ModelPolicy

    n = 3
    model = SimpleNamespace(action_space=SimpleNamespace(nvec=[n + 1] + [2] * n),
                            observation_space=SimpleNamespace(shape=shape))
    with pytest.raises(ValueError, match=re.escape(words)) as e:
        ModelPolicy(model, {"task": TASK})
    assert "the model belongs to another env" in str(e.value)
    model.action_space.nvec = [n + 1] + [2] * (n + 1)
    with pytest.raises(ValueError, match=r"the model's action space \[4, 2, 2, 2, 2\] does not "
                                         r"fit the env \(MultiDiscrete\(\[4, 2, 2, 2\]\)"):
        ModelPolicy(model, {"task": TASK})
