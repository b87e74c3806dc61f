"""Every registered policy is independent of its batch: an episode's results depend on its
seed and the policy's seed alone (not on ``n_envs``, the other episodes of the batch,
where the evaluation starts, or an earlier run), and no causal policy can reach the truth
through the view it decides from."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents import Policy
from agents.evaluation import METRICS, evaluate_policy, make_policy, policy_names, register_policy
from agents.planner import LookaheadPlanner
from coopnav_env.env import CoopNavParallelEnv, Core, make_env_config
from coopnav_env.rng import RunStreams, StreamBank
from coopnav_env.vector_env import CoopNavVectorEnv
from coopnav_env.views import BeliefView, PrivilegedView
from coopnav_env.world import World
from estimators.base import Estimator

SEED = 10**9 + 17
#: short missions keep the test CI-sized; Paper-v1's budget still allows surfacing events
TASK = {"task": "coopnav/Paper-v1", "mission_time": 120.0}
V0 = {"estimator": "alg2", "mission_time": 120.0, "surfacing_budget": 125.0}
#: what needs more than a v0 env: the shipped models (one per task) and the v1 geometry
NEEDS_TASK = {"pretrained": "needs a task", "pretrained-decentralized": "needs a task",
              "planner": "geometry", "privileged": "geometry"}


class KeyedRandom(Policy):
    """A user's policy: random targets and surfacing keyed by its seed and the episode."""

    name = "keyed_random_test"
    stateful = True

    def __init__(self, env, seed: int = 0) -> None:
        super().__init__(env)
        self.seed = seed

    def act_view(self, view: BeliefView) -> np.ndarray:
        n = self.spec.n_fauvs
        a = np.zeros((view.batch, 1 + n), np.int64)
        for b, (k, slot) in enumerate(zip(view.episode_key, view.slot)):
            g = np.random.default_rng([self.seed, int(k[0]), int(k[1]), int(slot)])
            a[b, 0] = g.integers(0, n + 1)
            a[b, 1:] = g.random(n) < 0.05
        return a


def _keyed_random(env, seed, **kwargs):
    return KeyedRandom(env, seed=0 if seed is None else seed, **kwargs)


register_policy(KeyedRandom.name, _keyed_random)


def _results(name: str, env: dict, episodes: int, seed: int, n_envs: int,
             policy=None) -> dict[str, np.ndarray]:
    pol = make_policy(name, env) if policy is None else policy
    r = evaluate_policy(pol, episodes=episodes, seed=seed, env_kwargs=env, n_envs=n_envs)
    return r.per_episode


def _assert_same(a: dict, b: dict, what: str) -> None:
    for k in METRICS:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{what}: {k}")


def _cases():
    for env_name, env in (("task", TASK), ("v0", V0)):
        for name in policy_names():
            yield pytest.param(name, env, id=f"{env_name}-{name}")


@pytest.mark.parametrize(("name", "env"), list(_cases()))
def test_per_episode_results_depend_on_the_seeds_alone(name, env):
    """Bit-identical per-episode results at n_envs 1, 2, 3 (= the episode count), in a
    second run of the same policy object, and for an episode in a run starting at it."""
    assert KeyedRandom.name in policy_names()
    if env is V0 and name in NEEDS_TASK:
        with pytest.raises(ValueError, match=NEEDS_TASK[name]):
            make_policy(name, env)
        return
    if name in ("pretrained", "pretrained-decentralized"):
        pytest.importorskip("stable_baselines3")
    E = 3
    pol = make_policy(name, env)
    full = _results(name, env, E, SEED, n_envs=E, policy=pol)
    for n in (1, 2):
        _assert_same(_results(name, env, E, SEED, n_envs=n), full, f"{name} n_envs={n}")
    _assert_same(_results(name, env, E, SEED, n_envs=E, policy=pol), full,
                 f"{name}: a second run of the same policy")
    late = _results(name, env, E - 1, SEED + 1, n_envs=E - 1)
    _assert_same(late, {k: v[1:] for k, v in full.items()},
                 f"{name}: the episodes of a run starting one seed later")
    assert np.isfinite(full["cauv_error_m"]).all()


def test_the_policy_seed_is_the_policy_s_own():
    """Fig. 8's picks follow its own seed: another seed gives other surfacing events on
    the same episodes, the same seed the same ones."""
    kw = {"task": "coopnav/Paper-v1"}
    a = _results("fig8", kw, 4, SEED, 4, make_policy("fig8", kw, seed=1))
    b = _results("fig8", kw, 4, SEED, 2, make_policy("fig8", kw, seed=1))
    c = _results("fig8", kw, 4, SEED, 4, make_policy("fig8", kw, seed=2))
    _assert_same(a, b, "fig8 seed 1")
    assert not np.array_equal(a["cauv_error_m"], c["cauv_error_m"])


