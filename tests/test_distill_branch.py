"""The distillation's branched episodes (agents.learned.branch): seeded, batch-independent,
labelled at the planner's decision slots only, with the labels of a planner that followed
the branch from its first slot."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from agents.learned.branch import BranchPoints, branch_labels, decision_starts
from agents.learned.config import TrainConfig
from agents.learned.distill import student_actions
from agents.learned.env import TrainingVectorEnv
from agents.learned.teacher import teacher_policy
from coopnav_env.cli import main

TASK = "coopnav/DeepSurfacing-v1"
KW = dict(task=TASK, mission_time=900.0, advice=True, advice_candidates=True)  # 45 slots
SLOTS = 8


@pytest.fixture(scope="module")
def branched():
    """One planner-played episode batch recorded as the distillation records it, five
    branch points drawn from it, an untrained student and the branches' labels."""
    import torch

    from agents.learned.model import new_model
    from coopnav_env.vector_env import SB3VecEnv

    venv = TrainingVectorEnv(num_envs=6, train_seed=2, **KW)
    planner = teacher_policy("planner", venv.config)
    fresh = copy.deepcopy(planner)
    obs, _ = venv.reset()
    ep = {"seeds": np.asarray(venv.seeds.last_seeds), **{k: [] for k in (
        "actions", "weights", "obs", "starts")}}
    for _ in range(venv.config.max_steps):
        a = planner.act(venv.belief_view())
        st = decision_starts(planner.last_decision(), 6, venv.n_fauvs)
        for k, x in zip(("actions", "weights", "obs", "starts"),
                        (a, planner.w.copy(), obs.copy(), st)):
            ep[k].append(x)
        obs = venv.step(a)[0]
        planner.sync_events(venv.events)
    ep = {k: np.asarray(v) for k, v in ep.items()}
    points = BranchPoints.draw([ep], 5, 2, 1)
    cfg = TrainConfig(timesteps=0, out="x", method="distill", task=TASK, n_envs=6,
                      advice=True, advice_candidates=True, surfacing_budget="task")
    cfg.validate()
    torch.manual_seed(0)
    model = new_model(cfg, SB3VecEnv(vector_env=venv), venv)
    lab = branch_labels(model, venv, copy.deepcopy(fresh), points, SLOTS)
    return venv, fresh, ep, points, model, lab


def test_branch_points_are_decision_slots_with_another_choice(branched):
    _, _, ep, points, _, _ = branched
    assert len(points.seeds) == 5
    again = BranchPoints.draw([ep], 5, 2, 1)  # seeded: the same draw
    for k in ("seeds", "slot", "actions", "weights", "obs"):
        np.testing.assert_array_equal(getattr(points, k), getattr(again, k))
    for j, (seed, t) in enumerate(zip(points.seeds, points.slot)):
        b = list(ep["seeds"]).index(seed)
        assert ep["starts"][t, b].any()  # the planner weighed an event start there
        np.testing.assert_array_equal(points.actions[j, :t], ep["actions"][:t, b])
        np.testing.assert_array_equal(points.obs[j], ep["obs"][t, b])
        weighed = ep["starts"][t, b]
        assert not np.array_equal(points.actions[j, t, 1:][weighed],
                                  ep["actions"][t, b, 1:][weighed])  # another choice
        assert points.actions[j, t, 1:][weighed].sum() <= 1


def test_branch_labels_are_a_full_planners_at_its_decision_slots(branched):
    """A planner that acts in every slot of every branch (all copies, holds synced as in
    the distillation) decides the same as the labels, and the labelled slots are exactly
    the branches' decision slots after their branch slot."""
    venv, fresh, _, points, model, lab = branched
    assert len(lab["where"]) > 0
    P = len(points.seeds)
    env = TrainingVectorEnv(num_envs=P, train_seed=2, **KW)
    obs, _ = env.reset(seed=[int(s) for s in points.seeds])
    planner = copy.deepcopy(fresh)
    want, acts = [], {}
    end = min(int(points.slot.max()) + SLOTS + 1, env.config.max_steps)
    for t in range(end):
        a_t = planner.act(env.belief_view())
        dec = decision_starts(planner.last_decision(), P, env.n_fauvs).any(axis=1)
        for j in np.nonzero(dec & (points.slot < t) & (t <= points.slot + SLOTS))[0]:
            want.append((int(j), t))
            acts[(int(j), t)] = a_t[j]
        a = student_actions(model, env, obs)
        replay = points.slot >= t
        a[replay] = points.actions[replay, t]
        obs = env.step(a)[0]
        planner.sync_events(env.events)
    assert lab["where"] == want
    got = np.concatenate(lab["A"])
    np.testing.assert_array_equal(got, np.stack([acts[w] for w in want]))
    M = np.concatenate(lab["M"])
    assert M[:, 0].all()


