"""Simulator features for the scheduling tasks: heterogeneous odometry, range-dependent
delivery, surfacing from depth, spread-out missions, 8-vehicle teams, ocean current."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav_env import World, preset
from coopnav_env.config import MissionConfig, OdometryNoise
from coopnav_env.missions import lane_turns, make_mission
from coopnav_env.runner import estimator_from_config, run_monte_carlo
from estimators import available, estimator_class, make_estimator
from estimators.events import GpsEvent
from estimators.models import integrate

ALL = [n for n in ("prediction", "cona", "cona_modified", "alg1", "alg2", "cekf", "ci")
       if n in available()]
DEG = math.pi / 180


def het_team(base: str = "paper_table1_literal", **kw):
    """Four vehicles with very different dead-reckoning quality (a heterogeneous team)."""
    vo = (OdometryNoise(var_vx=0.002, var_vy=0.002, var_turn=(0.1 * DEG) ** 2),
          OdometryNoise(var_vx=0.02, var_vy=0.02, var_turn=(0.5 * DEG) ** 2),
          OdometryNoise(var_vx=0.08, var_vy=0.04, var_turn=(1.5 * DEG) ** 2),
          OdometryNoise(var_vx=0.2, var_vy=0.2, var_turn=(3.0 * DEG) ** 2))
    return preset(base, vehicle_odometry=vo, **kw)


# --------------------------------------------------------------------- 1. heterogeneous
def test_truth_noise_of_each_vehicle_uses_its_own_q_and_bias():
    cfg = het_team(duration=100.0)
    vo = list(cfg.vehicle_odometry)
    vo[2] = OdometryNoise(var_vx=0.08, var_vy=0.04, var_turn=(1.5 * DEG) ** 2, gyro_bias=0.01)
    cfg = cfg.with_(vehicle_odometry=tuple(vo))
    world = World(cfg, seeds=0, batch=32)
    d = []
    while not world.done:
        b = world.step_slot()
        d.append(b.u_meas - b.u_true)
    d = np.concatenate(d, axis=1).reshape(-1, 4, 3)  # (samples, N, 3)
    n = d.shape[0]
    q = cfg.q_per_vehicle
    np.testing.assert_allclose(d.var(0), q, rtol=6 * np.sqrt(2 / n))
    assert abs(d[:, 2, 2].mean() - 0.01) < 5 * np.sqrt(q[2, 2] / n)
    assert abs(d[:, 1, 2].mean()) < 5 * np.sqrt(q[1, 2] / n)


def test_uniform_per_vehicle_q_equals_the_tuple_path_bit_for_bit():
    cfg = preset("paper_fig8", duration=150.0, gps__interval=50.0)
    q = np.tile(cfg.odometry.q, (cfg.n_auvs, 1))
    fac = {}
    for n in ALL:
        fac[n] = lambda c, n=n: estimator_from_config(n, c)
        fac[n + "_rows"] = lambda c, n=n: estimator_from_config(n, c, q=q)
    res = run_monte_carlo(cfg, fac, runs=6, seed=2, progress=False)
    for n in ALL:
        np.testing.assert_array_equal(res.err[n], res.err[n + "_rows"])
        np.testing.assert_array_equal(res.nees[n], res.nees[n + "_rows"])
    # and estimator_from_config passes the tuple unless vehicle_odometry is set
    assert estimator_from_config("alg2", cfg).q == cfg.odometry.q
    assert estimator_from_config("alg2", het_team()).q.shape == (4, 3)


@pytest.mark.parametrize("name", ["prediction", "alg2", "cekf"])
def test_each_filter_is_consistent_with_its_own_q_not_the_nominal_one(name):
    """NEES of vehicle v: with its own Q near the 3 degrees of freedom, with the team's
    nominal Q (``odometry``) far off (over- or under-confident)."""
    cfg = het_team(duration=150.0, initial__random_heading=False)
    nominal = cfg.odometry.q
    res = run_monte_carlo(cfg, {"own": lambda c: estimator_from_config(name, c),
                                "nominal": lambda c: estimator_from_config(name, c, q=nominal)},
                          runs=200, seed=0, progress=False)
    own = res.nees["own"].mean(0)
    nom = res.nees["nominal"].mean(0)
    for v in range(4):
        assert abs(math.log(own[v] / 3.0)) < abs(math.log(nom[v] / 3.0)), (v, own, nom)
    assert np.all((own > 2.0) & (own < 4.5)), own
    if name == "prediction":
        # alone, the well-equipped CAUV is under-confident with the nominal Q, the worst
        # FAUV over-confident
        assert nom[0] < 1.0 and nom[3] > 6.0


def test_every_estimator_runs_a_heterogeneous_team_with_surfacing():
    cfg = het_team("paper_fig8", duration=200.0, gps__interval=50.0)
    res = run_monte_carlo(cfg, ALL, runs=6, seed=1, progress=False, check_numerics=True)
    for n in ALL:
        assert np.all(np.isfinite(res.err[n]))
    assert res.err["alg2"][:, 0].mean() < res.err["prediction"][:, 0].mean()


def test_estimators_validate_per_vehicle_q_shape():
    with pytest.raises(ValueError, match=r"q must be 3 finite non-negative variances or an "
                                         r"\(4, 3\) array of them"):
        make_estimator("alg2", n_vehicles=4, dt=0.1, q=np.zeros((3, 3)), range_var=0.5)
    with pytest.raises(ValueError, match="q must be 3 finite non-negative variances"):
        make_estimator("alg2", n_vehicles=2, dt=0.1, q=[[0.1, 0.1, -1], [0, 0, 0]], range_var=0.5)


# --------------------------------------------------------------------- 2. delivery
def test_logistic_delivery_follows_the_true_distance():
    cfg = preset("paper_fig2", duration=600.0, n_auvs=4,
                 mission=MissionConfig(kind="stations", spacing=150.0, circle_radius=20.0),
                 initial__random_heading=False, acoustic__delivery="logistic",
                 acoustic__range50=250.0, acoustic__range_width=60.0,
                 acoustic__packet_loss=0.1)
    world = World(cfg, seeds=4, batch=64)
    d, ok = [], []
    while not world.done:
        r = world.step_slot().ranges
        a = r.attempted
        d.append(r.true_range[a])
        ok.append(r.delivered[a])
        assert not np.any(r.delivered & r.lost)
    d, ok = np.concatenate(d), np.concatenate(ok)
    assert d.min() < 150 and d.max() > 450  # the stations give a wide range of distances
    p = cfg.acoustic.delivery_probability(d)
    # calibrated overall and within distance bins
    assert abs(ok.mean() - p.mean()) < 4 * np.sqrt((p * (1 - p)).sum()) / len(p)
    for lo, hi in ((0, 150), (200, 300), (350, 1e4)):
        sel = (d >= lo) & (d < hi)
        assert sel.sum() > 100
        sd = np.sqrt((p[sel] * (1 - p[sel])).sum()) / sel.sum()
        assert abs(ok[sel].mean() - p[sel].mean()) < 4 * sd + 1e-3, (lo, hi)
    assert ok[d < 150].mean() > 0.75 and ok[d > 450].mean() < 0.05


# --------------------------------------------------------------------- 3. surfacing
def test_surfacing_from_depth_and_gps_acquisition():
    """20 m at 0.5 m/s: 40 s up; then 12 s to acquire (longer than a 5 s slot: the
    clock carries over slots); fixes every 1 s until the dive; after a dive the clock
    restarts."""
    cfg = preset("default", duration=200.0, gps__surface_time=0.0, gps__dive_time=0.0,
                 gps__depth=20.0, gps__vertical_speed=0.5, gps__acquisition_time=12.0)
    assert cfg.gps.ascent_time == 40.0
    world = World(cfg, seeds=0)
    up = np.zeros((1, 4), bool)
    up[0, 2] = True
    fixes, at_top, away, acq = [], [], [], []
    for slot in range(24):
        cmd = up if slot < 14 or slot >= 16 else np.zeros((1, 4), bool)
        b = world.step_slot(target=np.array([1]), surface=cmd)
        at_top.append(b.surfaced[0, 1:, 2])
        acq.append(b.acquired[0, 1:, 2])
        assert not np.any(b.acquired & ~b.surfaced)
        away.append(b.away[0, :, 2])
        for e in b.events:
            if isinstance(e, GpsEvent):
                assert e.mask[0, 2] and not e.mask[0, [0, 1, 3]].any()
                fixes.append(round(e.time, 6))
    t_top = 0.1 * (1 + np.flatnonzero(np.concatenate(at_top)))
    assert t_top[0] == pytest.approx(40.0)
    t_acq = 0.1 * (1 + np.flatnonzero(np.concatenate(acq)))
    assert t_acq[0] == pytest.approx(52.0)
    # first fix 40 + 12 s; the dive at 70 s takes 40 s (back at depth at 110 s), the
    # second ascent starts at 80 s from 25 % of the way down: at the surface at 90 s
    assert fixes[0] == pytest.approx(52.0)
    assert fixes[:19] == pytest.approx(list(np.arange(52.0, 70.5, 1.0)))
    assert fixes[19] == pytest.approx(90.0 + 12.0)
    assert fixes[-1] == pytest.approx(120.0)
    assert np.concatenate(away).sum() * 0.1 == pytest.approx(120.0)


def test_vertical_speed_moves_surfacing_costs_in_the_env():
    from coopnav_env.env import Core, make_env_config

    ec = make_env_config(mission_time=100.0, gps__surface_time=0.0, gps__dive_time=0.0,
                         gps__depth=15.0, gps__vertical_speed=1.0)
    core = Core(ec, batch=1)
    core.reset(list(np.random.SeedSequence(0).spawn(1)))
    ss, top = [], []
    for _ in range(5):
        core.step(np.zeros(1, np.int64), np.array([[True, False, False]]))
        ss.append(core.surface_seconds[0, 1])
        top.append(bool(core.surfaced[0, 1]))
    assert sum(ss) == pytest.approx(25.0)
    assert top == [False, False, True, True, True]  # 15 m at 1 m/s: 15 s up


# --------------------------------------------------------------------- 4. missions
def test_lanes_keep_every_vehicle_in_its_lane():
    N, sp = 8, 150.0
    cfg = MissionConfig(kind="lanes", spacing=sp, speed=1.0, fauv_speed=1.5, leg_length=200.0)
    m = make_mission(cfg, N)
    assert not m.closed_loop
    starts = m.nominal_start()
    mid = (N - 1) // 2
    assert starts[0, 1] == 0.0  # the CAUV in the middle lane
    assert sorted(starts[:, 1]) == pytest.approx(list((np.arange(N) - mid) * sp))
    t = np.arange(30000) * 0.1
    u = m.controls(t)
    assert np.all(u[:, 0, 0] == 1.0) and np.all(u[:, 1:, 0] == 1.5)
    tr = integrate(starts[None], u[None], 0.1)[0]
    y = tr[..., 1]
    for n in range(N):
        assert y[:, n].min() >= starts[n, 1] - 1.0
        assert y[:, n].max() <= starts[n, 1] + sp + 1.0
    # the FAUV lanes are swept back and forth: each vehicle returns to its lane start
    spd = [1.0] + [1.5] * (N - 1)
    for n in range(N):
        m_turns = lane_turns(spd[n], cfg.turn_rate, sp)
        period = 2 * m_turns * (cfg.leg_length / spd[n] + math.pi / cfg.turn_rate)
        k = int(round(period / 0.1))
        np.testing.assert_allclose(tr[k, n, :2], starts[n, :2], atol=2.0)
    spread = np.ptp(tr[..., 1], axis=1)
    assert spread.min() > 6 * sp  # the team is spread over ~1 km


def test_stations_distances_change_strongly():
    cfg = MissionConfig(kind="stations", spacing=120.0, circle_radius=15.0, circle_speed=0.5)
    m = make_mission(cfg, 5)
    t = np.arange(6000) * 0.1
    tr = integrate(m.nominal_start()[None], m.controls(t)[None], 0.1)[0]
    assert np.all(tr[:, 0, 1] == 0.0) and np.all(tr[:, 0, 2] == 0.0)  # straight transect
    for i in range(1, 5):
        side = 1.0 if i % 2 else -1.0
        centre = np.array([i * 120.0, side * 120.0])
        r = np.linalg.norm(tr[:, i, :2] - centre, axis=1)
        np.testing.assert_allclose(r, 15.0, atol=0.05)  # Euler circle: centre off by ~v dt/2
        dist = np.linalg.norm(tr[:, i, :2] - tr[:, 0, :2], axis=1)
        assert dist.max() / dist.min() > 2.5


@pytest.mark.parametrize("kind", ["lanes", "stations"])
def test_eight_vehicle_team_runs_every_estimator(kind):
    cfg = preset("default", n_auvs=8, duration=200.0, gps__schedule="random_every",
                 gps__interval=50.0, initial__random_heading=False,
                 mission=MissionConfig(kind=kind, spacing=200.0),
                 acoustic__delivery="logistic", acoustic__range50=900.0,
                 acoustic__range_width=150.0)
    res = run_monte_carlo(cfg, ALL, runs=8, seed=0, progress=False, check_numerics=True)
    pred = res.err["prediction"][:, 0].mean()
    for n in ALL:
        assert np.all(np.isfinite(res.err[n])) and res.err[n].shape == (8, 8)
    assert res.err["alg2"][:, 0].mean() < pred
    assert res.delivered.sum() < res.attempted.sum()  # some links are too long
    # every message layout still fits the 32-byte frame with 8 vehicles
    for n in ALL:
        cls = estimator_class(n)
        for layout in (cls.uplink, cls.downlink):
            assert layout is None or layout.size <= 32
        est = make_estimator(n, n_vehicles=8, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5,
                             frame_bytes=32, oversize="error")
        assert not est.drop_messages


# --------------------------------------------------------------------- 5. current
def test_current_drifts_the_truth_and_not_the_odometry():
    base = preset("paper_fig2", duration=30.0)
    cur = base.with_(current=(0.1, -0.05))
    w0, w1 = World(base, seeds=1, batch=3), World(cur, seeds=1, batch=3)
    for _ in range(base.n_slots):
        b0, b1 = w0.step_slot(), w1.step_slot()
        np.testing.assert_array_equal(b0.u_meas, b1.u_meas)
        t = (b0.k0 + np.arange(b0.T + 1)) * base.dt
        np.testing.assert_allclose(b1.truth[..., 0] - b0.truth[..., 0],
                                   np.broadcast_to(0.1 * t[None, :, None], b0.truth.shape[:3]),
                                   atol=1e-9)
        np.testing.assert_allclose(b1.truth[..., 1] - b0.truth[..., 1],
                                   np.broadcast_to(-0.05 * t[None, :, None], b0.truth.shape[:3]),
                                   atol=1e-9)
        np.testing.assert_array_equal(b0.truth[..., 2], b1.truth[..., 2])
    np.testing.assert_allclose(w1.current, [[0.1, -0.05]] * 3)


def test_random_current_per_run_from_its_own_stream():
    cfg = preset("paper_fig2", duration=10.0, current=(0.05, 0.0), current_std=0.1)
    w = World(cfg, seeds=0, batch=400)
    c = w.current
    assert abs(c[:, 0].mean() - 0.05) < 4 * 0.1 / 20 and abs(c[:, 1].mean()) < 4 * 0.1 / 20
    np.testing.assert_allclose(c.std(0), 0.1, rtol=0.15)
    # batch independence, and the other streams are untouched by the new one
    alone = World(cfg, seeds=[w.seeds[7]])
    np.testing.assert_array_equal(alone.current[0], c[7])
    plain = World(preset("paper_fig2", duration=10.0), seeds=0, batch=400)
    np.testing.assert_array_equal(plain.step_slot().u_meas, w.step_slot().u_meas)


def test_current_also_drifts_closed_loop_missions():
    cfg = preset("default", duration=20.0, mission__kind="waypoints", gps__schedule="none",
                 odometry__var_vx=0.0, odometry__var_vy=0.0, odometry__var_turn=0.0)
    w0 = World(cfg, seeds=0)
    w1 = World(cfg.with_(current=(0.0, 0.2)), seeds=0)
    for _ in range(cfg.n_slots):
        b0, b1 = w0.step_slot(), w1.step_slot()
    # a pure-pursuit controller steers back: the drift is less than 0.2 m/s x 20 s
    dy = b1.truth[0, -1, :, 1] - b0.truth[0, -1, :, 1]
    assert np.all(np.abs(dy) > 0.5)
    assert np.any(np.abs(dy) < 4.0 + 1e-9)


def test_current_biases_dead_reckoning_and_estimators_never_see_it():
    cfg = preset("paper_table1", duration=200.0)
    res0 = run_monte_carlo(cfg, ["prediction"], runs=40, seed=0, progress=False)
    res1 = run_monte_carlo(cfg.with_(current=(0.1, 0.0)), ["prediction"], runs=40, seed=0,
                           progress=False)
    e0, e1 = res0.err["prediction"][:, 0].mean(), res1.err["prediction"][:, 0].mean()
    assert e1 > e0 + 3.0  # 0.1 m/s over 200 s drifts 20 m


# --------------------------------------------------------------------- 6. batch independence
def test_per_run_windows_equal_the_shared_window_bit_for_bit():
    """OdometryBlock.window_runs: run b's window (js[b], ks[b]) gives exactly what
    window(js[b], ks[b]) gives; an empty window leaves the state unchanged."""
    from estimators.models import OdometryBlock

    rng = np.random.default_rng(3)
    B, T, N = 6, 40, 3
    u = rng.normal(size=(B, T, N, 3)) * [1.0, 0.3, 0.2]
    q = np.array([[0.02, 0.01, 1e-4], [0.05, 0.05, 3e-4], [0.001, 0.002, 1e-5]])
    odo = OdometryBlock(u, 0.1, q)
    mean = rng.normal(size=(B, N, 3))
    A = rng.normal(size=(B, N, 3, 3))
    P = A @ np.swapaxes(A, -1, -2)
    js = np.array([0, 5, 5, 12, 40, 7])
    ks = np.array([40, 5, 30, 39, 40, 8])
    m, d, S, (Pn,) = odo.window_runs(mean, js, ks, q, (P,))
    for b in range(B):
        mb, db, Sb, (Pb,) = odo.window(mean, int(js[b]), int(ks[b]), q, (P,))
        np.testing.assert_array_equal(m[b], mb[b])
        np.testing.assert_array_equal(d[b], db[b])
        np.testing.assert_array_equal(S[b], Sb[b])
        np.testing.assert_array_equal(Pn[b], Pb[b])
    np.testing.assert_array_equal(m[1], mean[1])
    np.testing.assert_array_equal(Pn[4], P[4])
    assert not S[1].any() and not d[4].any()
    with pytest.raises(ValueError, match="windows must satisfy"):
        odo.window_runs(mean, ks, js)


def test_monte_carlo_runs_with_their_own_surfacing_equal_runs_alone():
    """A policy that surfaces a different FAUV in each run: every run of the batch
    equals the same run computed alone, for every estimator."""
    cfg = preset("default", duration=120.0, gps__surface_time=3.0, gps__dive_time=2.0)

    def policy(world, ests):
        cmd = np.zeros((world.B, world.N), bool)
        runs = np.array([int(s.spawn_key[0]) for s in world.seeds])
        cmd[np.arange(world.B), 1 + (runs + world.slot // 3) % 3] = (world.slot + runs) % 4 < 2
        return np.full(world.B, 1 + world.slot % 3), cmd

    batch = run_monte_carlo(cfg, ALL, runs=5, seed=7, policy=policy, progress=False,
                            record=True)
    for r in (0, 3, 4):
        alone = run_monte_carlo(cfg, ALL, runs=1, seed=7, run_offset=r, policy=policy,
                                progress=False, record=True)
        for n in ALL:
            np.testing.assert_array_equal(batch.err[n][r], alone.err[n][0])
            np.testing.assert_array_equal(batch.nees[n][r], alone.nees[n][0])
            # the materialized trajectories (Track.array) too
            np.testing.assert_array_equal(batch.traj[n][r], alone.traj[n][0])
    assert batch.surface_seconds[:, 1:].sum(axis=0).min() > 0


@pytest.mark.parametrize("window", ["first_order", "second_moment"])
def test_a_fix_in_one_run_splits_only_that_runs_window(window):
    from estimators.prediction import PredictionOnly

    cfg = preset("default", duration=10.0, gps__surface_time=0.0)
    w = World(cfg, seeds=0, batch=3)
    surf = np.zeros((3, 4), bool)
    surf[0, 1] = True  # only run 0 surfaces
    blk = w.step_slot(np.ones(3, np.int64), surf)
    gps = [e for e in blk.events if isinstance(e, GpsEvent)]
    assert gps and not gps[0].mask[1:].any()
    est = PredictionOnly(n_vehicles=4, dt=0.1, q=cfg.odometry.q, range_var=0.5, window=window)
    est.reset(*w.belief0)
    before = est.mean.copy()
    est.begin_block(blk.odometry())
    est.advance(gps[0].index, runs=gps[0].mask.any(axis=1))
    np.testing.assert_array_equal(est._lag, [gps[0].index, 0, 0])  # the others lag behind
    assert est.k == gps[0].index
    np.testing.assert_array_equal(est.mean[1:], before[1:])
    assert np.any(est.mean[0] != before[0])


@pytest.mark.parametrize("acq, first", [(2.5, 8.0), (3.0, 8.0), (3.1, 9.0), (0.0, 6.0)])
def test_acquisition_clock_starts_at_the_arrival(acq, first):
    """Instant ascent at the start of the second slot (t = 5 s): fixes every 1 s once the
    receiver has been at the surface for acquisition_time."""
    cfg = preset("default", duration=20.0, gps__surface_time=0.0, gps__dive_time=0.0,
                 gps__acquisition_time=acq)
    world = World(cfg, seeds=0)
    fixes = []
    for slot in range(4):
        cmd = np.zeros((1, 4), bool)
        cmd[0, 1] = slot >= 1
        b = world.step_slot(target=np.array([2]), surface=cmd)
        fixes += [e.time for e in b.events if isinstance(e, GpsEvent)]
    assert fixes[0] == pytest.approx(first)
    assert len(fixes) == int(round(20.0 - first)) + 1