# --------------------------------------------------------------------------- episode keys
def test_episode_keys_follow_the_episode_seed_through_resets_and_autoresets():
    """Copy b of a vector env reset with seeds [s_0, ..] has the key of a single env reset
    with s_b, for that episode and the automatically reset ones after it; the training
    env's episodes have the keys of the same seeds; different seeds, different keys."""
    from agents.training import TrainingVectorEnv

    kw = {"task": "coopnav/Paper-v1", "mission_time": 10.0}
    seeds = [5, 9]
    venv = CoopNavVectorEnv(num_envs=2, **kw)
    venv.reset(seed=seeds)
    singles = [CoopNavParallelEnv(**kw) for _ in seeds]
    for env, s in zip(singles, seeds):
        env.reset(seed=s)
    for _ in range(3):  # this episode and two automatic resets
        keys = venv.belief_view().episode_key
        for b, env in enumerate(singles):
            np.testing.assert_array_equal(keys[b], env.belief_view().episode_key[0])
        assert not np.array_equal(keys[0], keys[1])
        for _ in range(venv.config.max_steps):
            venv.step(np.zeros((2, 4), np.int64))
        for env in singles:
            env.reset()
    train = TrainingVectorEnv(num_envs=2, train_seed=0, **kw)
    train.reset()
    lo, _ = train.seed_range()
    venv.reset(seed=[lo, lo + 1])
    np.testing.assert_array_equal(train.belief_view().episode_key,
                                  venv.belief_view().episode_key)


# --------------------------------------------------------------------------- no truth
FORBIDDEN = (World, Core, RunStreams, StreamBank, Estimator, CoopNavVectorEnv,
             np.random.Generator, np.random.BitGenerator, np.random.SeedSequence)


def _reachable(root) -> list:
    """Every object reachable from ``root`` through attributes, dataclass fields, slots,
    dict, list and tuple entries (classes, functions and modules not entered)."""
    seen, out, todo = set(), [], [root]
    while todo:
        o = todo.pop()
        if id(o) in seen or isinstance(o, (type, str, bytes, int, float, bool)) or o is None:
            continue
        seen.add(id(o))
        out.append(o)
        if callable(o) and not hasattr(o, "__dict__"):
            continue
        if isinstance(o, dict):
            todo += list(o.values()) + list(o.keys())
        elif isinstance(o, (list, tuple, set, frozenset)):
            todo += list(o)
        elif isinstance(o, np.ndarray):
            if o.dtype == object:
                todo += list(o.ravel())
            if o.base is not None:
                todo.append(o.base)
        if dataclasses.is_dataclass(o):
            todo += [getattr(o, f.name) for f in dataclasses.fields(o)]
        todo += list(getattr(o, "__dict__", {}).values())
        for cls in type(o).__mro__:
            for slot in getattr(cls, "__slots__", ()):
                if hasattr(o, slot):
                    todo.append(getattr(o, slot))
    return out


def _arrays_of(objs) -> list[np.ndarray]:
    return [o for o in objs if isinstance(o, np.ndarray) and o.dtype != object]


def _holds(arrays, truth: np.ndarray) -> bool:
    return any(np.shares_memory(a, truth) or (a.shape == truth.shape and
                                              np.array_equal(a, truth)) for a in arrays)


def test_a_belief_view_leads_to_no_truth():
    """No attribute path from a BeliefView reaches a World, the live core, the estimator,
    a random stream or generator, or the true poses, gyro biases or current; the
    PrivilegedView holds the true state (the same walk finds it there); and a view is a
    value: stepping the env leaves it unchanged."""
    kw = {"task": "coopnav/Spread-v1", "mission_time": 100.0,
          "odometry__gyro_bias_std": 0.01, "current_std": 0.05}
    venv = CoopNavVectorEnv(num_envs=2, **kw)
    venv.reset(seed=[3, 4])
    greedy = make_policy("greedy", venv)
    for _ in range(4):
        venv.step(greedy.act(venv.belief_view()))
    view, priv = venv.belief_view(), venv.privileged_view()
    world = venv.core.world
    objs = _reachable(view)
    bad = [type(o).__name__ for o in objs if isinstance(o, FORBIDDEN)]
    assert not bad, f"a BeliefView reaches {sorted(set(bad))}"
    arrays = _arrays_of(objs)
    assert world.current is not None and np.all(world.bias != 0)
    for name, truth in (("pose", world.pose), ("pose xy", world.pose[..., :2].copy()),
                        ("bias", world.bias), ("current", world.current)):
        assert not _holds(arrays, truth), f"a BeliefView holds the true {name}"
    assert type(view) is BeliefView and not view.privileged
    p_arrays = _arrays_of(_reachable(priv))
    assert isinstance(priv, PrivilegedView) and priv.privileged
    assert _holds(p_arrays, world.pose) and _holds(p_arrays, world.bias) \
        and _holds(p_arrays, world.current)
    assert not any(isinstance(o, FORBIDDEN) for o in _reachable(priv))
    before = {k: np.array(getattr(view.state, k)) for k in view.state.ARRAYS}
    filters = {k: np.array(v) for k, v in view.state.filters.state.items()
               if isinstance(v, np.ndarray)}
    venv.step(greedy.act(view))
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(view.state, k), v)
    for k, v in filters.items():
        np.testing.assert_array_equal(view.state.filters.state[k], v)
    with pytest.raises(ValueError):
        view.obs[0, 0] = 1.0  # read-only


