"""One schedule implementation: the World and the fixed-schedule policies drive the same
round robin and surfacing events; the runner's per-slot callback."""

from __future__ import annotations

import numpy as np
import pytest

from agents import Fig8Schedule, PeriodicSurfacing, spec_of
from coopnav_env import World, preset
from coopnav_env.commands.consistency import nees_over_time
from coopnav_env.metrics import pose_nees
from coopnav_env.rng import run_seeds
from coopnav_env.runner import run_monte_carlo
from coopnav_env.schedules import EventSchedule, event_cost, event_hold, round_robin


def surfaced_of(world):
    """(slots, B, N) at the surface at the end of each slot, and the GPS fixes, of a mission
    under the World's own schedules."""
    ends, fixes = [], 0
    while not world.done:
        block = world.step_slot()
        ends.append(block.surfaced[:, -1])
        fixes += sum(int(ev.mask.sum()) for ev in block.events if hasattr(ev, "mask"))
    return np.array(ends), fixes


def test_event_schedule_windows_and_picks():
    ev = EventSchedule(3, every=4, hold=2, pick="cyclic")
    k = np.arange(20)
    active, e = ev.window(k)
    np.testing.assert_array_equal(np.nonzero(active)[0], [4, 5, 8, 9, 12, 13, 16, 17])
    up = ev.commands(k)
    assert (up.sum(axis=1) == active).all()
    np.testing.assert_array_equal(np.argmax(up[active], axis=1) + 1, [1, 1, 2, 2, 3, 3, 1, 1])
    # random picks: drawn only when an event starts, held for its window, per copy
    rnd = EventSchedule(3, every=4, hold=2, pick="random")
    calls = []

    def draw(B):
        calls.append(B)
        return np.array([3, 2])

    for slot in range(10):
        up = rnd.commands(np.full(2, slot), draw)
        if slot in (4, 5, 8, 9):
            np.testing.assert_array_equal(np.argmax(up, axis=1) + 1, [3, 2])
        else:
            assert not up.any()
    assert calls == [2, 2]  # slots 4 and 8
    with pytest.raises(ValueError, match="every must be an integer >= 1"):
        EventSchedule(3, every=0, hold=1)
    with pytest.raises(ValueError, match="pick must be 'cyclic' or 'random'"):
        EventSchedule(3, every=2, hold=1, pick="next")


def test_event_hold_and_cost_are_the_policies_formula():
    spec = spec_of(dict(estimator="prediction"))  # 5 s slots, 10 s ascent and dive
    for dwell in (1, 2):
        hold = event_hold(spec.observation_time, spec.surface_time, spec.acquisition_time, dwell)
        assert spec.event_hold(dwell) == hold == 2 + dwell
        assert spec.event_cost(dwell) == event_cost(spec.observation_time, spec.surface_time,
                                                    spec.acquisition_time, spec.dive_time, dwell)
        assert PeriodicSurfacing(spec, every=20, dwell=dwell).events.hold == hold
    assert event_hold(5.0, 0.0) == 1  # the paper's instantaneous surfacing: one slot


def test_world_round_robin_is_the_shared_one():
    cfg = preset("paper_table1", duration=60.0)
    world = World(cfg, seeds=0, batch=2)
    targets = []
    while not world.done:
        targets.append(world.scheduled_target())
        world.step_slot()
    k = np.arange(cfg.n_slots)[:, None].repeat(2, axis=1)
    np.testing.assert_array_equal(targets, round_robin(k, cfg.n_auvs - 1))
    assert sorted(set(np.array(targets).ravel())) == [1, 2, 3]


def test_world_fig8_is_one_fauv_per_event_slot_with_instant_surfacing():
    cfg = preset("paper_fig8", duration=300.0)
    up, fixes = surfaced_of(World(cfg, seeds=4, batch=6))
    every = round(cfg.gps.interval / cfg.observation_time)
    slots = np.nonzero(up.any(axis=(1, 2)))[0]
    np.testing.assert_array_equal(slots, np.arange(every, cfg.n_slots, every))
    assert (up[slots].sum(axis=2) == 1).all() and not up[..., 0].any()  # never the CAUV
    assert len(set(np.argmax(up[slots], axis=2).ravel())) > 1 and fixes > 0  # drawn picks


