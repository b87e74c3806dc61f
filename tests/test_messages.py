"""Message payloads: byte layouts, quantization, frame limits, byte accounting."""

from __future__ import annotations

import numpy as np
import pytest

from coopnav_env import World, preset
from coopnav_env.runner import estimator_from_config
from estimators import drive_block
from estimators.base import POSE_COV_REPLY, POSE_COV_UPLINK, Estimator
from estimators.messages import ANGLE_RES, POS_RES, MessageLayout


def random_cov(rng, B):
    A = rng.normal(size=(B, 3, 3)) * np.array([3.0, 2.0, 0.1])[:, None]
    return A @ np.swapaxes(A, -1, -2) + 1e-4 * np.eye(3)


def test_pose_cov_layout_fits_the_frame_and_roundtrips():
    assert POSE_COV_UPLINK.size == 20 and POSE_COV_REPLY.size == 18
    assert "bytes  0- 0  id" in POSE_COV_UPLINK.describe()
    rng = np.random.default_rng(0)
    B = 500
    msg = {"id": rng.integers(1, 4, B), "time": rng.uniform(0, 6000, B),
           "x": rng.uniform(-5e4, 5e4, B), "y": rng.uniform(-5e4, 5e4, B),
           "theta": rng.uniform(-np.pi, np.pi, B), "cov": random_cov(rng, B)}
    raw = POSE_COV_UPLINK.encode(msg)
    assert raw.dtype == np.uint8 and raw.shape == (B, 20)
    out = POSE_COV_UPLINK.decode(raw)
    np.testing.assert_array_equal(out["id"], msg["id"])
    assert np.max(np.abs(out["x"] - msg["x"])) <= POS_RES / 2 + 1e-9
    assert np.max(np.abs(out["y"] - msg["y"])) <= POS_RES / 2 + 1e-9
    dth = (out["theta"] - msg["theta"] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(dth)) <= ANGLE_RES / 2 + 1e-12
    assert np.max(np.abs(out["time"] - msg["time"])) <= 0.05 + 1e-9
    # decoded covariance: PSD, never smaller on the diagonal, close in correlation
    P, Q = msg["cov"], out["cov"]
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    d_in, d_out = np.diagonal(P, 0, 1, 2), np.diagonal(Q, 0, 1, 2)
    assert np.all(d_out >= d_in)
    np.testing.assert_allclose(d_out, d_in, rtol=2e-3, atol=1e-6)
    corr = lambda M: M / np.sqrt(np.diagonal(M, 0, 1, 2)[:, :, None]
                                 * np.diagonal(M, 0, 1, 2)[:, None, :])
    assert np.max(np.abs(corr(Q) - np.clip(corr(P), -0.99, 0.99))) < 0.02


def test_nearly_singular_correlations_are_loaded_to_a_positive_definite_covariance():
    """Rounded correlations near +-0.99 can leave det(C) <= 9e-6 (even an indefinite C):
    those runs get a diagonal load up to a smallest eigenvalue of 1e-6, the others none."""
    from estimators.messages import ANGLE_QVAR, POS_QVAR

    codes = [(a, b, c) for a in range(118, 126) for b in range(118, 126)
             for c in range(100, 126)]
    r = np.array(codes) / 127.0
    det = 1 - (r ** 2).sum(1) + 2 * r.prod(1)
    rows = np.concatenate([np.flatnonzero(det <= 9e-6)[:6], np.flatnonzero(det > 1e-3)[:3]])
    B = len(rows)
    sd = np.array([2.0, 3.0, 0.1])
    corr = np.ones((B, 3, 3))
    for q, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        corr[:, i, j] = corr[:, j, i] = (np.array(codes)[rows, q] + 0.5) / 127.0  # -> code
    lay = MessageLayout("t", (("cov", "cov3"),))
    out = lay.roundtrip({"cov": corr * sd[:, None] * sd[None, :]})["cov"]
    C = np.ones((B, 3, 3))
    for q, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        C[:, i, j] = C[:, j, i] = np.array(codes)[rows, q] / 127.0
    low = np.linalg.eigvalsh(C)[:, 0]
    assert (low[:6] < 1e-6).any() and (low[6:] > 1e-6).all()  # some really need loading
    load = np.where(np.arange(B) < 6, np.maximum(0.0, 1e-6 - low), 0.0)
    up = [np.float16(v) if np.float16(v) >= v else np.nextafter(np.float16(v), np.float16(9))
          for v in sd]
    sds = np.array([float(h) for h in up])  # the smallest float16 >= each deviation
    want = (C + load[:, None, None] * np.eye(3)) * sds[:, None] * sds[None, :] \
        + np.diag([POS_QVAR, POS_QVAR, ANGLE_QVAR])
    np.testing.assert_allclose(out, want, rtol=1e-12, atol=1e-15)
    C_out = out - np.diag([POS_QVAR, POS_QVAR, ANGLE_QVAR])
    C_out = C_out / sds[:, None] / sds[None, :]
    assert np.linalg.eigvalsh(C_out)[:, 0].min() > 1e-6 * (1 - 1e-6)


