"""Mode or sampled actions of a learned scheduler: the sampler keeps to the masks, sampled
evaluations depend on the seeds alone, model.json records what the model is meant for, and
a model whose two evaluations differ by more than their CI is caught."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.evaluation import EVAL_SEED, evaluate_policy
from agents.learned.actions import compare_actions
from agents.learned.artifacts import intended_actions, load_policy, pretrained_path
from agents.learned.pipeline import decode, sample
from coopnav_env.cli import main

TASK = "coopnav/Paper-v1"
SHORT = {"task": TASK, "mission_time": 120.0}  # 24 slots of 5 s, surfacing events allowed


def test_sample_draws_from_the_softmax_and_keeps_to_the_mask():
    from agents.base import spec_of

    spec = spec_of({"task": TASK})
    n = spec.n_fauvs
    B = 4000
    rng = np.random.default_rng(3)
    obs = np.zeros((B, spec.obs_dim), np.float32)
    transit = spec.layout.in_transit(obs)
    assert not transit.any()
    cauv = np.tile(np.log([0.1, 0.2, 0.3, 0.4])[:n + 1], (B, 1))
    fauv = [np.tile(np.log([0.8, 0.2]), (B, 1)) for _ in range(n)]
    a = sample([cauv] + fauv, obs, spec, rng.random((B, 1 + n)))
    freq = np.bincount(a[:, 0], minlength=n + 1) / B
    np.testing.assert_allclose(freq, [0.1, 0.2, 0.3, 0.4][:n + 1], atol=0.03)
    assert abs(a[:, 1:].mean() - 0.2) < 0.02  # a 0.2 surfacing command happens 1 slot in 5
    assert not decode([cauv] + fauv, obs, spec)[:, 1:].any()  # ... and never under the mode
    # a FAUV in transit cannot be ranged, even by a draw at the top of the CDF
    obs[:, spec.layout.own_cols("in_transit")[0]] = 1.0
    assert spec.layout.in_transit(obs)[:, 0].all()
    u = rng.random((B, 1 + n))
    u[:8, 0] = np.nextafter(1.0, 0.0)
    a = sample([cauv] + fauv, obs, spec, u)
    assert not (a[:, 0] == 1).any()


def test_sampled_actions_depend_on_the_seeds_alone():
    path = pretrained_path(TASK)

    def run(actions, n_envs, seed=0, start=EVAL_SEED):
        pol = load_policy(path, env=SHORT, actions=actions, seed=seed)
        r = evaluate_policy(pol, episodes=6 - (start - EVAL_SEED), seed=start, env_kwargs=SHORT,
                            n_envs=n_envs)
        return r.per_episode["cauv_error_m"]

    a, b, c = run("sample", 6), run("sample", 2), run("sample", 1)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    np.testing.assert_array_equal(run("sample", 4, start=EVAL_SEED + 2), a[2:])
    np.testing.assert_array_equal(run("sample", 6), a)  # a second run
    assert not np.array_equal(run("sample", 6, seed=1), a)  # the policy's seed keys the draws
    assert not np.array_equal(run("mode", 6), a)


def test_bad_actions_are_refused():
    with pytest.raises(ValueError, match="actions must be one of 'mode', 'sample'"):
        load_policy(pretrained_path(TASK), env=SHORT, actions="greedy")


def test_old_model_files_are_meant_for_the_mode():
    meta = json.loads(pretrained_path(TASK).with_suffix(".json").read_text())
    assert intended_actions({k: v for k, v in meta.items() if k != "actions"}) == "mode"
    assert intended_actions({"config": {"actions": "sample"}}) == "sample"
    assert load_policy(pretrained_path(TASK), env=SHORT).actions == intended_actions(meta)


@pytest.fixture(scope="module")
def undecided(tmp_path_factory):
    """A tiny PPO model (no warm start) whose surfacing commands have probability 0.4:
    never given under the mode, about every other slot when sampled."""
    out = tmp_path_factory.mktemp("undecided") / "run"
    code = main(["train", "--task", TASK, "--method", "ppo", "--out", str(out), "--seed", "7",
                 "--timesteps",
                 "96", "--n-envs", "4", "--n-steps", "24", "--n-epochs", "1",
                 "--mission-time", "120", "--surface-prior", "0.4", "--learning-rate",
                 "1e-9", "--no-advice", "--warm-start", "none", "--reference", "none",
                 "--quiet"])
    assert code == 0
    return out / "model.zip"


def test_ppo_models_record_that_they_are_meant_to_sample(undecided):
    meta = json.loads(undecided.with_suffix(".json").read_text())
    assert meta["actions"] == "sample" and meta["config"]["actions"] == "sample"
    assert load_policy(undecided).actions == "sample"


def test_sampled_actions_keep_to_the_masks_and_the_budget(undecided):
    """Drawn actions (surfacing wished about every other slot) stay inside the PettingZoo
    action masks, and the team keeps to the task's budget."""
    from coopnav_env import parallel_env

    pol = load_policy(undecided, env=SHORT)
    env = parallel_env(**SHORT)
    obs, infos = env.reset(seed=EVAL_SEED)
    wished = 0
    while env.agents:
        a = pol.act(obs)
        for agent, v in a.items():
            assert env.action_space(agent).contains(v)
            assert infos[agent]["action_mask"][v] == 1, (agent, v)
        wished += sum(v for k, v in a.items() if k.startswith("fauv"))
        obs, _, _, _, infos = env.step(a)
    assert wished > 0
    res = evaluate_policy(pol, episodes=8, seed=EVAL_SEED, env_kwargs=SHORT, n_envs=8)
    assert res.per_episode["surfacing_seconds"].max() <= pol.spec.surfacing_budget + 1e-9
    assert res.per_episode["surfacing_seconds"].max() > 0
    assert np.isfinite(res.per_episode["cauv_error_m"]).all()


