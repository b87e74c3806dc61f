"""The simulator core: dynamics, sensors, acoustic channel, GPS, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav_env import World, preset
from coopnav_env.config import DEG
from coopnav_env.missions import CallableMission, survey_controls
from coopnav_env.rng import run_seeds
from estimators.events import GpsEvent, RangeEvent, TxEvent
from estimators.models import OdometryBlock, apply_phi, integrate


def quiet(cfg, **kw):
    """No noise at all (for exact geometry checks)."""
    return cfg.with_(odometry__var_vx=0.0, odometry__var_vy=0.0, odometry__var_turn=0.0, **kw)


# --------------------------------------------------------------------- dynamics
def test_euler_unicycle_is_the_closed_form_circle():
    """Constant (v, w): the Euler points lie on the circle of radius v dt / (2 sin(w dt / 2))."""
    v, w, dt, th0 = 0.7, 0.23, 0.1, 0.4
    T = 500
    u = np.zeros((1, T, 1, 3))
    u[..., 0] = v
    u[..., 2] = w
    pose0 = np.array([[[3.0, -2.0, th0]]])
    P = integrate(pose0, u, dt)[0, :, 0]
    R = v * dt / (2 * math.sin(w * dt / 2))
    phi = th0 - w * dt / 2
    centre = pose0[0, 0, :2] + R * np.array([-math.sin(phi), math.cos(phi)])
    np.testing.assert_allclose(np.linalg.norm(P[:, :2] - centre, axis=1), R, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P[:, 2], th0 + w * dt * np.arange(T + 1), atol=1e-12)


def test_world_truth_follows_fauv_circles():
    cfg = quiet(preset("paper_fig2"), duration=60.0)
    world = World(cfg, seeds=3)
    world.reset()
    truth = np.concatenate([world.step_slot().truth[:, :-1] for _ in range(cfg.n_slots)], 1)
    m = cfg.mission
    R = m.circle_speed * cfg.dt / (2 * math.sin(m.circle_speed / m.circle_radius * cfg.dt / 2))
    for n in range(1, cfg.n_auvs):
        p = truth[0, :, n, :2]
        # centre from three points; every point at distance R
        a, b, c3 = p[0], p[len(p) // 3], p[2 * len(p) // 3]
        A = np.array([b - a, c3 - a]) * 2
        rhs = np.array([b @ b - a @ a, c3 @ c3 - a @ a])
        c = np.linalg.solve(A, rhs)
        np.testing.assert_allclose(np.linalg.norm(p - c, axis=1), R, atol=1e-6)


def test_survey_controls_speed_and_turns():
    t = np.arange(0, 400, 0.1)
    u = survey_controls(t, 1.0, 80.0, 0.1)
    assert np.all(u[:, 0] == 1.0) and np.all(u[:, 1] == 0.0)
    turning = u[:, 2] != 0
    # each half-period: 80 s straight, pi/0.1 s turning
    assert abs(turning[: int(round((80 + np.pi / 0.1) / 0.1))].sum() * 0.1 - np.pi / 0.1) < 0.2
    # net heading change over a full period is zero (left then right turn)
    period = 2 * (80 + np.pi / 0.1)
    k = int(period / 0.1)
    assert abs(u[:k, 2].sum() * 0.1) < 0.11


# --------------------------------------------------------------------- sensors
def test_odometry_noise_matches_q_and_bias():
    cfg = preset("paper_table1", duration=100.0, odometry__gyro_bias=0.01)
    world = World(cfg, seeds=0, batch=64)
    world.reset()
    d = []
    while not world.done:
        b = world.step_slot()
        d.append((b.u_meas - b.u_true).reshape(-1, 3))
    d = np.concatenate(d)
    n = len(d)
    q = np.array(cfg.odometry.q)
    mean = d.mean(0)
    assert np.all(np.abs(mean[:2]) < 5 * np.sqrt(q[:2] / n))
    assert abs(mean[2] - 0.01) < 5 * np.sqrt(q[2] / n)
    var = d.var(0)
    # sample variance of n normals: relative s.e. sqrt(2/n)
    np.testing.assert_allclose(var, q, rtol=6 * np.sqrt(2 / n))


def test_range_noise_matches_r_and_travel_time():
    cfg = preset("paper_table1", duration=300.0, acoustic__range_var=0.5)
    world = World(cfg, seeds=1, batch=32)
    world.reset()
    err, tau_ok = [], []
    while not world.done:
        b = world.step_slot()
        ev = [e for e in b.events if isinstance(e, RangeEvent)]
        if not ev:
            continue
        r = b.ranges
        err.append((ev[0].z - r.true_range)[r.delivered])
        tau_ok.append(np.allclose(r.travel_time, r.true_range / 1500.0))
    err = np.concatenate(err)
    assert abs(err.mean()) < 5 * np.sqrt(0.5 / len(err))
    assert abs(err.var() - 0.5) < 6 * 0.5 * np.sqrt(2 / len(err))
    assert all(tau_ok)


def test_true_range_is_between_transmit_and_reception_positions():
    cfg = quiet(preset("paper_fig2", duration=10.0), acoustic__sound_speed=20.0,
                acoustic__guard_time=4.0, acoustic__range_var=1e-9)
    world = World(cfg, seeds=0)
    world.reset()
    b = world.step_slot()
    tx = next(e for e in b.events if isinstance(e, TxEvent))
    rg = next(e for e in b.events if isinstance(e, RangeEvent))
    assert rg.valid[0]
    s = rg.sender[0]
    tau = b.ranges.travel_time[0]
    # reception time, in sub-steps, then interpolate the CAUV there
    f = tx.index + tau / cfg.dt
    i0 = int(np.floor(f))
    w = f - i0
    pc = (1 - w) * b.truth[0, i0, 0, :2] + w * b.truth[0, i0 + 1, 0, :2]
    d = np.linalg.norm(pc - b.truth[0, tx.index, s, :2])
    assert abs(d - 20.0 * tau) < 1e-6
    assert abs(rg.z[0] - d) < 1e-3
    assert abs(rg.rx_lag[0] - (cfg.acoustic.guard_time - tau)) < 1e-9


# --------------------------------------------------------------------- TDMA
def test_round_robin_schedule_and_event_timing():
    cfg = preset("paper_table1", duration=62.0)  # 12 complete slots + a 2 s partial one
    world = World(cfg, seeds=0, batch=2)
    world.reset()
    targets, kinds = [], []
    G = cfg.guard_steps
    while not world.done:
        b = world.step_slot()
        targets.append(b.target[0])
        kinds.append([(type(e).__name__, e.index) for e in b.events])
        if b.T == cfg.slot_steps:
            assert kinds[-1] == [("TxEvent", b.T - G), ("RangeEvent", b.T)]
    assert targets[:12] == [1, 2, 3] * 4
    assert targets[12] == 0 and kinds[12] == []  # the partial slot has no exchange
    assert world.k == cfg.n_steps


def test_external_schedule_requires_and_validates_target():
    cfg = preset("default", duration=20.0, acoustic__schedule="external")
    world = World(cfg, seeds=0, batch=2)
    world.reset()
    with pytest.raises(ValueError, match="pass target"):
        world.step_slot(surface=np.zeros((2, 4), bool))
    with pytest.raises(ValueError, match=r"target values must be in \[0, 3\]"):
        world.step_slot(target=np.array([1, 7]), surface=np.zeros((2, 4), bool))
    with pytest.raises(ValueError, match="surface must be a bool array of shape"):
        world.step_slot(target=np.array([1, 2]), surface=np.zeros((2, 3), bool))
    b = world.step_slot(target=np.array([0, 2]), surface=np.zeros((2, 4), bool))
    assert list(b.target) == [0, 2]
    assert not b.ranges.attempted[0] and b.ranges.delivered[1]


def test_loss_outlier_and_max_range_rates():
    cfg = preset("paper_table1", duration=300.0, acoustic__packet_loss=0.3,
                 acoustic__outlier_prob=0.2, acoustic__outlier_max=10.0)
    world = World(cfg, seeds=5, batch=64)
    world.reset()
    att = lost = outl = 0
    excess = []
    while not world.done:
        b = world.step_slot()
        r = b.ranges
        att += r.attempted.sum()
        lost += r.lost.sum()
        outl += r.outlier.sum()
        rg = [e for e in b.events if isinstance(e, RangeEvent)]
        if rg:
            excess.append((rg[0].z - r.true_range)[r.outlier])
        assert not np.any(r.delivered & r.lost)
    p_loss = lost / att
    assert abs(p_loss - 0.3) < 4 * np.sqrt(0.3 * 0.7 / att)
    delivered = att - lost
    p_out = outl / delivered
    assert abs(p_out - 0.2) < 4 * np.sqrt(0.2 * 0.8 / delivered)
    ex = np.concatenate(excess)
    # outliers are too long by U(0, 10): mean 5 (range noise sigma 0.7 around it)
    assert abs(ex.mean() - 5.0) < 0.5 and ex.max() < 10 + 4 * np.sqrt(0.5)

    far = preset("paper_table1", duration=20.0, acoustic__max_range=1.0)
    w2 = World(far, seeds=0, batch=8)
    w2.reset()
    b = w2.step_slot()
    assert b.ranges.out_of_range.all() and not b.ranges.delivered.any()


def test_late_replies_are_lost():
    cfg = preset("paper_table1", duration=10.0, acoustic__sound_speed=1.0,
                 acoustic__guard_time=0.5)
    world = World(cfg, seeds=0, batch=8)
    world.reset()
    b = world.step_slot()
    r = b.ranges
    assert np.array_equal(r.late, r.true_range > 0.5)
    assert not np.any(r.delivered & r.late)


# --------------------------------------------------------------------- GPS
def test_gps_fixes_only_at_the_surface_at_the_configured_rate():
    cfg = preset("paper_fig7", duration=20.0, gps__period=2.0)
    world = World(cfg, seeds=0, batch=3)
    world.reset()
    fixes = []
    for _ in range(cfg.n_slots):
        b = world.step_slot()
        for e in b.events:
            if isinstance(e, GpsEvent):
                fixes.append(e.time)
                assert e.mask[:, 1].all() and not e.mask[:, [0, 2, 3]].any()
                np.testing.assert_allclose(e.z[:, 1], b.truth[:, e.index, 1], atol=10.0)
    np.testing.assert_allclose(fixes, np.arange(2.0, 20.01, 2.0))


def test_surfacing_and_diving_take_time():
    cfg = preset("default", duration=60.0, gps__surface_time=7.0, gps__dive_time=3.0,
                 gps__period=1.0)
    world = World(cfg, seeds=0)
    world.reset()
    up = np.zeros((1, 4), bool)
    up[0, 2] = True
    first_fix = None
    secs = []
    for _ in range(4):
        b = world.step_slot(target=np.array([1]), surface=up)
        secs.append(b.surface_seconds[0, 2])
        for e in b.events:
            if isinstance(e, GpsEvent) and first_fix is None:
                first_fix = e.time
    assert first_fix == pytest.approx(7.0)
    assert secs == pytest.approx([5.0] * 4)
    # dive: 3 s away from depth, no fixes
    b = world.step_slot(target=np.array([1]), surface=np.zeros((1, 4), bool))
    assert b.surface_seconds[0, 2] == pytest.approx(2.9, abs=0.11)
    assert not any(isinstance(e, GpsEvent) for e in b.events)


def test_fig8_schedule_surfaces_one_random_fauv_every_interval():
    cfg = preset("paper_fig8", duration=700.0)
    world = World(cfg, seeds=2, batch=4)
    world.reset()
    chosen = []
    while not world.done:
        b = world.step_slot()
        up = b.surfaced[:, 1].any(axis=0)  # first sub-step after the start
        if up.any():
            chosen.append((world.slot - 1, np.flatnonzero(b.surfaced[0, -1])))
            assert b.surfaced[:, -1, 0].sum() == 0  # never the CAUV
            assert (b.surfaced[:, -1].sum(axis=1) == 1).all()
    assert [c[0] for c in chosen] == [20, 40, 60, 80, 100, 120]
    assert len({int(c[1][0]) for c in chosen}) > 1  # random choice


# --------------------------------------------------------------------- seeds
def _collect(world, n_slots):
    out = []
    for _ in range(n_slots):
        b = world.step_slot()
        out.append((b.truth, b.u_meas, [getattr(e, "z", None) for e in b.events]))
    return out


def test_a_run_depends_on_its_seed_alone():
    cfg = preset("paper_table1", duration=30.0, acoustic__packet_loss=0.2,
                 acoustic__outlier_prob=0.1, acoustic__outlier_max=5.0)
    seeds = run_seeds(11, 5)
    big = World(cfg, seeds=seeds)
    m_big, _ = big.reset()
    alone = World(cfg, seeds=[seeds[3]])
    m_alone, _ = alone.reset()
    other = World(cfg, seeds=[seeds[1], seeds[3]])
    other.reset()
    np.testing.assert_array_equal(m_big[3], m_alone[0])
    for (tb, ub, zb), (ta, ua, za), (to, _uo, _zo) in zip(_collect(big, 6), _collect(alone, 6),
                                                       _collect(other, 6)):
        np.testing.assert_array_equal(tb[3], ta[0])
        np.testing.assert_array_equal(ub[3], ua[0])
        np.testing.assert_array_equal(tb[3], to[1])
        for a, c in zip(zb, za):
            if a is not None:
                np.testing.assert_array_equal(a[3], c[0])
    # and the same seed twice is bit-identical
    w1, w2 = World(cfg, seeds=7, batch=2), World(cfg, seeds=7, batch=2)
    for (a, b_, _), (c, d, _) in zip(_collect(w1, 3), _collect(w2, 3)):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b_, d)


def test_monte_carlo_chunking_does_not_change_results():
    from coopnav_env import run_monte_carlo

    cfg = preset("paper_table1", duration=60.0)
    a = run_monte_carlo(cfg, ["prediction"], runs=6, seed=4, progress=False)
    b = run_monte_carlo(cfg, ["prediction"], runs=6, seed=4, batch=4, progress=False)
    np.testing.assert_array_equal(a.err["prediction"], b.err["prediction"])


# --------------------------------------------------------------------- missions
def test_callable_and_waypoint_missions():
    cfg = quiet(preset("paper_table1", duration=20.0))

    def straight(t):
        u = np.zeros((len(t), 4, 3))
        u[..., 0] = 2.0
        return u

    w = World(cfg, seeds=0, mission=CallableMission(4, straight))
    w.reset()
    p0 = w.pose.copy()
    while not w.done:
        w.step_slot()
    np.testing.assert_allclose(np.linalg.norm(w.pose[..., :2] - p0[..., :2], axis=-1), 40.0,
                               atol=1e-9)
    with pytest.raises(ValueError, match=r"controls of shape \(200, 4, 3\), got \(200, 3\)"):
        World(cfg, seeds=0, mission=CallableMission(4, lambda t: np.zeros((len(t), 3))))

    wcfg = quiet(preset("paper_table1", duration=200.0, mission__kind="waypoints",
                        mission__waypoints=((30.0, 0.0), (30.0, 30.0)), mission__speed=1.0,
                        mission__turn_rate=0.5), initial__area=0.0)
    ww = World(wcfg, seeds=0)
    ww.reset()
    start = ww.pose[0, 0, :2].copy()
    closest = np.inf
    while not ww.done:
        b = ww.step_slot()
        closest = min(closest, np.linalg.norm(b.truth[0, :, 0, :2] - (start + [30, 30]),
                                              axis=1).min())
    assert closest < 2.5


# --------------------------------------------------------------------- prediction EKF
def test_prediction_only_covariance_is_the_step_by_step_ekf():
    """The window jump equals k EKF predictions P <- A P A^T + B Q B^T."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2, 30, 3, 3))
    q = (0.03, 0.01, 0.002)
    blk = OdometryBlock(u, 0.1, q)
    mean = rng.normal(size=(2, 3, 3))
    P = np.broadcast_to(np.diag([0.2, 0.3, 0.01]), (2, 3, 3, 3)).copy()
    m, C = mean.copy(), P.copy()
    for i in range(30):
        th = m[..., 2]
        c, s = np.cos(th), np.sin(th)
        dx = 0.1 * (c * u[:, i, :, 0] - s * u[:, i, :, 1])
        dy = 0.1 * (s * u[:, i, :, 0] + c * u[:, i, :, 1])
        A = np.broadcast_to(np.eye(3), C.shape).copy()
        A[..., 0, 2], A[..., 1, 2] = -dy, dx
        Bm = np.zeros(C.shape)
        Bm[..., 0, 0], Bm[..., 0, 1], Bm[..., 1, 0], Bm[..., 1, 1] = c, -s, s, c
        Bm[..., 2, 2] = 1.0
        Bm *= 0.1
        C = A @ C @ np.swapaxes(A, -1, -2) + Bm @ np.diag(q) @ np.swapaxes(Bm, -1, -2)
        m = m + np.stack([dx, dy, 0.1 * u[:, i, :, 2]], -1)
    m2, d = blk.advance_mean(mean, 0, 30)
    C2 = apply_phi(P, d) + blk.noise(mean[..., 2], 0, 30)
    np.testing.assert_allclose(m2, m, atol=1e-12)
    np.testing.assert_allclose(C2, C, atol=1e-12)


