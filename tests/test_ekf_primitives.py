"""EKF building blocks against filterpy (the oracle) and finite differences.

* prediction: the closed-form window (``OdometryBlock.advance_mean`` /
  ``noise`` / ``apply_phi``, and ``Estimator.advance``) equals filterpy's
  ``ExtendedKalmanFilter`` stepped k times with A_k, B_k Q B_k^T (eq. 2);
* update: ``joseph_update`` equals filterpy's (Joseph-form) ``update`` on
  random problems;
* the range model's Jacobians (with lever arms) equal finite differences;
* gating, chi-square thresholds, NEES, and the joint-covariance window used by
  the CEKF and Alg2.
"""

from __future__ import annotations

import numpy as np
import pytest

filterpy = pytest.importorskip("filterpy")
from estimator_helpers import random_range_geometry  # noqa: E402
from filterpy.kalman import ExtendedKalmanFilter  # noqa: E402

from estimators.centralized_ekf import joint_propagate  # noqa: E402
from estimators.ekf import chi2_threshold, joseph_update, nees, range_measurement  # noqa: E402
from estimators.models import OdometryBlock, apply_phi, rot  # noqa: E402
from estimators.prediction import PredictionOnly  # noqa: E402


def random_spd(rng, B, n, scale=1.0):
    A = rng.normal(size=(B, n, n))
    return scale * (A @ np.swapaxes(A, -1, -2)) + 0.1 * np.eye(n)


class UnicycleEKF(ExtendedKalmanFilter):
    """filterpy EKF whose predict_x is the unicycle step (eq. 8)."""

    def __init__(self, dt):
        super().__init__(dim_x=3, dim_z=1)
        self.dt = dt

    def predict_x(self, u=0):
        th = self.x[2, 0]
        c, s = np.cos(th), np.sin(th)
        self.x = self.x + self.dt * np.array([[c * u[0] - s * u[1]], [s * u[0] + c * u[1]],
                                              [u[2]]])


def filterpy_predict(x0, P0, u, dt, q):
    """Step filterpy's EKF over controls u (T, 3) with F = A_k, Q = B_k Q B_k^T."""
    f = UnicycleEKF(dt)
    f.x = x0.reshape(3, 1).copy()
    f.P = P0.copy()
    Q = np.diag(q)
    for uk in u:
        th = f.x[2, 0]
        c, s = np.cos(th), np.sin(th)
        dx = dt * (c * uk[0] - s * uk[1])
        dy = dt * (s * uk[0] + c * uk[1])
        f.F = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
        Bk = dt * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        f.Q = Bk @ Q @ Bk.T
        f.predict(uk)
    return f.x[:, 0], f.P


@pytest.mark.parametrize("q", [(0.02, 0.02, 0.003), (0.05, 0.01, 0.002)])
def test_window_prediction_equals_filterpy_stepping(q):
    rng = np.random.default_rng(1)
    B, T, N, dt = 3, 60, 2, 0.1
    u = np.stack([rng.uniform(0.2, 1.5, (B, T, N)), rng.normal(0, 0.2, (B, T, N)),
                  rng.normal(0, 0.3, (B, T, N))], -1)
    odo = OdometryBlock(u, dt, q)
    mean = np.concatenate([rng.normal(0, 20, (B, N, 2)), rng.uniform(-3, 3, (B, N, 1))], -1)
    cov = random_spd(rng, B * N, 3, 0.5).reshape(B, N, 3, 3)
    for j, k in ((0, T), (7, 33), (20, 21)):
        m_k, d = odo.advance_mean(mean, j, k)
        P_k = apply_phi(cov, d) + odo.noise(mean[..., 2], j, k, q)
        for b in range(B):
            for n in range(N):
                x_ref, P_ref = filterpy_predict(mean[b, n], cov[b, n], u[b, j:k, n], dt, q)
                np.testing.assert_allclose(m_k[b, n], x_ref, rtol=0, atol=1e-9)
                np.testing.assert_allclose(P_k[b, n], P_ref, rtol=0, atol=1e-9)