# --------------------------------------------------------------------------- the planner
@pytest.mark.parametrize("search", ["staged", "joint"])
def test_the_planner_weighs_no_duplicate_and_skips_copies_with_nothing_to_decide(search):
    """last_decision(): per copy and comparison, distinct (target, start) candidates; a
    comparison with one candidate is not simulated (horizon 0, NaN score); starts are
    weighed only every surface_stride slots of a copy's episode, over the long horizon,
    the range targets alone over the range horizon; staged: "none" goes with the best
    target, FAUV i's event with the best other than i; the choice has the lowest score of
    its comparison."""
    kw = {"task": "coopnav/Paper-v1", "mission_time": 300.0, "n_fauvs": 2}
    venv = CoopNavVectorEnv(num_envs=4, **kw)
    venv.reset(seed=[11, 12, 13, 14])
    planner = make_policy("planner", venv, surface_stride=2, search=search)
    assert isinstance(planner, LookaheadPlanner)
    seen = set()
    T = venv.config.max_steps
    for _ in range(T - 1):
        view = venv.belief_view()
        a = planner.act(view)
        d = planner.last_decision()
        final = d.final()
        for b in range(4):
            left = T - view.slot[b]
            assert d.copy[d.chosen[b]] == b and final[d.chosen[b]]
            assert a[b, 0] == d.target[d.chosen[b]]
            for stage in (0, 1):
                c = np.nonzero((d.copy == b) & (d.stage == stage))[0]
                if not len(c):
                    continue
                pairs = set(zip(d.target[c].tolist(), d.start[c].tolist()))
                assert len(pairs) == len(c)
                if stage == 0:
                    assert (d.start[c] == 0).all()
                else:
                    assert d.weighs_surfacing[b] and view.slot[b] % 2 == 0
                    assert (d.start[c] == 0).any() and (d.start[c] > 0).any()
                    if search == "staged":  # "none": the best target; i: the best but i
                        c0 = np.nonzero((d.copy == b) & (d.stage == 0))[0]
                        ranked = d.target[c0[np.argsort(d.score[c0], kind="stable")]] \
                            if len(c0) > 1 else d.target[c0]
                        for t, st in zip(d.target[c], d.start[c]):
                            others = [r for r in ranked if r != st]
                            assert t == (others[0] if others else ranked[0])
                if len(c) == 1:
                    seen.add("single")
                    assert d.horizon[c[0]] == 0 and np.isnan(d.score[c[0]])
                else:
                    seen.add(stage)
                    assert np.isfinite(d.score[c]).all()
                    H = planner.horizon if stage else planner.range_horizon
                    assert (d.horizon[c] == min(H, left)).all()
            c = np.nonzero((d.copy == b) & final)[0]
            if len(c) > 1:
                assert d.score[d.chosen[b]] == d.score[c].min()
        venv.step(a)
    assert seen == {"single", 0, 1}


def test_sync_events_sets_the_holds_and_refuses_bad_ones():
    from coopnav_env.schedules import SurfacingEvents

    planner = make_policy("planner", {"task": "coopnav/Paper-v1"})
    core = Core(make_env_config(task="coopnav/Paper-v1"), 1)
    core.reset([np.random.SeedSequence(0)])
    events = SurfacingEvents(planner.spec)
    events(core.obs, np.array([[1, 0, 1, 0]]))  # FAUV 2 starts an event
    assert events.holds_left[0, 1] > 0
    planner.sync_events(events)
    np.testing.assert_array_equal(planner.holds, events.holds_left)
    planner.sync_events(np.array([[1, 0, 0]]))
    np.testing.assert_array_equal(planner.holds, [[1, 0, 0]])
    for bad in (np.array([[1, 0]]), np.array([[0.5, 0, 0]]), np.array([[-1, 0, 0]])):
        with pytest.raises(ValueError, match="event holds must be non-negative integers"):
            planner.sync_events(bad)


def test_filters_are_saved_as_values_with_per_vehicle_settings_intact():
    """save_runs() copies the run state only: a team with per-vehicle Q (Heterogeneous,
    N = 4) branched from a batch of 4 keeps its Q (a settings array of the batch's length
    is no run state), and later steps of the source leave the value unchanged."""
    cfg = make_env_config(task="coopnav/Heterogeneous-v1", mission_time=100.0)
    core = Core(cfg, 4)
    core.reset([np.random.SeedSequence(i) for i in range(4)])
    q = np.array(core.est.q)
    assert q.shape == (4, 3)
    value = core.est.save_runs()
    P = np.array(value.state["P"])
    plan = Core(cfg, 1)
    plan.est.load_runs(value, np.array([3, 3, 0]))
    np.testing.assert_array_equal(plan.est.q, q)
    np.testing.assert_array_equal(plan.est.P, P[[3, 3, 0]])
    core.step(np.array([1, 2, 3, 1]), np.zeros((4, 3), bool))
    np.testing.assert_array_equal(value.state["P"], P)
    assert not np.array_equal(core.est.P, P)
