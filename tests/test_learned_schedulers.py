"""Learned schedulers on the task suite: task training (central and decentralized), the
per-task training configs, and the shipped models."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.evaluation import EVAL_SEED, evaluate_policy, make_policy
from agents.learned.artifacts import load_policy, pretrained_path
from agents.learned.config import TrainConfig
from agents.learned.config_files import task_train_config, train_config_path
from coopnav_env import parallel_env
from coopnav_env.cli import main
from coopnav_env.tasks import get_task, suite_tasks

TASK = "coopnav/Spread-v1"
SHORT = {"mission_time": 100.0}  # 10 slots of 10 s
TINY = ["--n-envs", "8", "--n-steps", "20", "--n-epochs", "2", "--mission-time", "100",
        "--warm-start", "greedy", "--warm-start-episodes", "2", "--warm-start-epochs", "2",
        "--reference", "greedy", "--checkpoint-every", "800", "--teacher-search-episodes", "8",
        "--quiet"]


@pytest.fixture(scope="module", params=["central", "decentralized"])
def tiny(request, tmp_path_factory):
    """A tiny training run on a task through the CLI (a few thousand steps)."""
    out = tmp_path_factory.mktemp("task") / request.param
    code = main(["train", "--task", TASK, "--scheduler", request.param, "--timesteps", "2000",
                 "--out", str(out), "--seed", "5", *TINY])
    assert code == 0
    return request.param, out


def test_task_training_loads_acts_and_keeps_masks_and_budget(tiny):
    scheduler, out = tiny
    meta = json.loads((out / "model.json").read_text())
    assert meta["task"] == TASK and meta["scheduler"] == scheduler
    assert meta["env_arguments"]["task"] == TASK
    assert meta["timesteps"] >= 2000 and meta["warm_start"]["samples"] == 2 * 8 * 10
    # seeds: the search's batch, the warm start's reset + 2 episodes, then PPO's
    assert meta["training_seeds"][0] == 5 * 10**7
    assert meta["training_seed_range"] == [5 * 10**7, 6 * 10**7]
    assert meta["command"].startswith(f"coopnav train --task {TASK}")
    # the teacher's parameters: the best of the config's grid on the first training episodes
    search = meta["teacher_search"]
    assert search["seeds"] == [5 * 10**7, 5 * 10**7 + 8]
    assert meta["advice_kwargs"] == search["best"] == min(
        search["results"], key=lambda r: r["cauv_error_m"])["kwargs"]
    assert meta["advice"] is (scheduler == "central")
    assert 0 < meta["env_share"] < 1 and meta["steps_per_second"] > 0
    assert (out / "checkpoints" / "step_0000000000.zip").is_file()  # the post-warm-start start
    _check_loads_acts_masks_budget(out / "model.zip", TASK, SHORT)


def test_decentralized_actors_read_only_their_own_observation(tiny):
    scheduler, out = tiny
    if scheduler != "decentralized":
        pytest.skip("central actor")
    import torch

    from agents.learned.decentralized import agent_columns

    pol = load_policy(out / "model.zip")
    net = pol.model.policy
    cauv, fauvs = agent_columns(pol.layout)
    rng = np.random.default_rng(0)
    x = torch.as_tensor(rng.uniform(0, 1, (4, pol.spec.obs_dim)), dtype=torch.float32)
    n = pol.spec.n_fauvs
    with torch.no_grad():
        base = net.action_net(net.mlp_extractor.forward_actor(x))
        for i, cols in enumerate(fauvs):
            y = x.clone()
            others = [c for c in range(x.shape[1]) if c not in cols]
            y[:, others] = torch.as_tensor(rng.uniform(0, 1, (4, len(others))),
                                           dtype=torch.float32)
            out_y = net.action_net(net.mlp_extractor.forward_actor(y))
            k = n + 1 + 2 * i
            torch.testing.assert_close(out_y[:, k:k + 2], base[:, k:k + 2])  # FAUV i's logits
        z = x.clone()
        fcols = sorted({c for f in fauvs for c in f})
        z[:, fcols] = 0.5
        torch.testing.assert_close(net.action_net(net.mlp_extractor.forward_actor(z))[:, :n + 1],
                                   base[:, :n + 1])  # the CAUV's logits: its own block only
    assert sorted(cauv + [c for f in fauvs for c in f]) == list(range(pol.spec.obs_dim))
    # the FAUV head is one network shared by every FAUV
    assert net.action_net.fauv.weight.shape == (2, net.hidden[-1])


def test_cli_flags_override_the_task_config(tmp_path):
    import argparse

    from agents.commands.train import add_arguments, config_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    file_cfg = task_train_config(TASK)
    assert file_cfg["timesteps"] > 0 and file_cfg["warm_start"] == "greedy"
    args = p.parse_args(["--task", "Spread-v1", "--out", str(tmp_path), "--n-envs", "4",
                         "--learning-rate", "0.5"])
    cfg, origins = config_from_args(args)
    assert isinstance(cfg, TrainConfig) and cfg.task == TASK
    assert cfg.n_envs == 4 and cfg.learning_rate == 0.5  # flags win
    assert cfg.timesteps == file_cfg["timesteps"] and cfg.reference == file_cfg["reference"]
    # where each value came from, for the messages
    assert origins["n_envs"] == "--n-envs"
    assert origins["timesteps"].endswith("Spread-v1.toml: [central] timesteps")
    assert origins["teacher_search"].endswith("Spread-v1.toml: [central.teacher_search]")
    cfg.validate(origins)
    assert cfg.surfacing_budget == "task"
    assert "--n-envs 4" in cfg.command
    with pytest.raises(ValueError, match="scheduler must be one of central, decentralized"):
        task_train_config(TASK, "swarm")
    with pytest.raises(ValueError, match="task must be one of"):
        TrainConfig(timesteps=10, out=str(tmp_path), task="coopnav/Nope-v1").validate()
    # the Fig. 8 bound works on a task too: the bound in the task's env
    from agents.schedules import fig8_budget

    fig8 = TrainConfig(timesteps=10, out=str(tmp_path), task=TASK, surfacing_budget="fig8")
    assert fig8.env_arguments()["surfacing_budget"] == fig8_budget({"task": TASK}) > 0
    # the library default is the task's budget with a task, Fig. 8's without
    assert TrainConfig(timesteps=10, out="x", task=TASK).env_arguments()["surfacing_budget"] \
        == get_task(TASK).surfacing_budget
    assert TrainConfig(timesteps=10, out="x").env_arguments()["surfacing_budget"] == \
        fig8_budget({"estimator": "alg2"})


def test_every_task_has_a_training_config():
    for task in suite_tasks():
        p = train_config_path(task)
        assert p.is_file(), p
        cfg = task_train_config(task, "central")
        TrainConfig(timesteps=cfg.pop("timesteps"), out="x", task=task.id, **cfg).validate()


SHIPPED = sorted(t.id.split("/")[1] for t in suite_tasks())


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_models_load_and_record_their_training(name):
    task = f"coopnav/{name}"
    for kind, policy in (("central", "pretrained"),
                         ("decentralized", "pretrained-decentralized")):
        path = pretrained_path(task, kind)  # every task ships both
        assert path.stat().st_size < 1_000_000  # a few hundred kB
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["task"] == task and meta["scheduler"] == kind
        assert meta["command"].startswith("coopnav train --task")
        lo, hi = meta["training_seed_range"]
        assert hi <= EVAL_SEED
        pol = make_policy(policy, {"task": task})
        env = parallel_env(task=task)
        obs, _ = env.reset(seed=EVAL_SEED)
        a = pol.act(obs)
        assert set(a) == set(env.possible_agents)
        # evaluation refuses the model's training seeds
        assert main(["evaluate", "--task", task, "--policy", policy, "--episodes", "2",
                     "--seed", str(lo), "--quiet"]) == 2


def test_pretrained_needs_a_task_and_a_shipped_model():
    with pytest.raises(ValueError, match="needs a task"):
        make_policy("pretrained", {"estimator": "alg2"})
    assert main(["evaluate", "--policy", "pretrained", "--episodes", "2", "--quiet"]) == 2


def test_advice_features_and_the_teacher_data_cache(tmp_path):
    from agents.learned.distill import teacher_data
    from agents.learned.env import TrainingVectorEnv
    from agents.learned.features import advice_features
    from agents.learned.teacher import teacher_policy

    kw = {"task": TASK, "mission_time": 30.0}  # 3 slots
    venv = TrainingVectorEnv(num_envs=2, train_seed=7, reference="greedy", advice=True, **kw)
    obs, _ = venv.reset()
    D = venv.policy_spec.obs_dim
    n = venv.n_fauvs
    assert obs.shape == (2, D + 2 * n + 1)
    assert venv.single_observation_space.contains(obs[0])
    np.testing.assert_array_equal(obs[:, :D], venv.raw_obs)
    greedy = make_policy("greedy", kw)
    np.testing.assert_array_equal(obs[:, D:], advice_features(greedy, venv.raw_obs))
    assert (obs[:, D:D + n + 1].sum(axis=1) == 1).all()  # the range target, one-hot

    cache = tmp_path / "planner.npz"
    first = venv.episode_batches
    X, A, R = teacher_data(venv, teacher_policy("planner", venv.config), 1, 0.99, cache=cache)
    assert cache.is_file() and X.shape == (2 * 3, D + 2 * n + 1) and A.shape == (6, 1 + n)
    venv2 = TrainingVectorEnv(num_envs=2, train_seed=7, reference="greedy", advice=True, **kw)
    venv2.reset()
    assert venv2.episode_batches == first
    X2, A2, R2 = teacher_data(venv2, teacher_policy("planner", venv2.config), 1, 0.99,
                              cache=cache)
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_array_equal(X2, X)
    assert venv2.episode_batches == venv.episode_batches  # the seed counter moved on
    with pytest.raises(ValueError,
                       match="distill_teacher must be one of greedy, planner, got 'oracle'"):
        teacher_policy("oracle", venv.config)


def test_the_supersuit_route_needs_padding():
    """What PettingZoo users try first: SuperSuit's vec env wants one observation and action
    space for every agent (the CAUV's and the FAUVs' differ), so it needs padding; its
    vec env then has no ``seed`` (seed through the env, not ``PPO(seed=...)``)."""
    ss = pytest.importorskip("supersuit")
    with pytest.raises(AssertionError, match="observation spaces not consistent"):
        ss.pettingzoo_env_to_vec_env_v1(parallel_env(task=TASK))
    padded = ss.pad_action_space_v0(ss.pad_observations_v0(parallel_env(task=TASK)))
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(padded), 2, num_cpus=0,
                                base_class="stable_baselines3")
    assert vec.num_envs == 2 * 4  # 2 copies x 4 agents, one shared policy for all of them
    with pytest.raises(AttributeError, match="'ConcatVecEnv' object has no attribute 'seed'"):
        vec.seed(0)
    vec.close()


def _check_loads_acts_masks_budget(path, task, short):
    """A trained model loads, acts in the PettingZoo env within the action masks, and keeps
    to the task's surfacing budget."""
    pol = load_policy(path)
    budget = pol.spec.surfacing_budget
    kw = {"task": task, **short}
    env = parallel_env(**kw)
    obs, infos = env.reset(seed=EVAL_SEED)
    while env.agents:
        a = pol.act(obs)
        for agent, v in a.items():
            assert env.action_space(agent).contains(v)
            assert infos[agent]["action_mask"][v] == 1, (agent, v)
        obs, _, _, _, infos = env.step(a)
    res = evaluate_policy(pol, episodes=8, seed=EVAL_SEED, env_kwargs=kw, n_envs=8)
    assert res.per_episode["surfacing_seconds"].max() <= budget + 1e-9
    assert np.isfinite(res.per_episode["cauv_error_m"]).all()
    return res


