"""The numba kernels behind the hot primitives: fused paths equal the separate ones.

* ``OdometryBlock.window`` (one pass) is bit-identical to ``advance_mean`` +
  ``noise`` + ``apply_phi`` (every vehicle and one vehicle per run, isotropic and
  anisotropic control noise), and the World's fused measurement/integration
  equals ``integrate``;
* ``apply_phi(P, d, S)`` equals ``apply_phi(P, d) + S`` bitwise and checks shapes;
* ``joint_propagate`` equals the dense ``Phi P Phi^T + blkdiag(S)``;
* ``joseph_update(diagnostics=False)`` updates exactly like the default and
  marks the skipped runs' diagnostics NaN;
* ``Track.position_error(sum_over_time=True)`` is the sum of the per-sample errors;
* message bytes: hand-computed int24 / angle / float16-ceil encodings.
"""

from __future__ import annotations

import numpy as np
import pytest

from coopnav_env import World, preset
from estimators.base import Track
from estimators.centralized_ekf import joint_propagate
from estimators.ekf import joseph_update
from estimators.messages import ANGLE_RES, MessageLayout
from estimators.models import OdometryBlock, apply_phi, integrate


def _block(rng, B=3, T=40, N=4, q=(0.02, 0.02, 0.003)):
    u = np.stack([rng.uniform(0.2, 1.5, (B, T, N)), rng.normal(0, 0.2, (B, T, N)),
                  rng.normal(0, 0.3, (B, T, N))], -1)
    return OdometryBlock(u, 0.1, q), u


def _spd(rng, shape):
    A = rng.normal(size=shape + (3, 3))
    return A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(3)


@pytest.mark.parametrize("q", [(0.02, 0.02, 0.003), (0.05, 0.01, 0.002)])
def test_window_equals_separate_primitives_bitwise(q):
    rng = np.random.default_rng(0)
    odo, _ = _block(rng, q=q)
    B, N = odo.B, odo.N
    mean = np.concatenate([rng.normal(0, 20, (B, N, 2)), rng.uniform(-3, 3, (B, N, 1))], -1)
    P1, P2 = _spd(rng, (B, N)), _spd(rng, (B, N))
    for j, k in ((0, 40), (7, 33), (20, 21), (5, 5)):
        m_k, d, S, (Q1, Q2) = odo.window(mean, j, k, q, (P1, P2))
        m_ref, d_ref = odo.advance_mean(mean, j, k)
        S_ref = odo.noise(mean[..., 2], j, k, q)
        np.testing.assert_array_equal(m_k, m_ref)
        np.testing.assert_array_equal(d, d_ref)
        np.testing.assert_array_equal(S, S_ref)
        np.testing.assert_array_equal(Q1, apply_phi(P1, d_ref) + S_ref)
        np.testing.assert_array_equal(Q2, apply_phi(P2, d_ref) + S_ref)
        # one vehicle per run
        s = rng.integers(0, N, B)
        b = np.arange(B)
        m1, d1, S1, (Q1v,) = odo.window(mean[b, s], j, k, q, (P1[b, s],), vehicle=s)
        np.testing.assert_array_equal(m1, m_ref[b, s])
        np.testing.assert_array_equal(S1, odo.noise(mean[b, s, 2], j, k, q, vehicle=s))
        np.testing.assert_array_equal(Q1v, Q1[b, s])


def test_apply_phi_with_noise_and_shape_checks():
    rng = np.random.default_rng(1)
    P, S = _spd(rng, (5, 2)), _spd(rng, (5, 2))
    d = rng.normal(size=(5, 2, 2))
    np.testing.assert_array_equal(apply_phi(P, d, S), apply_phi(P, d) + S)
    with pytest.raises(ValueError, match="d must have shape"):
        apply_phi(P, d[:, 0])
    with pytest.raises(ValueError, match="P must have shape"):
        apply_phi(np.zeros((5, 2, 2)), d)


def test_window_rejects_bad_windows_and_vehicles():
    odo, _ = _block(np.random.default_rng(2))
    mean = np.zeros((odo.B, odo.N, 3))
    with pytest.raises(ValueError, match="window must satisfy"):
        odo.window(mean, 10, 5)
    with pytest.raises(ValueError, match="vehicle indices must be in"):
        odo.window(mean[:, 0], 0, 5, vehicle=np.full(odo.B, odo.N))


def test_world_measurement_chain_equals_integrate():
    world = World(preset("paper_fig8", duration=20.0), seeds=3, batch=4)
    blk = world.step_slot()
    odo = blk.odometry()
    ref = integrate(np.zeros((4, odo.N, 3)), blk.u_meas, blk.dt)
    np.testing.assert_array_equal(odo.raw, ref)
    with pytest.raises(ValueError, match="raw must be"):
        OdometryBlock(blk.u_meas, blk.dt, raw=ref[:, :-1])