def test_estimator_advance_equals_filterpy_stepping():
    rng = np.random.default_rng(2)
    B, T, N, dt, q = 2, 40, 3, 0.1, (0.02, 0.03, 0.004)
    u = np.stack([rng.uniform(0.2, 1.5, (B, T, N)), rng.normal(0, 0.2, (B, T, N)),
                  rng.normal(0, 0.3, (B, T, N))], -1)
    odo = OdometryBlock(u, dt, q)
    mean = np.concatenate([rng.normal(0, 20, (B, N, 2)), rng.uniform(-3, 3, (B, N, 1))], -1)
    cov = random_spd(rng, B * N, 3, 0.5).reshape(B, N, 3, 3)
    est = PredictionOnly(N, dt, q, 0.5)
    est.reset(mean, cov)
    est.begin_block(odo)
    est.advance(13)
    est.advance(T)
    for b in range(B):
        for n in range(N):
            x_ref, P_ref = filterpy_predict(mean[b, n], cov[b, n], u[b, :, n], dt, q)
            np.testing.assert_allclose(est.mean[b, n], x_ref, atol=1e-9)
            np.testing.assert_allclose(est.cov[b, n], P_ref, atol=1e-9)


@pytest.mark.parametrize("n,m", [(3, 1), (6, 1), (9, 2), (12, 3)])
def test_joseph_update_equals_filterpy(n, m):
    rng = np.random.default_rng(10 + n + m)
    B = 5
    x = rng.normal(size=(B, n))
    P = random_spd(rng, B, n)
    H = rng.normal(size=(B, m, n))
    R = random_spd(rng, B, m, 0.3)
    z = rng.normal(size=(B, m))
    y = z - np.einsum("bij,bj->bi", H, x)
    x_new, P_new, res = joseph_update(x, P, H, y, R)
    assert res.applied.all()
    for b in range(B):
        f = ExtendedKalmanFilter(dim_x=n, dim_z=m)
        f.x = x[b].reshape(n, 1).copy()
        f.P = P[b].copy()
        Hb = H[b]
        f.update(z[b].reshape(m, 1), HJacobian=lambda _x, Hb=Hb: Hb,
                 Hx=lambda xx, Hb=Hb: Hb @ xx, R=R[b])
        np.testing.assert_allclose(x_new[b], f.x[:, 0], atol=1e-9)
        np.testing.assert_allclose(P_new[b], f.P, atol=1e-9)
        np.testing.assert_allclose(res.S[b], f.S, atol=1e-9)


def test_joseph_update_range_model_equals_filterpy():
    """A nonlinear range update of a 6-state [CAUV, FAUV] problem, EKF vs filterpy."""
    rng = np.random.default_rng(3)
    B = 6
    x = np.concatenate([rng.normal(0, 30, (B, 2)), rng.uniform(-3, 3, (B, 1)),
                        rng.normal(0, 30, (B, 2)), rng.uniform(-3, 3, (B, 1))], 1)
    P = random_spd(rng, B, 6, 2.0)
    z = rng.uniform(10, 60, B)
    h, Ha, Hb = range_measurement(x[:, :2], x[:, 2], None, x[:, 3:5], x[:, 5], None)
    H = np.concatenate([Ha, Hb], 1)[:, None, :]
    x_new, P_new, _ = joseph_update(x, P, H, (z - h)[:, None], np.array([[0.5]]))

    def hx(s):
        return np.array([[np.hypot(s[0, 0] - s[3, 0], s[1, 0] - s[4, 0])]])

    def hj(s):
        d = np.array([s[0, 0] - s[3, 0], s[1, 0] - s[4, 0]])
        u = d / np.linalg.norm(d)
        return np.array([[u[0], u[1], 0.0, -u[0], -u[1], 0.0]])

    for b in range(B):
        f = ExtendedKalmanFilter(dim_x=6, dim_z=1)
        f.x = x[b].reshape(6, 1).copy()
        f.P = P[b].copy()
        f.update(np.array([[z[b]]]), HJacobian=hj, Hx=hx, R=np.array([[0.5]]))
        np.testing.assert_allclose(x_new[b], f.x[:, 0], atol=1e-9)
        np.testing.assert_allclose(P_new[b], f.P, atol=1e-9)


def test_masked_update_leaves_other_runs_untouched():
    rng = np.random.default_rng(4)
    B, n = 4, 3
    x = rng.normal(size=(B, n))
    P = random_spd(rng, B, n)
    H = rng.normal(size=(B, 1, n))
    y = rng.normal(size=(B, 1))
    mask = np.array([True, False, True, False])
    x_new, P_new, res = joseph_update(x, P, H, y, np.array([[0.5]]), mask=mask)
    np.testing.assert_array_equal(x_new[~mask], x[~mask])
    np.testing.assert_array_equal(P_new[~mask], P[~mask])
    assert np.all(np.abs(x_new[mask] - x[mask]) > 0)
    np.testing.assert_array_equal(res.applied, mask)