@pytest.mark.parametrize("scheduler", ["central", "decentralized"])
def test_tiny_distillation_of_the_planner(tmp_path, scheduler):
    """coopnav train --method distill: the planner labels every slot, the student plays
    more and more of them (DAgger), one checkpoint per iteration; the model loads, acts,
    keeps the masks and the budget."""
    out = tmp_path / "distill"
    code = main(["train", "--task", TASK, "--scheduler", scheduler, "--method", "distill",
                 "--out", str(out), "--seed", "5", "--n-envs", "4", "--mission-time", "100",
                 "--distill-first-episodes", "1", "--distill-iterations", "2",
                 "--distill-episodes", "1", "--distill-epochs", "2", "--quiet"])
    assert code == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["method"] == "distill" and meta["scheduler"] == scheduler
    its = meta["distill"]["iterations"]
    assert [it["teacher_probability"] for it in its] == [1.0, 0.5, 0.25]
    assert [it["samples"] for it in its] == [40, 80, 120]  # aggregated: 4 copies x 10 slots
    assert its[0]["agreement_before_fit"] is None  # the teacher played alone
    assert all(0 <= it["agreement_before_fit"] <= 1 for it in its[1:])
    assert meta["timesteps"] == 120 and meta["teacher_share"] > 0
    assert 0 < meta["env_share"] < 1 and meta["steps_per_second"] > 0
    assert meta["wall_seconds"] >= meta["collection_seconds"] > 0
    lo, hi = meta["training_seeds"]
    assert lo == 5 * 10**7 and lo + 3 * 4 <= hi <= 6 * 10**7  # 3 batches (+ the next reset)
    assert "--method distill" in meta["command"]
    ckpts = sorted(p.name for p in (out / "checkpoints").glob("step_*.zip"))
    assert ckpts == ["step_0000000040.zip", "step_0000000080.zip", "step_0000000120.zip"]
    state = json.loads((out / "checkpoints" / "step_0000000120.json").read_text())
    assert state["num_timesteps"] == 120 and state["wall_seconds"] > 0
    _check_loads_acts_masks_budget(out / "model.zip", TASK, SHORT)