def test_quantize_off_passes_values_exactly():
    rng = np.random.default_rng(1)
    msg = {"x": rng.normal(size=4), "cov": random_cov(rng, 4)}
    lay = MessageLayout("t", (("x", "pos"), ("cov", "cov3")))
    out = lay.roundtrip(msg, quantize=False)
    np.testing.assert_array_equal(out["x"], msg["x"])
    np.testing.assert_array_equal(out["cov"], msg["cov"])


def test_bad_layouts_and_values():
    with pytest.raises(ValueError, match="kind must be one of"):
        MessageLayout("t", (("x", "int128"),))
    lay = MessageLayout("t", (("x", "pos"),))
    with pytest.raises(ValueError, match=r"field 'x' must be finite and within \+-83886"):
        lay.encode({"x": np.array([1e6])})
    with pytest.raises(ValueError, match="missing field 'x'"):
        lay.encode({})
    with pytest.raises(ValueError, match=r"expected bytes of shape \(B, 3\)"):
        lay.decode(np.zeros((2, 4), np.uint8))


class _Echo(Estimator):
    """Sends pose+cov, records what arrives (for accounting tests)."""

    name = "echo"
    uplink = POSE_COV_UPLINK

    def _reset_extra(self):
        self.received = []

    def on_range(self, ev):
        self.received.append((ev.valid.copy(), ev.message))


class _Fat(_Echo):
    name = "fat"
    uplink = MessageLayout("fat", tuple((f"f{i}", "f32") for i in range(10)))  # 40 bytes

    def make_message(self, tx):
        return {f"f{i}": np.zeros(self.B) for i in range(10)}


def _drive(est, cfg, batch=4, seed=0):
    world = World(cfg, seeds=seed, batch=batch)
    est.reset(*world.reset())
    att = 0
    while not world.done:
        b = world.step_slot()
        att += b.ranges.attempted.sum()
        drive_block(est, b.odometry(), b.events)
    return att


def test_bytes_are_counted_per_message():
    cfg = preset("paper_table1", duration=60.0, acoustic__packet_loss=0.3)
    est = _Echo(4, cfg.dt, cfg.odometry.q, cfg.acoustic.range_var)
    att = _drive(est, cfg)
    assert att == 4 * 12
    assert est.bytes_sent.sum() == 20 * att  # every attempt transmits, lost or not
    assert len(est.received) == 12
    valid, msg = est.received[0]
    assert set(msg) == {"id", "time", "x", "y", "theta", "cov"}
    assert np.all(msg["id"] == 1)


def test_oversize_is_an_error_or_dropped_by_configuration():
    cfg = preset("paper_table1", duration=20.0)
    with pytest.raises(ValueError, match=r"message 'fat' is 40 bytes, more than frame_bytes=32"):
        _Fat(4, cfg.dt, cfg.odometry.q, 0.5)
    est = _Fat(4, cfg.dt, cfg.odometry.q, 0.5, oversize="drop")
    assert est.drop_messages
    _drive(est, cfg)
    assert est.received == []  # nothing usable arrived
    big = _Fat(4, cfg.dt, cfg.odometry.q, 0.5, frame_bytes=64)
    _drive(big, cfg)
    assert len(big.received) == 4


def test_estimator_from_config_uses_the_scenario_frame_and_gating():
    cfg = preset("paper_table1", acoustic__outlier_prob=0.1, acoustic__outlier_max=20.0)
    est = estimator_from_config("prediction", cfg)
    assert est.gate is not None and est.frame_bytes == 32
    assert estimator_from_config("prediction", preset("paper_table1")).gate is None
