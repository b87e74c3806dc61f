"""SB3 training (short), checkpoints, resume, loading a model, and ``coopnav evaluate``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agents.evaluation import EVAL_SEED, evaluate_policy, make_policy
from agents.learned.artifacts import latest_checkpoint, load_policy
from agents.learned.config import TrainConfig
from agents.learned.env import TrainingVectorEnv
from agents.learned.run import train
from coopnav_env import parallel_env
from coopnav_env.cli import main
from coopnav_env.wrappers import SchedulingEnv

SHORT = dict(mission_time=50.0)  # 10 slots per episode


def small_config(out, timesteps=2400, **kw):
    args = dict(estimator="alg2", n_envs=8, n_steps=30, n_epochs=2, surfacing_budget=40.0,
                env_kwargs=dict(SHORT), checkpoint_every=480)
    return TrainConfig(timesteps=timesteps, out=str(out), **{**args, **kw})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A short training through the CLI (a few thousand steps)."""
    out = tmp_path_factory.mktemp("run") / "ppo"
    code = main(["train", "--algo", "ppo", "--estimator", "alg2", "--timesteps", "3000",
                 "--out", str(out), "--seed", "3", "--n-envs", "8", "--n-steps", "30",
                 "--n-epochs", "2", "--mission-time", "50", "--surfacing-budget", "40",
                 "--checkpoint-every", "480", "--quiet"])
    assert code == 0
    return out


def test_short_training_yields_a_model_that_loads_and_acts(trained):
    out = trained
    for name in ("model.zip", "model.json", "train_config.json"):
        assert (out / name).is_file()
    assert sorted(p.name for p in out.glob(".*")) == []  # no staging leftovers
    meta = json.loads((out / "model.json").read_text())
    assert meta["timesteps"] >= 3000 and meta["algo"] == "ppo"
    assert meta["env_arguments"]["estimator"] == "alg2"
    assert meta["env_arguments"]["surfacing_budget"] == 40.0
    lo, hi = meta["training_seeds"]
    assert (lo, meta["training_seed_range"][1]) == (3 * 10**7, 4 * 10**7) and hi > lo
    assert meta["training_seed_range"][1] <= EVAL_SEED
    ckpts = sorted((out / "checkpoints").glob("step_*.zip"))
    assert len(ckpts) >= 3 and latest_checkpoint(out) == ckpts[-1]
    csvs = list((out / "logs").rglob("progress.csv"))
    assert csvs and "coopnav/cauv_error_m" in csvs[0].read_text().splitlines()[0]
    assert "rollout/ep_rew_mean" in csvs[0].read_text().splitlines()[0]  # VecMonitor episodes
    events = list((out / "logs").rglob("events.out.tfevents.*"))
    try:
        import tensorboard  # noqa: F401  (the `rl` extra installs it)
    except ImportError:
        assert not events  # CSV only, as documented
    else:
        assert events  # TensorBoard logs where installed

    pol = load_policy(out / "model.zip")
    assert pol.spec.surfacing_budget == 40.0 and pol.shield
    # PettingZoo dict, flat and batched observations
    env = parallel_env(estimator="alg2", **SHORT, surfacing_budget=40.0)
    obs, _ = env.reset(seed=EVAL_SEED)
    while env.agents:
        a = pol.act(obs)
        assert set(a) == set(env.possible_agents)
        assert all(env.action_space(k).contains(v) for k, v in a.items())
        obs, *_ = env.step(a)
    senv = SchedulingEnv(estimator="alg2", **SHORT, surfacing_budget=40.0)
    o, _ = senv.reset(seed=EVAL_SEED)
    a = pol.act(o)
    assert a.shape == (4,) and senv.action_space.contains(a)
    batch = np.stack([o, o, o])
    assert pol.actions == "sample"  # a PPO run is meant to act as it trained
    mode = load_policy(out / "model.zip", actions="mode")
    a = mode.act(o)
    np.testing.assert_array_equal(mode.act(batch), np.stack([a, a, a]))  # deterministic
    # a checkpoint loads too (config from the run's train_config.json)
    ck = load_policy(latest_checkpoint(out))
    assert ck.act(batch).shape == (3, 4)


def test_model_policy_respects_the_budget(trained):
    pol = load_policy(trained / "model.zip")
    kw = dict(estimator="alg2", **SHORT, surfacing_budget=40.0)
    res = evaluate_policy(pol, episodes=8, seed=EVAL_SEED, env_kwargs=kw, n_envs=8)
    assert res.per_episode["surfacing_seconds"].max() <= 40.0