def test_distillation_learns_a_deterministic_teacher():
    """With greedy as the teacher (a function of the observation) the student's deterministic
    actions come to agree with the teacher's on the slots the student itself plays."""
    from agents.learned.distill import distill
    from agents.learned.env import TrainingVectorEnv
    from agents.learned.model import new_model
    from agents.learned.teacher import teacher_policy

    cfg = TrainConfig(timesteps=0, out="x", method="distill", task=TASK, n_envs=16,
                      n_steps=10, advice=True, surfacing_budget="task")
    cfg.validate()
    venv = TrainingVectorEnv(num_envs=16, train_seed=3, advice=True,
                             **{**cfg.env_arguments(), "mission_time": 100.0})
    import torch

    from coopnav_env.vector_env import SB3VecEnv

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = new_model(cfg, SB3VecEnv(vector_env=venv), venv)
        info = distill(model, venv, teacher_policy("greedy", venv.config), iterations=3,
                       first_episodes=2, episodes=2, beta=0.5, epochs=15, lr=3e-3, batch=128,
                       weight_cap=20.0)
    finally:
        torch.set_num_threads(threads)
    agree = [it["agreement_before_fit"] for it in info["iterations"][1:]]
    assert agree[-1] > 0.9, agree  # slots where any component decides something


def test_distill_config_and_its_errors(tmp_path):
    deep = "coopnav/DeepSurfacing-v1"
    d = task_train_config(deep)
    assert d["method"] == "distill" and d["timesteps"] == 0 and d["distill_iterations"] >= 1
    p = task_train_config(deep, method="ppo")
    assert p["method"] == "ppo" and p["timesteps"] > 0
    assert not any(k.startswith("distill_") for k in p)  # the sub-table is distill's only
    assert task_train_config(TASK)["method"] == "ppo"
    with pytest.raises(ValueError, match="method must be one of ppo, distill"):
        task_train_config(deep, method="dagger")
    with pytest.raises(ValueError, match="method must be one of ppo, distill"):
        TrainConfig(timesteps=10, out=str(tmp_path), method="bc").validate()
    with pytest.raises(ValueError, match="timesteps must be 0 with method 'distill'"):
        TrainConfig(timesteps=10, out=str(tmp_path), task=TASK, method="distill").validate()
    with pytest.raises(ValueError, match=r"distill_beta must be a finite number in \[0, 1\]"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    distill_beta=1.5).validate()
    with pytest.raises(ValueError, match="distill_teacher must be one of greedy, planner"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    distill_teacher="oracle").validate()