def test_world_fig8_holds_the_ascent_like_the_policy_and_reaches_the_surface():
    cfg = preset("paper_fig8", duration=300.0, gps__surface_time=10.0, gps__dive_time=10.0)
    hold = event_hold(cfg.observation_time, cfg.gps.ascent_time)
    assert hold == 3  # two slots rising, one at the surface
    up, fixes = surfaced_of(World(cfg, seeds=4, batch=5))
    every = round(cfg.gps.interval / cfg.observation_time)
    slots = np.nonzero(up.any(axis=(1, 2)))[0]
    # at the surface from the end of the ascent to the end of the hold window (a one-slot
    # command would never get there)
    np.testing.assert_array_equal(slots, [e + j for e in range(every, cfg.n_slots, every)
                                          for j in range(1, hold)])
    assert (up[slots].sum(axis=2) == 1).all() and fixes > 0
    # a run's schedule depends on its seed alone, never on its batch
    alone, _ = surfaced_of(World(cfg, seeds=[run_seeds(4, 5)[3]]))
    np.testing.assert_array_equal(alone[:, 0], up[:, 3])


def test_fig8_policy_drives_the_same_event_schedule():
    pol = Fig8Schedule(dict(estimator="prediction"), seed=1)
    assert isinstance(pol.events, EventSchedule) and pol.events.pick == "random"
    assert (pol.events.every, pol.events.hold) == (20, pol.spec.event_hold(1))


def test_runner_calls_on_slot_after_every_slot_of_every_chunk():
    cfg = preset("paper_table1", duration=40.0)
    seen, nees = [], {}

    def on_slot(k, runs, block, ests):
        seen.append((k, runs.start, runs.stop, block.k0))
        mean, cov = ests["alg2"].beliefs()
        nees.setdefault(runs.start, 0.0)
        nees[runs.start] = nees[runs.start] + pose_nees(block.truth[:, -1], mean, cov)

    res = run_monte_carlo(cfg, ["alg2"], runs=5, seed=2, batch=3, progress=False,
                          on_slot=on_slot)
    S, T = cfg.n_slots, cfg.slot_steps
    assert seen == [(k, a, b, k * T) for a, b in ((0, 3), (3, 5)) for k in range(S)]
    # the callback sees the estimators after the slot: its average is the runner's NEES
    np.testing.assert_allclose(np.concatenate([nees[0], nees[3]]) / S, res.nees["alg2"],
                               rtol=1e-12)


def test_consistency_runs_are_the_runners():
    cfg = preset("paper_table1", duration=40.0)
    names = ["prediction", "alg2"]
    sums, S, err = nees_over_time(cfg, names, runs=4, seed=1, batch=3)
    res = run_monte_carlo(cfg, names, runs=4, seed=1, batch=3, progress=False)
    for n in names:
        np.testing.assert_array_equal(err[n], res.err[n])
        np.testing.assert_allclose(sums[n]["cauv_pose_run"], res.nees[n][:, 0], rtol=1e-12)
        np.testing.assert_allclose(sums[n]["pose"].sum(axis=0) / S, res.nees[n].sum(axis=0),
                                   rtol=1e-12)
    assert np.all(np.isfinite(sums["alg2"]["unobs"])) and S == cfg.n_slots