def test_training_env_seeds_stay_in_the_training_range():
    venv = TrainingVectorEnv(num_envs=3, train_seed=2, estimator="prediction", mission_time=10.0)
    assert venv.seed_range() == (2 * 10**7, 3 * 10**7)
    obs0, _ = venv.reset()
    for _ in range(4):  # two episodes: the autoreset takes the next batch of seeds
        obs, *_ = venv.step(np.zeros((3, 4), np.int64))
    assert venv.episode_batches == 3
    from coopnav_env.vector_env import CoopNavVectorEnv

    ref = CoopNavVectorEnv(num_envs=3, estimator="prediction", mission_time=10.0)
    ref_obs, _ = ref.reset(seed=[2 * 10**7 + 6, 2 * 10**7 + 7, 2 * 10**7 + 8])
    np.testing.assert_array_equal(obs, ref_obs)  # episode batch 2 = seeds lo + 6 .. lo + 8
    with pytest.raises(ValueError, match="train_seed must be an integer in \\[0, 99\\]"):
        TrainingVectorEnv(num_envs=1, train_seed=100, estimator="prediction")


def test_resume_continues_from_the_latest_checkpoint(tmp_path):
    out = tmp_path / "run"
    cfg = small_config(out, timesteps=1920)
    first = train(cfg, progress=False)
    assert first.timesteps >= 1920
    # simulate an interruption after the second checkpoint: drop what came later
    ckpts = sorted((out / "checkpoints").glob("step_*.zip"))
    keep = ckpts[1]
    kept_state = json.loads(keep.with_suffix(".json").read_text())
    for p in ckpts[2:]:
        p.unlink()
        p.with_suffix(".json").unlink()
    (out / "model.zip").unlink()
    (out / "model.json").unlink()
    with pytest.raises(ValueError, match="already holds a training run; pass --resume"):
        train(small_config(out, timesteps=1920), progress=False)
    with pytest.raises(ValueError, match="--resume: n_envs differs"):
        bad = small_config(out, timesteps=1920)
        bad.n_envs = 4
        bad.batch_size = 0
        train(bad, resume=True, progress=False)
    res = train(small_config(out, timesteps=1920), resume=True, progress=False)
    assert res.resumed_from == str(keep)
    assert res.timesteps >= 1920
    meta = json.loads((out / "model.json").read_text())
    assert meta["resumed_from"] == str(keep)
    # the seed counter continued: no training episode was replayed
    assert meta["training_seeds"][1] > meta["training_seed_range"][0] + \
        kept_state["episode_batches"] * 8
    assert len(list((out / "logs").glob("segment_*"))) == 2
    assert load_policy(out / "model.zip").act(np.zeros((2, 41), np.float32)).shape == (2, 4)


def test_bad_training_arguments(tmp_path):
    with pytest.raises(ValueError, match="seed must be an integer in \\[0, 99\\]"):
        train(small_config(tmp_path / "a", seed=100), progress=False)
    with pytest.raises(ValueError, match="algo must be one of ppo, got 'dqn'"):
        train(small_config(tmp_path / "a", algo="dqn"), progress=False)
    with pytest.raises(ValueError, match="surfacing_budget must be a positive number"):
        train(small_config(tmp_path / "a", surfacing_budget=-1.0), progress=False)
    with pytest.raises(ValueError, match="--resume: .* not found"):
        train(small_config(tmp_path / "b"), resume=True, progress=False)
    assert main(["train", "--timesteps", "10", "--out", str(tmp_path / "c"), "--seed",
                 "-1"]) == 2


# --------------------------------------------------------------------------- evaluate
REQUIRED = {"policy": str, "episodes": int, "mean_cauv_error_m": float,
            "mean_fauv_error_m": float, "surfacing_seconds": float, "reward": float}