def test_advice_candidates_are_the_planners_choice_set():
    """advice_candidates: the greedy's normalized line-of-sight gains and its surfacing
    eligibility follow the proposal in the policy's input (4 n + 1 features)."""
    from agents.learned.env import TrainingVectorEnv
    from agents.learned.features import advice_features, advice_size

    kw = {"task": TASK, "mission_time": 200.0}
    venv = TrainingVectorEnv(num_envs=4, train_seed=7, advice=True, advice_candidates=True,
                             **kw)
    obs, _ = venv.reset()
    D, n = venv.policy_spec.obs_dim, venv.n_fauvs
    assert advice_size(n, True) == 4 * n + 1 and advice_size(n) == 2 * n + 1
    greedy = make_policy("greedy", kw)
    seen_eligible = False
    for _ in range(12):
        assert obs.shape == (4, D + 4 * n + 1)
        assert venv.single_observation_space.contains(obs[0])
        raw = venv.raw_obs
        feats = obs[:, D:]
        np.testing.assert_array_equal(feats, advice_features(greedy, raw, candidates=True))
        gain = feats[:, 2 * n + 1:3 * n + 1]
        assert (gain >= 0).all() and (gain <= 1).all()
        g = greedy.gains(raw, update=False)
        has = np.isfinite(g).any(axis=1) & (np.where(np.isfinite(g), g, 0).max(axis=1) > 0)
        np.testing.assert_allclose(gain.max(axis=1)[has], 1.0)
        # the largest gain is the greedy's own range target
        np.testing.assert_array_equal(np.argmax(gain, axis=1)[has] + 1,
                                      np.argmax(feats[:, :n + 1], axis=1)[has])
        cand, _ = greedy.eligible(raw, np.zeros((4, n), np.int64))
        np.testing.assert_array_equal(feats[:, 3 * n + 1:], cand)
        seen_eligible |= bool(cand.any())
        obs, *_ = venv.step(np.zeros((4, 1 + n), np.int64))
    assert seen_eligible  # the eligibility features were exercised