def test_the_event_tracker_clears_at_episode_start_and_ends_refused_events():
    """event_holds / advance_holds, the one event tracker of SurfacingEvents, both greedy
    heuristics and the planner's rollouts, on hand-made counters."""
    from coopnav_env.schedules import advance_holds, event_holds

    np.testing.assert_array_equal(event_holds(None, np.array([0, 3]), 2), np.zeros((2, 2)))
    held = np.array([[2, 1], [3, 0]])
    out = event_holds(held, np.array([0, 5]), 2)  # copy 0 starts an episode
    np.testing.assert_array_equal(out, [[0, 0], [3, 0]])
    assert out.dtype == np.int64 and held[0, 0] == 2  # a new array; the input is untouched
    np.testing.assert_array_equal(event_holds(held, np.array([4, 4, 4]), 2), np.zeros((3, 2)))
    h = np.array([[2, 1, 0]])
    np.testing.assert_array_equal(advance_holds(h), [[1, 0, 0]])
    # FAUV 1's command was refused: its event ends; FAUV 2's last held slot went out
    np.testing.assert_array_equal(advance_holds(h, np.array([[False, True, False]])),
                                  [[0, 0, 0]])
    np.testing.assert_array_equal(advance_holds(h, np.array([[True, True, False]])),
                                  [[1, 0, 0]])


def test_fig8_budget_is_one_formula_for_the_tasks_and_the_marker():
    """5 events in 120 slots of 5 s (slots 20, 40, .., 100), each a 10 s ascent (2 slots),
    one slot at the surface and a 10 s dive: 5 x 25 = 125 vehicle-seconds; a 30 s time to
    first fix holds 8 + 1 slots: 5 x 55."""
    from agents.schedules import fig8_budget as marker_budget
    from coopnav_env.schedules import fig8_budget
    from coopnav_env.tasks import get_task, suite_tasks
    from coopnav_env.tasks._common import fig8_budget as task_budget

    assert fig8_budget(5.0, 120, 10.0, 0.0, 10.0) == 125.0
    assert fig8_budget(5.0, 120, 10.0, 30.0, 10.0) == 275.0
    assert fig8_budget(5.0, 20, 10.0, 0.0, 10.0) == 0.0  # slot 20 is past the mission
    assert fig8_budget(5.0, 120, 10.0, 0.0, 10.0, interval=50.0, dwell=2) == 11 * 30.0
    for tid in suite_tasks():
        t = get_task(tid)
        g = t.scenario.gps
        assert task_budget(t.scenario) == fig8_budget(
            t.scenario.observation_time, t.scenario.n_slots, g.ascent_time, g.acquisition_time,
            g.descent_time)
        assert marker_budget({"task": tid}) == task_budget(t.scenario)


def test_direction_weights_hand_computed():
    """Growth 0.5 on variances 2 (FAUV variance 1, R = 1), a range just delivered along
    direction 1: 2.5 - 2.5^2 / 4.5 = 10/9 there, 5/2 elsewhere; mean-one weights 8/13 and
    18/13, whether the variance is given per direction or isotropic."""
    from coopnav_env.schedules import direction_weights, range_gain

    assert range_gain(np.array(2.5), np.array(1.0), 1.0) == pytest.approx(6.25 / 4.5)
    w, f = np.ones((1, 2)), np.ones((1, 2))
    started, just = np.array([[True]]), np.array([[True, False]])
    per = direction_weights(w, np.full((1, 2), 2.0), f, 1.0, 0.5, started, just)
    iso = direction_weights(w, np.full((1, 1), 2.0), f, 1.0, 0.5, started, just)
    np.testing.assert_allclose(per, [[8 / 13, 18 / 13]])
    np.testing.assert_allclose(iso, [[8 / 13, 18 / 13]])
    # per direction, the weights are relative to each direction's own variance
    per2 = direction_weights(w, np.array([[2.0, 4.0]]), f, 1.0, 0.5, started, just)
    rel = np.array([10 / 9 / 2, 4.5 / 4])
    np.testing.assert_allclose(per2, [rel / rel.mean()])
    # a copy at its first slot keeps its weights (nothing was ranged yet)
    kept = direction_weights(np.array([[0.5, 1.5]]), np.full((1, 2), 2.0), f, 1.0, 0.5,
                             np.array([[False]]), np.array([[False, False]]))
    np.testing.assert_array_equal(kept, [[0.5, 1.5]])