def _range_with_body_levers(pa, tha, ba, pb, thb, bb):
    """h with lever arms that rotate with the headings: l = R(theta) b_body."""
    la = (rot(tha) @ ba[..., None])[..., 0]
    lb = (rot(thb) @ bb[..., None])[..., 0]
    return range_measurement(pa, tha, la, pb, thb, lb)


def test_range_jacobian_with_lever_arms_matches_finite_differences():
    rng = np.random.default_rng(5)
    B = 8
    pa, tha, ba, pb, thb, bb = random_range_geometry(rng, B, 20, 2)
    h, Ha, Hb = _range_with_body_levers(pa, tha, ba, pb, thb, bb)
    q = (pa - (rot(tha) @ ba[..., None])[..., 0]) - (pb - (rot(thb) @ bb[..., None])[..., 0])
    np.testing.assert_allclose(h, np.linalg.norm(q, axis=1), atol=1e-12)
    eps = 1e-6
    for i in range(3):
        for which, J in (("a", Ha), ("b", Hb)):
            sa = [pa.copy(), tha.copy()]
            sb = [pb.copy(), thb.copy()]
            tgt = sa if which == "a" else sb
            if i < 2:
                tgt[0][:, i] += eps
            else:
                tgt[1] += eps
            hp = _range_with_body_levers(sa[0], sa[1], ba, sb[0], sb[1], bb)[0]
            sa = [pa.copy(), tha.copy()]
            sb = [pb.copy(), thb.copy()]
            tgt = sa if which == "a" else sb
            if i < 2:
                tgt[0][:, i] -= eps
            else:
                tgt[1] -= eps
            hm = _range_with_body_levers(sa[0], sa[1], ba, sb[0], sb[1], bb)[0]
            np.testing.assert_allclose(J[:, i], (hp - hm) / (2 * eps), atol=1e-6)


def test_gate_rejects_outlier_and_counts():
    x = np.zeros((2, 3))
    P = np.broadcast_to(np.eye(3), (2, 3, 3)).copy()
    H = np.zeros((2, 1, 3))
    H[:, 0, 0] = 1.0
    y = np.array([[0.5], [50.0]])  # the second is an outlier (NIS = 50^2 / 1.5)
    gate = chi2_threshold(1, 0.99)
    x_new, P_new, res = joseph_update(x, P, H, y, np.array([[0.5]]), gate=gate)
    np.testing.assert_array_equal(res.applied, [True, False])
    np.testing.assert_array_equal(x_new[1], x[1])
    np.testing.assert_allclose(res.nis, y[:, 0] ** 2 / 1.5)
    assert x_new[0, 0] == pytest.approx(0.5 / 1.5)


def test_chi2_threshold_matches_scipy():
    from scipy.stats import chi2

    for dof in (1, 2, 3, 6):
        assert chi2_threshold(dof, 0.99) == pytest.approx(chi2.ppf(0.99, dof), rel=1e-12)
    assert chi2_threshold(1, 0.95) == pytest.approx(chi2.ppf(0.95, 1), rel=1e-12)


def test_nees_known_values():
    P = np.diag([4.0, 1.0, 0.25])
    e = np.array([2.0, 1.0, 0.5])
    assert nees(e, P, eps=0.0) == pytest.approx(3.0)
    rng = np.random.default_rng(6)
    Ps = random_spd(rng, 20000, 3)
    L = np.linalg.cholesky(Ps)
    errs = (L @ rng.normal(size=(20000, 3, 1)))[..., 0]
    assert nees(errs, Ps).mean() == pytest.approx(3.0, abs=0.1)


def test_joint_propagate_equals_explicit_block_matrices():
    rng = np.random.default_rng(7)
    B, N = 3, 4
    P = random_spd(rng, B, 3 * N)
    d = rng.normal(0, 5, (B, N, 2))
    S = random_spd(rng, B * N, 3, 0.1).reshape(B, N, 3, 3)
    move = rng.uniform(size=(B, N)) < 0.5
    for mv in (None, move):
        Phi = np.broadcast_to(np.eye(3 * N), (B, 3 * N, 3 * N)).copy()
        Q = np.zeros((B, 3 * N, 3 * N))
        for b in range(B):
            for n in range(N):
                if mv is not None and not mv[b, n]:
                    continue
                Phi[b, 3 * n, 3 * n + 2] = -d[b, n, 1]
                Phi[b, 3 * n + 1, 3 * n + 2] = d[b, n, 0]
                Q[b, 3 * n:3 * n + 3, 3 * n:3 * n + 3] = S[b, n]
        ref = Phi @ P @ np.swapaxes(Phi, -1, -2) + Q
        np.testing.assert_allclose(joint_propagate(P, d, S, mv), ref, atol=1e-9)