def test_surfacing_is_taught_only_where_the_planner_weighs_it():
    """distill_surface_slots="teacher": the FAUVs' commands count only in the slots where the
    planner compares surfacing events (every surface_stride slots); the range target counts
    in every slot."""
    from agents.learned.distill import relevant
    from agents.learned.env import TrainingVectorEnv
    from agents.learned.teacher import teacher_policy

    venv = TrainingVectorEnv(num_envs=3, train_seed=2, task="coopnav/DeepSurfacing-v1",
                             mission_time=400.0)
    planner = teacher_policy("planner", venv.config)
    stride = planner.surface_stride
    assert stride > 1
    venv.reset()
    n = venv.n_fauvs
    for slot in range(2 * stride + 1):
        raw = venv.raw_obs
        every = relevant(venv, raw)
        if slot == 0:  # no decision yet: every slot counts
            assert (relevant(venv, raw, planner) == every).all()
        planner.act(venv.belief_view())  # as in distill: the teacher decides, then relevant
        taught = relevant(venv, raw, planner)
        assert venv.core.steps == slot
        assert taught[:, 0].all()
        if slot % stride == 0:
            np.testing.assert_array_equal(taught, every)
            assert every[:, 1:].any()
        else:
            assert not taught[:, 1:].any()
        venv.step(np.zeros((3, 1 + n), np.int64))
    with pytest.raises(ValueError, match="distill_surface_slots must be one of all, teacher"):
        TrainConfig(timesteps=0, out="x", task=TASK, method="distill",
                    distill_surface_slots="stride").validate()


