"""The native batched TorchRL env: specs, seeded copies equal to the PettingZoo env, masks."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs, step_mdp  # noqa: E402

from coopnav_env.env import parallel_env  # noqa: E402
from coopnav_env.tasks import suite_tasks  # noqa: E402
from coopnav_env.torchrl_env import CoopNavTorchRLEnv  # noqa: E402

TASKS = [t.id for t in suite_tasks()]


@pytest.mark.parametrize("task", TASKS + [None])
def test_check_env_specs_on_every_task(task):
    env = CoopNavTorchRLEnv(task=task, num_envs=2, seed=3)
    check_env_specs(env)
    n = env.n_fauvs
    assert env.group_map == {"cauv": ["cauv"], "fauv": [f"fauv_{i}" for i in range(1, n + 1)]}
    td = env.reset()
    assert td["cauv", "action_mask"].shape == (2, 1, n + 1)
    assert td["fauv", "action_mask"].shape == (2, n, 2)
    assert td["cauv", "action_mask"].dtype == torch.bool
    # no truth anywhere in the TensorDict by default
    assert "truth" not in td.keys()
    assert not any("error" in "/".join(k) for k in td.keys(True, True) if isinstance(k, tuple))


def _masked_actions(rng, cmask, fmask):
    """A random action per copy and agent among the allowed ones."""
    B, n = fmask.shape[:2]
    t = np.array([rng.choice(np.flatnonzero(cmask[b])) for b in range(B)])
    s = np.array([[rng.choice(np.flatnonzero(fmask[b, i])) for i in range(n)]
                  for b in range(B)])
    return t, s


def _compare(task, seeds, steps, rng_seed=0):
    """Roll the TorchRL env (copy b seeded seeds[b]) and one PettingZoo env per copy with the
    same masked random actions; every observation, mask and reward must be equal."""
    B = len(seeds)
    env = CoopNavTorchRLEnv(task=task, num_envs=B)
    env.set_copy_seeds(seeds)
    td = env.reset()
    pz = [parallel_env(task=task) for _ in range(B)]
    pobs = [p.reset(seed=s) for p, s in zip(pz, seeds)]
    rng = np.random.default_rng(rng_seed)
    n = env.n_fauvs
    for _ in range(steps):
        for b in range(B):
            obs, infos = pobs[b]
            assert np.array_equal(td["cauv", "observation"][b, 0].numpy(), obs["cauv"])
            for i in range(n):
                assert np.array_equal(td["fauv", "observation"][b, i].numpy(),
                                      obs[f"fauv_{i + 1}"])
                assert td["fauv", "action_mask"][b, i].tolist() == \
                    infos[f"fauv_{i + 1}"]["action_mask"].astype(bool).tolist()
            assert td["cauv", "action_mask"][b, 0].tolist() == \
                infos["cauv"]["action_mask"].astype(bool).tolist()
        t, s = _masked_actions(rng, td["cauv", "action_mask"][:, 0].numpy(),
                               td["fauv", "action_mask"].numpy())
        td.set(("cauv", "action"), torch.as_tensor(t)[:, None])
        td.set(("fauv", "action"), torch.as_tensor(s))
        out, td = env.step_and_maybe_reset(td)
        core = env.venv.core
        assert not core.invalid_cauv.any() and not core.invalid_fauv.any()  # masks obeyed
        for b, p in enumerate(pz):
            acts = {"cauv": int(t[b])} | {f"fauv_{i + 1}": int(s[b, i]) for i in range(n)}
            obs, rew, _, trunc, infos = p.step(acts)
            r = out["next", "cauv", "reward"][b, 0, 0].item()
            assert r == pytest.approx(rew["cauv"], rel=1e-6, abs=1e-6)
            assert torch.all(out["next", "fauv", "reward"][b] == out["next", "cauv", "reward"][b])
            assert bool(out["next", "truncated"][b, 0]) == trunc["cauv"]
            assert bool(out["next", "done"][b, 0]) == trunc["cauv"]
            assert not bool(out["next", "terminated"][b, 0])
            pobs[b] = p.reset() if trunc["cauv"] else (obs, infos)


@pytest.mark.parametrize("task", TASKS)
def test_seeded_copies_equal_the_pettingzoo_env(task):
    _compare(task, [11, 5], steps=12)


def test_copies_stay_equal_across_the_automatic_reset():
    task = "coopnav/LongCycle-v1"  # the shortest episodes (90 slots)
    _compare(task, [2, 7], steps=93, rng_seed=1)


def test_set_seed_seeds_copies_consecutively():
    a = CoopNavTorchRLEnv(task="coopnav/Paper-v1", num_envs=3, seed=40)
    b = CoopNavTorchRLEnv(task="coopnav/Paper-v1", num_envs=1)
    b.set_copy_seeds([42])
    assert torch.equal(a.reset()["state"][2], b.reset()["state"][0])
    a.set_seed(7)
    c = CoopNavTorchRLEnv(task="coopnav/Paper-v1", num_envs=3, seed=7)
    assert torch.equal(a.reset()["state"], c.reset()["state"])


def test_truth_metrics_only_on_request_and_outside_the_groups():
    env = CoopNavTorchRLEnv(task="coopnav/Spread-v1", num_envs=2, seed=0, truth_metrics=True)
    check_env_specs(env)
    env.set_seed(0)  # check_env_specs played on: seed the next episode again
    td = env.rand_step(env.reset())
    p = parallel_env(task="coopnav/Spread-v1")
    p.reset(seed=0)
    acts = {"cauv": int(td["cauv", "action"][0, 0])} | {
        f"fauv_{i + 1}": int(td["fauv", "action"][0, i]) for i in range(env.n_fauvs)}
    p.step(acts)
    assert td["next", "truth", "cauv_error_m"][0, 0].item() == pytest.approx(
        p.truth_metrics()["cauv_error_m"], rel=1e-6)
    for g in ("cauv", "fauv"):
        assert set(td["next", g].keys()) == {"observation", "action_mask", "reward"}


def test_bad_input_is_refused_before_anything_changes():
    env = CoopNavTorchRLEnv(task="coopnav/Paper-v1", num_envs=2, seed=0)
    td = env.reset()
    td = env.rand_action(td)
    td.set(("cauv", "action"), torch.tensor([[0], [9]]))
    steps = env.venv.core.steps
    with pytest.raises(ValueError, match=r"\('cauv', 'action'\) must be in 0\.\.3"):
        env.step(td)
    td.set(("cauv", "action"), torch.tensor([[0], [1]]))
    td.set(("fauv", "action"), torch.tensor([[0, 2, 0], [0, 0, 0]]))
    with pytest.raises(ValueError, match="fauv"):
        env.step(td)
    assert env.venv.core.steps == steps
    out = step_mdp(env.step(env.rand_action(td)))
    with pytest.raises(ValueError, match="all copies or none"):
        env.reset(out.set("_reset", torch.tensor([[True], [False]])))
    with pytest.raises(ValueError, match="num_envs"):
        CoopNavTorchRLEnv(num_envs=0)
    with pytest.raises(ValueError, match="seeds"):
        env.set_copy_seeds([1])
    with pytest.raises(ValueError, match="truth_metrics"):
        CoopNavTorchRLEnv(truth_metrics="yes")


def test_bench_torchrl_measures_both_sides():
    from coopnav_env.bench import bench_torchrl

    r = bench_torchrl(B=4, steps=2, rounds=1)
    assert r["vector_env_steps_per_s"] > 0 and r["torchrl_env_steps_per_s"] > 0
    assert r["ratio"] == pytest.approx(r["torchrl_env_steps_per_s"] / r["vector_env_steps_per_s"])