def run_json(capsys, *args):
    assert main(["evaluate", *args, "--json", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("policy", ["round_robin", "fig7", "fig8", "greedy", "periodic"])
def test_evaluate_json_structure(capsys, policy):
    d = run_json(capsys, "--policy", policy, "--episodes", "6", "--seed", "123",
                 "--mission-time", "100", "--estimator", "prediction")
    for k, t in REQUIRED.items():
        assert isinstance(d[k], t), k
    assert d["policy"] == policy and d["episodes"] == 6
    for k in ("cauv_error_m", "fauv_error_m", "surfacing_seconds", "reward"):
        assert math.isfinite(d[f"ci95_{k}"]) and d[f"ci95_{k}"] >= 0
    assert d["seeds"] == [123, 128]
    assert d["mean_cauv_error_m"] > 0 and d["reward"] < 0
    if policy == "round_robin":
        assert d["surfacing_seconds"] == 0.0
    if policy == "fig7":
        assert d["surfacing_seconds"] == pytest.approx(100.0)


def test_evaluate_matches_the_library_and_writes_out(capsys, tmp_path):
    out = tmp_path / "eval.json"
    d = run_json(capsys, "--policy", "fig8", "--episodes", "5", "--seed", "7", "--mission-time",
                 "200", "--estimator", "prediction", "--out", str(out), "--n-envs", "2")
    kw = dict(estimator="prediction", mission_time=200.0)
    res = evaluate_policy(make_policy("fig8", kw, seed=7), episodes=5, seed=7, env_kwargs=kw)
    assert d["mean_cauv_error_m"] == pytest.approx(res.mean("cauv_error_m"), rel=1e-12)
    assert json.loads(out.read_text())["mean_cauv_error_m"] == d["mean_cauv_error_m"]
    # a policy's result does not depend on the batch (n_envs 2 vs 5 above)
    assert d["surfacing_seconds"] == pytest.approx(res.mean("surfacing_seconds"))


def test_evaluate_a_model_and_refuse_training_seeds(capsys, trained):
    d = run_json(capsys, "--policy", str(trained / "model.zip"), "--episodes", "4")
    assert d["episodes"] == 4 and d["seed"] == EVAL_SEED
    assert d["env"]["mission_time"] == 50.0 and d["surfacing_seconds"] <= 40.0
    assert main(["evaluate", "--policy", str(trained / "model.zip"), "--episodes", "4",
                 "--seed", str(3 * 10**7 + 2)]) == 2
    err = capsys.readouterr().err
    assert "overlaps the model's training seeds" in err
    assert main(["evaluate", "--policy", str(trained / "nope.zip")]) == 2
    assert "no such model file" in capsys.readouterr().err


def test_evaluate_bad_arguments(capsys):
    assert main(["evaluate", "--policy", "best", "--episodes", "2"]) == 2
    assert "policy must be one of" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "fig8", "--threshold", "1"]) == 2
    assert main(["evaluate", "--policy", "fig8", "--surfacing-budget", "-3"]) == 2
    assert "--surfacing-budget must be a positive number" in capsys.readouterr().err


def test_difference_reward_cancels_for_the_reference_policy():
    """Played by the reference itself, the difference reward is exactly 0 (same seeds,
    same noise), across automatic resets; another policy gets a non-zero one."""
    from agents.schedules import Fig8Schedule, RoundRobin

    venv = TrainingVectorEnv(num_envs=3, reference="round_robin", estimator="alg2",
                             mission_time=25.0)
    obs, _ = venv.reset()
    pol = RoundRobin(venv)
    for _ in range(12):  # two and a half episodes
        obs, rew, *_ = venv.step(pol.act(obs))
        assert (rew == 0.0).all()
    venv2 = TrainingVectorEnv(num_envs=3, reference="round_robin", estimator="alg2",
                              mission_time=50.0)
    obs, _ = venv2.reset()
    f8 = Fig8Schedule(venv2, interval=10.0)
    total = np.zeros(3)
    for _ in range(10):
        obs, rew, *_ = venv2.step(f8.act(obs))
        total += rew
    assert (total != 0).all()
    with pytest.raises(ValueError,
                       match="reference must be one of round_robin, periodic, greedy or none"):
        TrainingVectorEnv(num_envs=1, reference="fig8", estimator="prediction")


def test_warm_start_clones_the_heuristic(tmp_path):
    cfg = small_config(tmp_path / "bc", timesteps=240, warm_start="greedy",
                       warm_start_episodes=4, reference="round_robin")
    res = train(cfg, progress=False)
    bc = json.loads((tmp_path / "bc" / "warm_start.json").read_text())
    assert bc["samples"] == 4 * 8 * 10
    # the prior's mode (range FAUV 1, nobody up) matches about a third of the teacher's actions
    assert bc["agreement"] > bc["agreement_before"] + 0.3
    meta = json.loads(res.model_path.with_suffix(".json").read_text())
    assert meta["warm_start"]["samples"] == bc["samples"] and meta["reference"] == "round_robin"
    # the teacher's episodes are training episodes: the seed counter moved on
    assert meta["training_seeds"][1] - meta["training_seeds"][0] >= 5 * 8