def test_decentralized_candidates_give_each_fauv_only_its_own_grant(tmp_path):
    """With advice_candidates the shared FAUV actor of FAUV i reads its own block and its own
    eligibility feature (its std condition and the CAUV's grant), nothing else; the CAUV's
    actor reads only its own observation. Without advice, advice_candidates is refused."""
    import torch

    from agents.learned.decentralized import agent_columns
    from agents.learned.env import TrainingVectorEnv
    from agents.learned.model import new_model
    from coopnav_env.vector_env import SB3VecEnv

    cfg = TrainConfig(timesteps=0, out=str(tmp_path), method="distill", task=TASK,
                      scheduler="decentralized", n_envs=2, n_steps=10, advice=True,
                      advice_candidates=True, surfacing_budget="task")
    cfg.validate()
    venv = TrainingVectorEnv(num_envs=2, train_seed=3, advice=True, advice_candidates=True,
                             **{**cfg.env_arguments(), "mission_time": 100.0})
    model = new_model(cfg, SB3VecEnv(vector_env=venv), venv)
    net = model.policy
    cauv, fauvs = agent_columns(venv.policy_spec.layout)
    D, n = venv.policy_spec.obs_dim, venv.n_fauvs
    assert net.cauv_cols == cauv
    assert net.fauv_cols == [f + [D + 3 * n + 1 + i] for i, f in enumerate(fauvs)]
    x = torch.rand(3, D + 4 * n + 1)
    with torch.no_grad():
        base = net.action_net(net.mlp_extractor.forward_actor(x))
        y = x.clone()
        y[:, D + 3 * n + 1] = 1.0 - y[:, D + 3 * n + 1]  # FAUV 1's eligibility only
        out = net.action_net(net.mlp_extractor.forward_actor(y))
    assert not torch.allclose(out[:, n + 1:n + 3], base[:, n + 1:n + 3])
    torch.testing.assert_close(out[:, :n + 1], base[:, :n + 1])
    torch.testing.assert_close(out[:, n + 3:], base[:, n + 3:])
    with pytest.raises(ValueError, match="advice_candidates needs advice = true"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    advice_candidates=True).validate()
    with pytest.raises(ValueError, match="advice_candidates needs advice=True"):
        TrainingVectorEnv(num_envs=1, task=TASK, advice_candidates=True)


def test_planner_start_values_agree_with_its_choice():
    """PlannerDecision.start_values: the start it chose has the largest value (>= 0); when
    it chose none, no candidate start has a positive value; a FAUV it did not weigh has 0."""
    from agents.learned.env import TrainingVectorEnv
    from agents.learned.teacher import teacher_policy

    venv = TrainingVectorEnv(num_envs=8, train_seed=4, task=TASK, mission_time=400.0)
    planner = teacher_policy("planner", venv.config)
    planner.reset()
    venv.reset()
    weighed = 0
    for _ in range(venv.config.max_steps - 1):
        a = planner.act(venv.belief_view())
        value, cand = planner.last_decision().start_values(venv.n_fauvs)
        ls = planner.last_decision().padded(np.inf)
        chosen = ls["start"][np.arange(8), np.argmin(ls["score"], axis=1)]
        assert (value[~cand] == 0).all()
        for b in np.nonzero(cand.any(axis=1))[0]:
            weighed += 1
            v = np.where(cand[b], value[b], -np.inf)
            if chosen[b] > 0:
                assert v[chosen[b] - 1] == v.max() and v.max() >= 0
            else:
                assert v.max() <= 0
        venv.step(a)
    assert weighed > 0  # some slots weighed a surfacing start


def test_value_labels_train_and_are_recorded(tmp_path):
    """distill_surface_labels="value": a tiny distillation runs, records the soft labels'
    temperature scale (a positive number once the planner weighed a start), and loads."""
    out = tmp_path / "value"
    code = main(["train", "--task", TASK, "--method", "distill", "--out", str(out),
                 "--seed", "5", "--n-envs", "8", "--mission-time", "400",
                 "--advice-candidates", "--distill-surface-slots", "teacher",
                 "--distill-surface-labels", "value", "--distill-first-episodes", "1",
                 "--distill-iterations", "1", "--distill-episodes", "1",
                 "--distill-epochs", "2", "--quiet"])
    assert code == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["config"]["distill_surface_labels"] == "value" and meta["advice_candidates"]
    scales = [it["temperature_scale"] for it in meta["distill"]["iterations"]]
    assert all(s is not None and s > 0 for s in scales), scales
    _check_loads_acts_masks_budget(out / "model.zip", TASK, SHORT)
    with pytest.raises(ValueError, match="distill_surface_labels must be one of action, value"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    distill_surface_labels="soft").validate()
    with pytest.raises(ValueError, match="distill_surface_labels 'value' needs distill_teacher"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    distill_surface_labels="value", distill_teacher="greedy").validate()


