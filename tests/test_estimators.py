"""Hand-computed cases for every estimator (one or two ranges between two vehicles).

The scenarios are built by hand (odometry block + events), so the expected
numbers follow from the Kalman/CI formulas written out in the tests.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimators import available, drive_block, make_estimator
from estimators.alg2_slam_ekf import ALG2_UPLINK, FLAG_ABSOLUTE
from estimators.base import POSE_COV_REPLY, POSE_COV_UPLINK
from estimators.cona import CONA_REPLY, CONA_UPLINK, intersect_circles
from estimators.covariance_intersection import _trace_xy
from estimators.events import GpsEvent, RangeEvent, TxEvent
from estimators.models import OdometryBlock
from estimators.variants import ALIASES

DT = 0.1
R = 0.5


# ---------------------------------------------------------------------------- helpers
def make(name, N=2, q=(0.0, 0.0, 0.0), **kw):
    kw.setdefault("quantize", False)
    return make_estimator(name, n_vehicles=N, dt=DT, q=q, range_var=R, **kw)


def exchange(T, sender, z, *, tx_index=None, rx_lag=0.0, valid=True, B=1):
    """A TxEvent + RangeEvent pair: FAUV ``sender`` transmits at tx_index, processed at T."""
    tx_index = T if tx_index is None else tx_index
    snd = np.full(B, sender)
    return [TxEvent(index=tx_index, time=tx_index * DT, sender=snd, active=np.ones(B, bool)),
            RangeEvent(index=T, time=T * DT, receiver=0, sender=snd,
                       valid=np.full(B, valid), z=np.atleast_1d(np.asarray(z, float)),
                       r_var=R, rx_lag=np.full(B, rx_lag), tx_lag=(T - tx_index) * DT,
                       tx_index=tx_index)]


def still(B, N, T):
    return OdometryBlock(np.zeros((B, T, N, 3)), DT)


def prior_case():
    """CAUV at (0, 0), var 4; FAUV at (10, 0), var 1; a range of 9 m (h = 10)."""
    mean = np.array([[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]])
    cov = np.array([[np.diag([4.0, 4.0, 0.01]), np.diag([1.0, 1.0, 0.01])]])
    return mean, cov


def run_one(name, z=9.0, n_ranges=1, **kw):
    est = make(name, **kw)
    mean, cov = prior_case()
    est.reset(mean, cov)
    for _ in range(n_ranges):
        drive_block(est, still(1, 2, 10), exchange(10, 1, z))
    return est


# ---------------------------------------------------------------------------- registry
def test_registry_is_the_modules_estimators_dicts():
    import importlib
    import pkgutil

    import estimators

    found = {}
    for m in pkgutil.iter_modules(estimators.__path__):
        for name, cls in getattr(importlib.import_module(f"estimators.{m.name}"),
                                 "ESTIMATORS", {}).items():
            # a class under its own name, or a variant preset under its name or its alias
            assert name not in found and cls.name in (name, ALIASES.get(name))
            found[name] = cls
    assert {"prediction", "alg1", "alg2", "cekf", "ci", "cona"} <= set(found)
    # the package's files (estimators other tests register come after them)
    assert {n: estimators.REGISTRY.get(n) for n in estimators.REGISTRY.scanned} == found
    assert available()[:len(found)] == estimators.REGISTRY.scanned
    with pytest.raises(ValueError, match="estimator must be one of"):
        make_estimator("alg3", n_vehicles=2, dt=DT, q=(0, 0, 0), range_var=R)


# ---------------------------------------------------------------------------- one range
@pytest.mark.parametrize("name", ["alg1", "alg2", "cekf"])
def test_one_range_hand_computed(name):
    """H = [-1, 0, 0, 1, 0, 0], S = 4 + 1 + 0.5, innovation 9 - 10 = -1."""
    est = run_one(name)
    S = 4.0 + 1.0 + R
    mean, cov = est.beliefs()
    np.testing.assert_allclose(mean[0, 0], [4.0 / S, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(mean[0, 1], [10.0 - 1.0 / S, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(cov[0, 0], np.diag([4.0 - 16.0 / S, 4.0, 0.01]), atol=1e-12)
    np.testing.assert_allclose(cov[0, 1], np.diag([1.0 - 1.0 / S, 1.0, 0.01]), atol=1e-12)
    assert est.updates[0] == 1 and est.rejected[0] == 0


@pytest.mark.parametrize("name", ["alg2", "cekf"])
def test_one_range_keeps_the_cross_covariance(name):
    est = run_one(name)
    S = 4.0 + 1.0 + R
    P = est.P[0]
    assert P[0, 3] == pytest.approx(4.0 / S, abs=1e-12)  # -(P H^T)_c (P H^T)_f / S
    np.testing.assert_allclose(P, P.T, atol=0)


def test_two_identical_ranges_alg2_cekf_exact_alg1_overconfident():
    """Along a line the range is linear: two ranges == one with R/2 for a joint filter.

    Alg1 drops the cross-covariance and reuses the evidence: its variance is
    smaller than the exact one (hand-computed 0.5969 vs 0.9524).
    """
    S2 = 4.0 + 1.0 + R / 2
    exact_mean = 4.0 / S2
    exact_var = 4.0 - 16.0 / S2
    for name in ("alg2", "cekf"):
        est = run_one(name, n_ranges=2)
        assert est.mean[0, 0, 0] == pytest.approx(exact_mean, abs=1e-12)
        assert est.cov[0, 0, 0, 0] == pytest.approx(exact_var, abs=1e-12)
    a1 = run_one("alg1", n_ranges=2)
    S = 4.0 + 1.0 + R
    v1, vf = 4.0 - 16.0 / S, 1.0 - 1.0 / S
    x1 = 4.0 / S
    S_2 = v1 + vf + R
    y2 = 9.0 - (10.0 - 1.0 / S - x1)
    assert a1.mean[0, 0, 0] == pytest.approx(x1 - v1 * y2 / S_2, abs=1e-12)
    assert a1.cov[0, 0, 0, 0] == pytest.approx(v1 - v1 * v1 / S_2, abs=1e-12)
    assert a1.cov[0, 0, 0, 0] < exact_var - 0.3


@pytest.mark.parametrize("split", [True, False])
def test_ci_one_range_hand_computed(split):
    est = run_one("ci", split=split)
    # CAUV: prior var 4 (x), Ha = (-1, 0, 0), FAUV projected var sb = 1
    ws = np.linspace(1e-4, 1.0, 200001)
    f = _trace_xy(ws, 8.0, 16.0, 4.0, 1.0, R, split)
    w = ws[np.argmin(f)]
    assert est.omega_cauv[0] == pytest.approx(w, abs=1e-3)
    w = est.omega_cauv[0]
    one_m = max(1 - w, 1e-12)
    r_eff = 1.0 / one_m + R if split else (1.0 + R) / one_m
    S = 4.0 / w + r_eff
    assert est.mean[0, 0, 0] == pytest.approx((4.0 / w) / S, abs=1e-9)
    assert est.cov[0, 0, 0, 0] == pytest.approx(4.0 / w - (4.0 / w) ** 2 / S, abs=1e-9)
    assert est.cov[0, 0, 1, 1] == pytest.approx(4.0 / w, abs=1e-9)  # CI inflates, H has no y
    # FAUV: prior var 1, Hb = (1, 0, 0), CAUV projected var 4
    f = _trace_xy(ws, 2.0, 1.0, 1.0, 4.0, R, split)
    wb = est.omega_fauv[0]
    assert wb == pytest.approx(ws[np.argmin(f)], abs=1e-3)
    one_m = max(1 - wb, 1e-12)
    r_eff = 4.0 / one_m + R if split else (4.0 + R) / one_m
    S = 1.0 / wb + r_eff
    assert est.mean[0, 1, 0] == pytest.approx(10.0 - (1.0 / wb) / S, abs=1e-9)


def test_ci_is_never_more_confident_than_the_joint_filter():
    """Repeated ranges: the CI covariances stay above the exact (CEKF) ones (PSD difference)."""
    ci = make("ci")
    ce = make("cekf")
    mean, cov = prior_case()
    for e in (ci, ce):
        e.reset(mean, cov)
    for z in (9.0, 9.3, 8.8, 9.1, 9.0):
        for e in (ci, ce):
            drive_block(e, still(1, 2, 10), exchange(10, 1, z))
        for v in (0, 1):
            w = np.linalg.eigvalsh(ci.cov[0, v] - ce.cov[0, v])
            assert w.min() > -1e-9


def test_ci_ignores_a_range_that_adds_no_trace_reduction():
    """A very uncertain FAUV and a good CAUV: omega = 1, the CAUV keeps its prior."""
    est = make("ci")
    mean, cov = prior_case()
    cov = cov.copy()
    cov[0, 0] = np.diag([0.1, 0.1, 0.01])
    cov[0, 1] = np.diag([400.0, 400.0, 0.01])
    est.reset(mean, cov)
    drive_block(est, still(1, 2, 10), exchange(10, 1, 9.0))
    assert est.omega_cauv[0] == pytest.approx(1.0)
    np.testing.assert_allclose(est.mean[0, 0], mean[0, 0], atol=1e-6)


# ---------------------------------------------------------------------------- timing
def moving_case(B=1):
    """CAUV along +x at 1 m/s, FAUV along +y at 0.5 m/s; exact beliefs, no noise."""
    T = 50
    u = np.zeros((B, T, 2, 3))
    u[:, :, 0, 0] = 1.0
    u[:, :, 1, 0] = 0.5  # body x, heading pi/2 -> world +y
    mean = np.zeros((B, 2, 3))
    mean[:, 1] = [20.0, 5.0, np.pi / 2]
    cov = np.broadcast_to(np.diag([4.0, 4.0, 0.001]), (B, 2, 3, 3)).copy()
    return OdometryBlock(u, DT), mean, cov, T


@pytest.mark.parametrize("name", ["alg1", "alg2", "cekf", "ci", "cona", "cona_modified"])
def test_exact_range_with_delay_gives_zero_innovation(name):
    """The ranged points are the FAUV at transmission and the CAUV at reception.

    tx at sub-step 40 (FAUV at (20, 7)), reception 0.3 s before processing
    (CAUV at (4.7, 0)): with the exact range every filter sees zero innovation
    and leaves the beliefs as dead reckoning made them.
    """
    odo, mean, cov, T = moving_case()
    z = np.hypot(20.0 - 4.7, 7.0 - 0.0)
    est = make(name)
    est.reset(mean, cov)
    ref = make("prediction")
    ref.reset(mean, cov)
    drive_block(est, odo, exchange(T, 1, z, tx_index=40, rx_lag=0.3))
    drive_block(ref, odo, [])
    np.testing.assert_allclose(est.mean, ref.mean, atol=1e-9)
    np.testing.assert_allclose(est.mean[0, 0], [5.0, 0.0, 0.0], atol=1e-9)


def test_alg1_delay_update_hand_computed():
    """Range 1 m too long: the CAUV moves along u = (q_a - q_b)/|.| with the lever arm."""
    odo, mean, cov, T = moving_case()
    qa = np.array([4.7, 0.0])
    qb = np.array([20.0, 7.0])
    z = np.linalg.norm(qa - qb) + 1.0
    est = make("alg1")
    est.reset(mean, cov)
    drive_block(est, odo, exchange(T, 1, z, tx_index=40, rx_lag=0.3))
    u = (qa - qb) / np.linalg.norm(qa - qb)
    lever = np.array([0.3, 0.0])
    Ha = np.array([u[0], u[1], u[0] * lever[1] - u[1] * lever[0]])
    Hb = np.array([-u[0], -u[1], 0.0])

    def phi(d):  # the window Jacobian [[I, J d], [0, 1]] (eq. 2 over the window, q = 0)
        return np.array([[1.0, 0.0, -d[1]], [0.0, 1.0, d[0]], [0.0, 0.0, 1.0]])

    P0 = np.diag([4.0, 4.0, 0.001])
    Pa = phi([5.0, 0.0]) @ P0 @ phi([5.0, 0.0]).T  # CAUV at processing (moved 5 m)
    Pf = phi([0.0, 2.0]) @ P0 @ phi([0.0, 2.0]).T  # FAUV at transmission (moved 2 m)
    S = Ha @ Pa @ Ha + Hb @ Pf @ Hb + R
    np.testing.assert_allclose(est.mean[0, 0], [5.0, 0.0, 0.0] + Pa @ Ha * 1.0 / S, atol=1e-9)
    # the FAUV's correction at tx, carried to now by its own odometry: 0.5 m ahead
    f_tx = np.array([20.0, 7.0, np.pi / 2]) + Pf @ Hb / S
    th = f_tx[2]
    np.testing.assert_allclose(est.mean[0, 1],
                               f_tx + [0.5 * np.cos(th), 0.5 * np.sin(th), 0.0], atol=1e-9)
    assert est.cov[0, 0][0, 0] < Pa[0, 0]


# ---------------------------------------------------------------------------- loss, gating
@pytest.mark.parametrize("name", available())
def test_lost_packet_changes_nothing(name):
    from estimators import estimator_class
    from estimators.bias_augmented import BiasAugmented

    # standing still with q = 0 keeps the covariance, unless the odometry biases are uncertain
    # (a gyro bias then integrates into the heading): the bias filters with none
    no_bias = {"bias_std": (0.0, 0.0), "bias_rw": (0.0, 0.0)} \
        if issubclass(estimator_class(name), BiasAugmented) else {}
    est = make(name, **no_bias)
    mean, cov = prior_case()
    est.reset(mean, cov)
    drive_block(est, still(1, 2, 10), exchange(10, 1, 9.0, valid=False))
    np.testing.assert_array_equal(est.mean, mean)
    np.testing.assert_allclose(est.cov, cov)
    assert est.updates[0] == 0


@pytest.mark.parametrize("name", available())
def test_gate_rejects_an_injected_outlier(name):
    mean, cov = prior_case()
    gated = make(name, gate_prob=0.99)
    open_ = make(name)
    for e in (gated, open_):
        e.reset(mean, cov)
        drive_block(e, still(1, 2, 10), exchange(10, 1, 10.0 + 40.0))  # 40 m multipath
    if open_.updates[0] == 0:  # no update from one range (prediction only, CONA): no gate
        assert gated.rejected[0] == 0 and gated.updates[0] == 0
        np.testing.assert_array_equal(gated.mean, open_.mean)
        return
    assert gated.rejected[0] == 1 and gated.updates[0] == 0
    np.testing.assert_array_equal(gated.mean, mean)
    assert open_.rejected[0] == 0 and abs(open_.mean[0, 0, 0]) > 1.0
    # a normal range passes the gate
    drive_block(gated, still(1, 2, 10), exchange(10, 1, 9.0))
    assert gated.rejected[0] == 1 and gated.updates[0] == 1


# ---------------------------------------------------------------------------- Alg2 specifics
def test_alg2_message_carries_rekf_covariance_and_jacobian_parameters():
    rng = np.random.default_rng(0)
    T, q = 30, (0.02, 0.02, 0.003)
    u = np.stack([rng.uniform(0.5, 1.0, (1, T, 2)), rng.normal(0, 0.1, (1, T, 2)),
                  rng.normal(0, 0.2, (1, T, 2))], -1)
    odo = OdometryBlock(u, DT, q)
    mean, cov = prior_case()
    est = make("alg2", q=q)
    est.reset(mean, cov)
    est.begin_block(odo)
    est.advance(T)
    tx = TxEvent(index=T, time=T * DT, sender=np.array([1]), active=np.array([True]))
    msg = est.make_message(tx)
    _, d = odo.advance_mean(mean, 0, T)
    np.testing.assert_allclose(msg["jac"][0], d[0, 1], atol=1e-12)
    np.testing.assert_allclose(msg["cov"][0], odo.noise(mean[..., 2], 0, T, q)[0, 1],
                               atol=1e-12)
    assert msg["flags"][0] == 0
    # a GPS fix makes the message absolute, with the full local covariance
    gps = GpsEvent(index=T, time=T * DT, mask=np.array([[False, True]]),
                   z=est.mean.copy(), R=np.diag([1.0, 1.0, 0.001]))
    est.on_gps(gps)
    msg = est.make_message(tx)
    assert msg["flags"][0] == FLAG_ABSOLUTE
    np.testing.assert_allclose(msg["cov"][0], est.cov[0, 1])


def test_alg2_absolute_message_replaces_the_sekf_entry():
    """A surfaced FAUV (GPS fix) reaches the CAUV through the next range with it."""
    mean, cov = prior_case()
    mean = mean.copy()
    mean[0, 1, :2] = [12.0, 3.0]  # the FAUV believes it is 3.6 m off; truth is (10, 0)
    est = make("alg2", N=2)
    est.reset(mean, cov)
    fix = GpsEvent(index=5, time=0.5, mask=np.array([[False, True]]),
                   z=np.array([[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]]),
                   R=np.diag([0.01, 0.01, 1e-4]))
    drive_block(est, still(1, 2, 10), [fix] + exchange(10, 1, 10.0))
    assert not est.absolute[0, 1]
    assert np.linalg.norm(est.x[0, 3:5] - [10.0, 0.0]) < 0.1
    assert np.linalg.norm(est.mean[0, 1, :2] - [10.0, 0.0]) < 0.1


def test_alg2_fix_after_transmission_keeps_the_fix_and_the_flag():
    mean, cov = prior_case()
    est = make("alg2")
    est.reset(mean, cov)
    ev = exchange(10, 1, 9.0, tx_index=6)
    fix = GpsEvent(index=8, time=0.8, mask=np.array([[False, True]]),
                   z=np.array([[[0.0, 0.0, 0.0], [10.5, 0.0, 0.0]]]),
                   R=np.diag([0.01, 0.01, 1e-4]))
    drive_block(est, still(1, 2, 10), [ev[0], fix, ev[1]])
    assert est.absolute[0, 1]  # the fix has not reached the CAUV yet
    assert abs(est.mean[0, 1, 0] - 10.5) < 0.05  # the FAUV kept its GPS-based state
    assert est.updates[0] == 1  # the CAUV still used the range


def test_alg2_cauv_gps_fix_updates_the_sekf():
    mean, cov = prior_case()
    est = make("alg2")
    est.reset(mean, cov)
    fix = GpsEvent(index=5, time=0.5, mask=np.array([[True, False]]),
                   z=np.array([[[1.0, -1.0, 0.0], [0.0, 0.0, 0.0]]]),
                   R=np.diag([0.01, 0.01, 1e-4]))
    drive_block(est, still(1, 2, 10), [fix])
    np.testing.assert_allclose(est.x[0, :3], est.mean[0, 0])
    np.testing.assert_allclose(est.P[0, :3, :3], est.cov[0, 0])
    assert np.linalg.norm(est.mean[0, 0, :2] - [1.0, -1.0]) < 0.01


# ---------------------------------------------------------------------------- CONA
def test_intersect_circles_exact():
    rng = np.random.default_rng(3)
    B = 50
    p = rng.normal(0, 30, (B, 2))
    c1 = rng.normal(0, 30, (B, 2))
    c2 = rng.normal(0, 30, (B, 2))
    r1 = np.linalg.norm(p - c1, axis=1)
    r2 = np.linalg.norm(p - c2, axis=1)
    # the mirror of p across the line of centres is the other intersection
    u = (c2 - c1) / np.linalg.norm(c2 - c1, axis=1)[:, None]
    w = p - c1
    mirror = c1 + 2 * np.sum(w * u, 1)[:, None] * u - w
    near = p + 0.1 * (p - mirror)  # nearer p than its mirror
    out, met, fixed = intersect_circles(c1, r1, c2, r2, near)
    assert met.all() and fixed.all()
    np.testing.assert_allclose(out, p, atol=1e-9)
    out2, _, _ = intersect_circles(c1, r1, c2, r2, mirror + 0.1 * (mirror - p))
    np.testing.assert_allclose(out2, mirror, atol=1e-9)


def test_intersect_circles_that_do_not_meet():
    c1 = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [3.0, 4.0]])
    c2 = np.array([[10.0, 0.0], [1.0, 0.0], [0.0, 1.0], [3.0, 4.0]])
    r1 = np.array([1.0, 10.0, 2.0, 5.0])
    r2 = np.array([2.0, 2.0, 10.0, 6.0])
    near = np.zeros((4, 2)) + [0.3, 0.2]
    p, met, fixed = intersect_circles(c1, r1, c2, r2, near)
    assert not met.any()
    # separate: nearest points (1, 0) and (8, 0); circle 2 inside 1: (10, 0) and (3, 0);
    # circle 1 inside 2: (0, -2) and (0, -9)
    np.testing.assert_allclose(p[:3], [[4.5, 0.0], [6.5, 0.0], [0.0, -5.5]], atol=1e-12)
    assert fixed[:3].all() and not fixed[3]  # concentric: no fix
    np.testing.assert_allclose(p[3], near[3])


def cona_scene(name, offset=(2.0, -1.5), fauv_offset=(0.0, 0.0)):
    """CAUV along +x from (0, 0); FAUVs 1, 2 still at (30, 20) and (-10, 25); exact data."""
    est = make(name, N=3)
    truth0 = np.array([[[0.0, 0.0, 0.0], [30.0, 20.0, 0.0], [-10.0, 25.0, 0.0]]])
    mean = truth0.copy()
    mean[0, 0, :2] += offset
    mean[0, 1, :2] += fauv_offset
    cov = np.broadcast_to(np.diag([4.0, 4.0, 0.001]), (1, 3, 3, 3)).copy()
    est.reset(mean, cov)
    return est, truth0


def cona_block(est, k0, sender, fauv_pos):
    T = 50
    u = np.zeros((1, T, 3, 3))
    u[:, :, 0, 0] = 1.0
    cauv_at_T = np.array([(k0 + T) * DT, 0.0])
    z = np.linalg.norm(cauv_at_T - fauv_pos)
    drive_block(est, OdometryBlock(u, DT), exchange(T, sender, z))
    return cauv_at_T


def test_cona_first_range_no_fix_then_exact_fix():
    est, truth0 = cona_scene("cona")
    before = est.mean[0, 0, :2].copy()
    cona_block(est, 0, 1, truth0[0, 1, :2])
    np.testing.assert_allclose(est.mean[0, 0, :2], before + [5.0, 0.0], atol=1e-12)
    assert est.fixes[0] == 0
    p = cona_block(est, 50, 2, truth0[0, 2, :2])
    assert est.fixes[0] == 1
    np.testing.assert_allclose(est.mean[0, 0, :2], p, atol=1e-9)  # the 2.5 m offset is gone
    P = est.cov[0, 0]
    np.testing.assert_allclose(P[:2, 2], 0.0)
    assert np.all(np.linalg.eigvalsh(P) > 0) and np.trace(P[:2, :2]) < 8.0


def test_cona_modified_corrects_the_fauv_onto_its_circle():
    """FAUV 1 believes it is 1.4 m off; at its second range it is moved onto the circle."""
    est, truth0 = cona_scene("cona_modified", offset=(0.0, 0.0), fauv_offset=(1.0, 1.0))
    plain, _ = cona_scene("cona", offset=(0.0, 0.0), fauv_offset=(1.0, 1.0))
    for k0, s in ((0, 1), (50, 2), (100, 1)):
        for e in (est, plain):
            p = cona_block(e, k0, s, truth0[0, s, :2])
    z = np.linalg.norm(p - truth0[0, 1, :2])
    # the FAUV (still, instantaneous exchange) lies on the range circle around the CAUV fix
    assert np.linalg.norm(est.mean[0, 1, :2] - est.mean[0, 0, :2]) == pytest.approx(z, abs=1e-9)
    assert np.linalg.norm(est.mean[0, 1, :2] - [31.0, 21.0]) > 0.1  # it was moved
    np.testing.assert_allclose(plain.mean[0, 1, :2], [31.0, 21.0])  # plain CONA: never
    assert est.bytes_sent[0] == plain.bytes_sent[0] + CONA_REPLY.size


def test_cona_modified_is_exact_with_exact_data():
    est, truth0 = cona_scene("cona_modified", offset=(0.0, 0.0))
    for k0, s in ((0, 1), (50, 2), (100, 1), (150, 2), (200, 1)):
        p = cona_block(est, k0, s, truth0[0, s, :2])
    np.testing.assert_allclose(est.mean[0, 0, :2], p, atol=1e-9)
    np.testing.assert_allclose(est.mean[0, 1:, :2], truth0[0, 1:, :2], atol=1e-9)


# ---------------------------------------------------------------------------- messages
def test_message_layouts_fit_the_frame_and_show_their_byte_map():
    expected = {POSE_COV_UPLINK: 20, POSE_COV_REPLY: 18, ALG2_UPLINK: 27, CONA_UPLINK: 9,
                CONA_REPLY: 7}
    for layout, size in expected.items():
        text = layout.describe()
        print(text)
        assert layout.size == size <= 32
        assert text.startswith(f"{layout.name}: {size} bytes")
        assert len(text.splitlines()) == len(layout.fields) + 1
    for name in available():
        est = make(name)
        for layout in (est.uplink, est.downlink):
            assert layout is None or layout.size <= 32


@pytest.mark.parametrize("name", ["alg1", "alg2", "ci", "cona"])
def test_oversize_messages_error_or_drop(name):
    with pytest.raises(ValueError, match="frame_bytes"):
        make(name, frame_bytes=8)
    est = make(name, frame_bytes=8, oversize="drop")
    assert est.drop_messages
    mean, cov = prior_case()
    est.reset(mean, cov)
    drive_block(est, still(1, 2, 10), exchange(10, 1, 9.0))
    np.testing.assert_array_equal(est.mean, mean)


def test_quantized_alg2_message_roundtrip_within_resolution():
    rng = np.random.default_rng(5)
    B = 64
    msg = {"id": np.ones(B, int), "time": np.full(B, 12.3), "x": rng.normal(0, 500, B),
           "y": rng.normal(0, 500, B), "theta": rng.uniform(-np.pi, np.pi, B),
           "cov": np.broadcast_to(np.diag([2.0, 3.0, 0.01]), (B, 3, 3)),
           "jac": rng.normal(0, 30, (B, 2)), "flags": np.zeros(B, int)}
    out = ALG2_UPLINK.roundtrip(msg, quantize=True)
    assert ALG2_UPLINK.encode(msg).shape == (B, 27)
    np.testing.assert_allclose(out["jac"], msg["jac"], atol=0.005 + 1e-9)
    np.testing.assert_allclose(out["x"], msg["x"], atol=0.005 + 1e-9)
    dth = (out["theta"] - msg["theta"] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(dth).max() <= np.pi / 65536 + 1e-12
    assert np.all(np.diagonal(out["cov"], axis1=1, axis2=2) >= [2.0, 3.0, 0.01])


def test_cekf_reports_the_bandwidth_it_would_need():
    est = make("cekf", N=4)
    assert est.bytes_per_second == pytest.approx(180.0)
    mean = np.zeros((1, 4, 3))
    cov = np.broadcast_to(np.eye(3), (1, 4, 3, 3)).copy()
    est.reset(mean, cov)
    drive_block(est, still(1, 4, 50), [])
    assert est.bytes_sent[0] == 50 * 3 * 6  # 5 s at 180 bytes/s


def test_the_old_estimator_import_paths_lead_to_the_new_homes():
    """Scripts, docs and saved configs name these paths: each is the object of its one home
    (a re-export, not a copy)."""
    import importlib

    homes = {
        "estimators.models": {"OdometryBlock": "odometry", "as_q": "odometry",
                              "ALL_VEHICLES": "odometry", "wrap": "motion", "wrap1": "motion",
                              "rot": "motion", "integrate": "motion", "apply_phi": "motion",
                              "integrate_vehicle": "motion", "first_outside": "motion",
                              "f64": "motion", "as_batch": "motion"},
        "estimators.bias_augmented": {"BiasAugmented": "bias_filter",
                                      "PredictionBias": "bias_filter",
                                      "DEFAULT_BIAS_STD": "bias_filter",
                                      "DEFAULT_BIAS_RW": "bias_filter",
                                      "CentralizedBias": "bias_centralized",
                                      "Alg2Bias": "bias_alg2", "ALG2_BIAS_UPLINK": "bias_alg2",
                                      "ALG2_BIAS_REPLY": "bias_alg2"},
        "estimators.base": {"Track": "track"},
        "estimators.alg1_augmented_ekf": {"message_pose": "base"},
    }
    for old, names in homes.items():
        mod = importlib.import_module(old)
        assert set(names) <= set(mod.__all__), old
        for name, home in names.items():
            assert getattr(mod, name) is getattr(importlib.import_module(f"estimators.{home}"),
                                                 name), (old, name)