def test_branches_are_batch_independent(branched):
    venv, fresh, _, points, model, lab = branched
    j = int(np.nonzero([w[0] for w in lab["where"]])[0][0])
    j = lab["where"][j][0]  # a point with labels
    one = BranchPoints(**{k: getattr(points, k)[[j]] for k in (
        "seeds", "slot", "actions", "weights", "obs")})
    alone = branch_labels(model, venv, copy.deepcopy(fresh), one, SLOTS)
    rows = [i for i, w in enumerate(lab["where"]) if w[0] == j]
    assert [w[1] for w in alone["where"]] == [lab["where"][i][1] for i in rows]
    for key in "XAMT":
        np.testing.assert_array_equal(np.concatenate(alone[key]),
                                      np.concatenate(lab[key])[rows])


def test_a_replay_that_diverges_is_refused(branched):
    venv, fresh, _, points, model, _ = branched
    bad = BranchPoints(**{k: getattr(points, k).copy() for k in (
        "seeds", "slot", "actions", "weights", "obs")})
    bad.obs[0, 0] += 1.0
    with pytest.raises(RuntimeError, match="branch replay diverged from its episode"):
        branch_labels(model, venv, copy.deepcopy(fresh), bad, SLOTS)


def test_branch_config_and_a_tiny_branched_distillation(tmp_path):
    with pytest.raises(ValueError, match="distill_branch_points needs distill_teacher "
                                         "'planner' and events = true"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    distill_teacher="greedy", distill_branch_points=4).validate()
    with pytest.raises(ValueError, match="distill_branch_slots must be an integer >= 1"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    distill_branch_slots=0).validate()
    out = tmp_path / "branched"
    code = main(["train", "--task", TASK, "--method", "distill", "--out", str(out),
                 "--n-envs", "6", "--mission-time", "900", "--advice-candidates",
                 "--distill-surface-slots", "teacher", "--distill-first-episodes", "1",
                 "--distill-iterations", "1", "--distill-episodes", "1",
                 "--distill-epochs", "1", "--distill-branch-points", "4",
                 "--distill-branch-slots", "8", "--surface-stride", "4", "--quiet"])
    assert code == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["surface_stride"] == 4
    from agents.learned.artifacts import load_policy

    assert load_policy(out / "model.zip").pipeline.surface_stride == 4  # acts as trained
    its = meta["distill"]["iterations"]
    assert all(it["decision_labels"] > 0 for it in its)
    assert sum(it["branch_labels"] for it in its) > 0
    assert its[-1]["samples"] == 2 * 6 * 45 + sum(it["branch_labels"] for it in its)


def test_surface_stride_drops_event_starts_off_the_planners_slots(tmp_path):
    """surface_stride = k: a wish to surface starts an event only in slots k, 2k, ... of the
    episode (where the planner weighs one), in slot 0 as without it; a model trained so
    records k in model.json and loads with it (the tiny distillation above)."""
    from agents.base import spec_of
    from agents.learned.pipeline import ActionPipeline

    env = TrainingVectorEnv(num_envs=4, train_seed=1, task=TASK, mission_time=900.0)
    spec = spec_of(env.config)
    free = ActionPipeline(spec, events=True)
    gated = ActionPipeline(spec, events=True, surface_stride=4)
    planner = teacher_policy("planner", env.config)
    assert planner.surface_stride == 4
    obs, _ = env.reset()
    n = env.n_fauvs
    started = []
    for t in range(30):
        wish = np.ones((4, 1 + n), np.int64)  # every FAUV wants up in every slot
        before = gated.events.holds_left.copy() if t else np.zeros((4, n), np.int64)
        a_g, a_f = gated.apply(obs, wish), free.apply(obs, wish)
        if t == 0:  # a stride slot: the same starts as without the stride
            np.testing.assert_array_equal(a_g, a_f)
        new = (gated.events.holds_left > 0) & (before == 0)
        started += [t] * int(new.sum())
        obs = env.step(a_g)[0]
    assert started and all(t % 4 == 0 for t in started)
    with pytest.raises(ValueError, match="surface_stride needs events"):
        ActionPipeline(spec, events=False, surface_stride=4)
    with pytest.raises(ValueError, match="surface_stride needs events = true"):
        TrainConfig(timesteps=0, out=str(tmp_path), task=TASK, method="distill",
                    events=False, surface_stride=4).validate()