def test_the_teacher_search_refines_its_finalists_on_more_episodes():
    """top/refine: the `top` best of the first round play `refine` more episodes (the next
    seeds) and the lowest mean over all of a finalist's episodes wins."""
    from agents.learned.teacher import search_teacher
    from coopnav_env.env import make_env_config

    task = "coopnav/Paper-v1"
    grid = {"threshold_m": [0.3, 1.0, 3.0]}
    seed, episodes, refine = 5 * 10**7, 3, 4
    out = search_teacher(make_env_config(task=task), grid, seed, episodes, top=2,
                         refine=refine)
    assert out["seeds"] == [seed, seed + episodes + refine]
    res = out["results"]
    assert [r["kwargs"] for r in res] == [{"threshold_m": t} for t in grid["threshold_m"]]
    ranked = sorted(res, key=lambda r: r["cauv_error_m"])
    finalists, rest = ranked[:2], ranked[2:]
    assert all("refined_cauv_error_m" in r for r in finalists)
    assert not any("refined_cauv_error_m" in r for r in rest)
    kw = {"task": task}
    for r in finalists:  # the refined mean, recomputed on the refinement's own seeds
        more = evaluate_policy(make_policy("greedy", kw, **r["kwargs"]), episodes=refine,
                               seed=seed + episodes, env_kwargs=kw)
        assert r["refined_cauv_error_m"] == pytest.approx(
            (r["cauv_error_m"] * episodes + more.mean("cauv_error_m") * refine)
            / (episodes + refine), rel=1e-12)
    assert out["best"] == min(finalists, key=lambda r: r["refined_cauv_error_m"])["kwargs"]
    plain = search_teacher(make_env_config(task=task), grid, seed, episodes)
    assert plain["seeds"] == [seed, seed + episodes]
    assert plain["best"] == ranked[0]["kwargs"]


def test_a_curve_is_rebased_on_the_best_fixed_schedule_as_the_table_runs_it(tmp_path):
    """A curve measured against another fixed schedule (the periodic one before it spread
    the task's budget) is re-based exactly in the mean, its CI widened to a bound, and a
    CSV whose level its schedule does not reproduce is refused."""
    import importlib.util
    from pathlib import Path

    from agents.scores import FIXED_SCHEDULES, best_fixed
    from agents.suite import policy_kwargs
    from coopnav_env.tasks import get_task

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location(
        "learned_schedulers", root / "examples" / "learned_schedulers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    task, seed, n = "coopnav/Heterogeneous-v1", 1_100_000_000, 3
    kw = {"task": task}

    def ev(name, **extra):
        return evaluate_policy(make_policy(name, kw, **extra), episodes=n, seed=seed,
                               env_kwargs=kw, n_envs=n)

    old = ev("periodic")  # the task's periodic schedule at its default rate
    runs = {s: ev(s, **policy_kwargs(s)) for s in FIXED_SCHEDULES}
    best = best_fixed(runs, get_task(task).surfacing_budget)
    rows = [{"timesteps": "0", "cauv_error_m": "1.5", "fixed_minus_m": "0.25",
             "ci95_fixed_minus_m": "0.1", "level_best fixed (periodic)": repr(old.mean(
                 "cauv_error_m")), "level_greedy": "1.3"}]
    out = mod.rebase([dict(r) for r in rows], task, n, seed)[0]
    shift = runs[best].per_episode["cauv_error_m"] - old.per_episode["cauv_error_m"]
    assert abs(shift).max() > 0  # the two schedules differ on this task
    assert out[f"level_best fixed ({best})"] == runs[best].mean("cauv_error_m")
    assert out["fixed_minus_m"] == pytest.approx(0.25 + shift.mean(), abs=1e-12)
    assert out["ci95_fixed_minus_m"] > 0.1 and out["ci95_bound"].startswith("rebased from")
    assert out["level_greedy"] == "1.3" and list(out)[4] == f"level_best fixed ({best})"
    rows[0]["level_best fixed (periodic)"] = "1.2345"
    with pytest.raises(SystemExit, match="does not give the CSV's level"):
        mod.rebase(rows, task, n, seed)