def test_joint_propagate_equals_dense_product():
    rng = np.random.default_rng(4)
    B, N = 3, 4
    A = rng.normal(size=(B, 3 * N, 3 * N))
    P = A @ np.swapaxes(A, -1, -2)
    d = rng.normal(size=(B, N, 2))
    S = _spd(rng, (B, N))
    move = rng.random((B, N)) < 0.6
    out = joint_propagate(P, d, S, move)
    for b in range(B):
        Phi = np.eye(3 * N)
        Sd = np.zeros((3 * N, 3 * N))
        for i in range(N):
            if move[b, i]:
                Phi[3 * i, 3 * i + 2] = -d[b, i, 1]
                Phi[3 * i + 1, 3 * i + 2] = d[b, i, 0]
                Sd[3 * i:3 * i + 3, 3 * i:3 * i + 3] = S[b, i]
        ref = Phi @ P[b] @ Phi.T + Sd
        np.testing.assert_allclose(out[b], 0.5 * (ref + ref.T), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(out[b], out[b].T)


@pytest.mark.parametrize("m", [1, 2, 3])
def test_joseph_without_diagnostics_updates_the_same(m):
    rng = np.random.default_rng(5 + m)
    B, n = 40, 3 * m
    x = rng.normal(size=(B, n))
    A = rng.normal(size=(B, n, n))
    P = A @ np.swapaxes(A, -1, -2) + np.eye(n)
    H = rng.normal(size=(B, m, n))
    y = rng.normal(size=(B, m))
    R = 0.3 * np.eye(m)
    mask = rng.random(B) < 0.5
    x1, P1, r1 = joseph_update(x, P, H, y, R, mask=mask, angle_rows=(0,))
    x2, P2, r2 = joseph_update(x, P, H, y, R, mask=mask, angle_rows=(0,), diagnostics=False)
    np.testing.assert_array_equal(x1, x2)
    np.testing.assert_array_equal(P1, P2)
    np.testing.assert_array_equal(r1.applied, r2.applied)
    np.testing.assert_array_equal(r1.nis[mask], r2.nis[mask])
    assert np.isnan(r2.nis[~mask]).all() and np.isfinite(r1.nis).all()
    np.testing.assert_array_equal(x1[~mask], x[~mask])
    # the innovation's angle row comes back wrapped
    assert np.all(np.abs(r1.innovation[:, 0]) <= np.pi)


def test_track_error_sums_equal_sample_errors():
    world = World(preset("paper_fig8", duration=20.0), seeds=5, batch=3)
    from coopnav_env.runner import estimator_from_config
    from estimators import drive_block

    est = estimator_from_config("alg2", world.cfg)
    est.reset(*world.belief0)
    blk = world.step_slot()
    tr = drive_block(est, blk.odometry(), blk.events, lazy=True)
    assert isinstance(tr, Track)
    per_sample = tr.position_error(blk.truth_complex)
    sums = tr.position_error(blk.truth_complex, sum_over_time=True)
    np.testing.assert_allclose(sums, per_sample.sum(axis=2), rtol=1e-13)
    # the first vehicles alone: the same numbers, bit for bit
    for V in (1, 2):
        np.testing.assert_array_equal(tr.position_error(blk.truth_complex[:, :V]),
                                      per_sample[:, :V])
        np.testing.assert_array_equal(tr.position_error(blk.truth_complex[:, :V], True),
                                      sums[:, :V])
    for bad in (blk.truth_complex[:, :, 1:], blk.truth_complex[:, :0]):
        with pytest.raises(ValueError, match="truth_c must have shape"):
            tr.position_error(bad)


def test_message_bytes_by_hand():
    lay = MessageLayout("t", (("id", "id"), ("time", "time"), ("x", "pos"), ("a", "angle"),
                              ("cov", "cov3")))
    cov = np.diag([0.3**2, 4.0, 0.1**2])[None].copy()
    cov[0, 0, 1] = cov[0, 1, 0] = 0.5 * 0.3 * 2.0  # correlation 0.5
    msg = {"id": np.array([3]), "time": np.array([12.34]), "x": np.array([-1.234]),
           "a": np.array([-np.pi / 2]), "cov": cov}
    enc = lay.encode(msg)[0]
    raw = [int(v) for v in enc]
    assert raw[0] == 3
    assert (raw[1] << 8 | raw[2]) == 123  # 12.3 s in 0.1 s units
    q = -123  # -1.23 m in cm, int24 two's complement, big-endian
    assert tuple(raw[3:6]) == ((q >> 16) & 0xFF, (q >> 8) & 0xFF, q & 0xFF)
    assert (raw[6] << 8 | raw[7]) == round((1.5 * np.pi) / ANGLE_RES)
    sd = enc[8:14].copy().view("<f2").astype(float)
    for got, want in zip(sd, (0.3, 2.0, 0.1)):  # float16 rounded up: never smaller
        h = np.float16(want)
        ceil = h if float(h) >= want else np.nextafter(h, np.float16(np.inf))
        assert got == float(ceil) and got >= want
    assert enc[14:17].view(np.int8).tolist() == [int(0.5 * 127), 0, 0]