def test_a_model_whose_mode_and_samples_disagree_is_caught(undecided):
    check = compare_actions(undecided, env_kwargs=SHORT, episodes=12, seed=EVAL_SEED)
    assert check.mode.mean("surfacing_seconds") == 0.0
    assert check.sample.mean("surfacing_seconds") > 0.0
    assert not check.agree, check.message()
    msg = check.message(str(undecided))
    assert "differ by more than their CI" in msg and "--actions sample" in msg


def test_the_shipped_model_agrees_with_itself_sampled():
    """A distilled student is meant for the mode; its sampled evaluation stays within the
    paired CI (a confident student), else this says by how much."""
    check = compare_actions(pretrained_path(TASK), env_kwargs=SHORT, episodes=12,
                            seed=EVAL_SEED)
    assert check.intended == "mode"
    assert check.agree, check.message(TASK)


def test_evaluate_chooses_the_actions_cli_and_library(capsys):
    from agents.registry import make_policy

    kw = {"task": TASK, "mission_time": 60.0}
    code = main(["evaluate", "--task", TASK, "--policy", "pretrained", "--actions", "sample",
                 "--episodes", "3", "--mission-time", "60", "--json", "--quiet"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["actions"] == "sample"
    pol = load_policy(pretrained_path(TASK), env=kw)
    assert pol.actions == "mode"
    lib = evaluate_policy(pol, episodes=3, env_kwargs=kw, n_envs=3, actions="sample")
    assert pol.actions == "mode"  # the choice holds for that evaluation only
    assert [r["cauv_error_m"] for r in doc["per_episode"]] == \
        lib.per_episode["cauv_error_m"].tolist()
    with pytest.raises(ValueError, match="actions applies to learned policies"):
        evaluate_policy(make_policy("greedy", kw), episodes=1, env_kwargs=kw, actions="sample")
    with pytest.raises(ValueError, match="actions must be one of"):
        evaluate_policy(pol, episodes=1, env_kwargs=kw, actions="argmax")


def test_evaluate_refuses_actions_for_a_policy_that_is_not_learned(capsys):
    code = main(["evaluate", "--task", TASK, "--policy", "greedy", "--actions", "sample",
                 "--episodes", "1"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--actions applies to a trained model" in err and "Traceback" not in err