def test_prediction_only_error_grows_and_covariance_is_consistent():
    from coopnav_env import run_monte_carlo

    cfg = preset("paper_table1")
    res = run_monte_carlo(cfg, ["prediction"], runs=100, seed=0, progress=False)
    s = res.summary("prediction")
    # the paper's Table I prediction figure is 8.2 m; the chosen Q interpretation
    # was selected for it (README "Parameter interpretation")
    assert 6.5 < s["mean_error_m"] < 10.0
    # with the literal (small) Q the linearization is accurate and the matched
    # EKF is consistent: average pose NEES near its 3 degrees of freedom
    lit = run_monte_carlo(preset("paper_table1_literal"), ["prediction"], runs=100, seed=0,
                          progress=False)
    assert 2.5 < lit.nees["prediction"][:, 0].mean() < 3.7


def test_literal_q_reading_is_much_smaller():
    lit = preset("paper_table1_literal")
    assert lit.odometry.var_turn == pytest.approx(0.35 * DEG**2)
    assert preset("paper_table1").odometry.var_turn == pytest.approx((3.5 * DEG) ** 2)


def test_lazy_track_errors_equal_materialized_trajectory_errors():
    """The runner's fast eq. 7 path (complex segments) equals the explicit trajectory."""
    from coopnav_env.metrics import position_error
    from coopnav_env.runner import estimator_from_config
    from estimators import drive_block

    cfg = preset("paper_fig8", duration=120.0, gps__period=2.0)
    for name in ("prediction", "alg2", "cekf"):
        world = World(cfg, seeds=4, batch=3)
        est = estimator_from_config(name, cfg)
        est.reset(*world.reset())
        for _ in range(cfg.n_slots):
            b = world.step_slot()
            tr = drive_block(est, b.odometry(), b.events, lazy=True)
            fast = np.moveaxis(tr.position_error(b.truth_complex), 2, 1)
            slow = position_error(b.truth[:, 1:], tr.array)
            np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)
            assert len(tr.marks) >= 1  # the range posterior is recorded


def test_measured_controls_skip_a_missing_speed_scale_bit_for_bit():
    """No scale (None: the World without speed scale errors) equals a zero scale bit for bit;
    a scale changes the measured velocities only."""
    from coopnav_env.block import measured_controls

    rng = np.random.default_rng(0)
    u = rng.normal(size=(1, 20, 3, 3))
    noise = rng.normal(size=(2, 20, 3, 3)).astype(np.float32)
    sq, bias = np.full((3, 3), 0.1), rng.normal(0, 0.01, (2, 3))
    none = measured_controls(u, noise, sq, bias, 0.1)
    zero = measured_controls(u, noise, sq, bias, 0.1, np.zeros((2, 3)))
    for a, b in zip(none, zero):
        np.testing.assert_array_equal(a, b)
    scaled = measured_controls(u, noise, sq, bias, 0.1, np.full((2, 3), 0.05))[0]
    np.testing.assert_array_equal(scaled[..., 2], none[0][..., 2])
    assert not np.array_equal(scaled[..., :2], none[0][..., :2])
