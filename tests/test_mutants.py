"""Tests that pin down algebra a plausible slip would change (each kills a known mutant).

* Alg2 with three vehicles: the CCFAUV's window is rotated into the SEKF frame
  by alpha = SEKF heading - the anchor heading last sent to it; a FAUV corrected
  through the correlations (while another one was ranged) has alpha != 0.
* GPS noise: ``GpsEvent.R`` is diag(std^2) of the configured stds, and the fixes
  scatter with that variance.
* Observation bounds: features that saturate (time since the last fix) stay
  inside ``observation_space`` at every step.
* Message quantization: a decoded covariance is inflated by the rounding variance.
* Joseph form: ill-conditioned updates stay positive semi-definite.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav_env import World, preset
from coopnav_env.env import parallel_env
from coopnav_env.runner import estimator_from_config
from estimators import drive_block
from estimators.events import RangeEvent


def _rot(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _T(a):
    T = np.eye(3)
    T[:2, :2] = _rot(a)
    return T


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def alg2_third_slot():
    """Three vehicles, exact messages, instantaneous exchange; slot 1 ranges FAUV 1,
    slot 2 FAUV 2 (FAUV 1's SEKF entry moves through the correlations), slot 3 FAUV 1
    again: the inputs and outputs of Alg2's SEKF prediction in slot 3."""
    cfg = preset("paper_table1", n_auvs=3, duration=30.0, mission__kind="circles",
                 acoustic__sound_speed=math.inf, acoustic__guard_time=0.0,
                 acoustic__quantize=False, initial__belief_pos_std=3.0,
                 initial__belief_heading_std=0.3)
    world = World(cfg, seeds=[5, 6])
    est = estimator_from_config("alg2", cfg)
    est.reset(*world.reset())
    calls = []
    orig = est.update_range

    def spy(ev, valid):  # the range event's prediction (steps i-iii), from the same state
        s, msg = ev.sender, ev.message
        before = {k: np.array(getattr(est, k), copy=True)
                  for k in ("x", "P", "anchor", "rekf_d", "rekf_P", "table", "mean")}
        out = est._sekf_predict(s, msg)
        calls.append((np.array(s), None if msg is None else {k: np.array(v) for k, v in
                                                            msg.items()}, before, out))
        return orig(ev, valid)

    est.update_range = spy
    senders = []
    for _ in range(3):
        block = world.step_slot()
        rng = next(e for e in block.events if isinstance(e, RangeEvent))
        assert rng.valid.all()
        senders.append(rng.sender.copy())
        drive_block(est, block.odometry(), block.events)
    assert [s.tolist() for s in senders] == [[1, 1], [2, 2], [1, 1]]
    assert len(calls) == 3
    return calls[2]


def test_alg2_three_vehicles_hand_computed_rotated_window(alg2_third_slot):
    s, msg, st, (x_out, P_out, _) = alg2_third_slot  # (and the first-estimates step)
    B = x_out.shape[0]
    for b in range(B):
        v = int(s[b])
        o = 3 * v
        x, P = st["x"][b], st["P"][b]
        # i) the CAUV's REKF window, rotated by its own alpha
        a0 = x[2] - st["anchor"][b, 0, 2]
        d0 = _rot(a0) @ st["rekf_d"][b, 0]
        Q0 = _T(a0) @ st["rekf_P"][b, 0] @ _T(a0).T
        # ii) FAUV v: the message's window rotated by SEKF heading - last sent anchor
        a = x[o + 2] - st["table"][b, v, 2]
        assert abs(a) > 1e-3  # FAUV 1 was moved by slot 2's update of FAUV 2
        dv = _rot(a) @ msg["jac"][b]
        Qv = _T(a) @ msg["cov"][b] @ _T(a).T
        want_x = x.copy()
        want_x[:2] += d0
        want_x[2] = x[2] + (st["mean"][b, 0, 2] - st["anchor"][b, 0, 2])
        want_x[o:o + 2] += dv
        want_x[o + 2] = x[o + 2] + _wrap(msg["theta"][b] - st["table"][b, v, 2])
        Phi = np.eye(x.size)
        Qs = np.zeros_like(P)
        for u, d, Q in ((0, d0, Q0), (v, dv, Qv)):
            Phi[3 * u, 3 * u + 2] = -d[1]
            Phi[3 * u + 1, 3 * u + 2] = d[0]
            Qs[3 * u:3 * u + 3, 3 * u:3 * u + 3] = Q
        want_P = Phi @ P @ Phi.T + Qs
        np.testing.assert_allclose(x_out[b], want_x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(P_out[b], want_P, rtol=1e-10, atol=1e-12)
        # the other FAUV is held still: its entry and its cross terms are only carried
        w = 3 - v
        np.testing.assert_array_equal(x_out[b, 3 * w:3 * w + 3], x[3 * w:3 * w + 3])
        # the rotation matters: without it (or with -alpha) the result is measurably off
        assert np.abs(_rot(-a) @ msg["jac"][b] - dv).max() > 1e-4
        assert np.abs(msg["cov"][b] - Qv).max() > 1e-9 * np.abs(Qv).max()


def test_gps_event_noise_is_the_configured_variance():
    """R = diag(pos_std^2, pos_std^2, heading_std^2) with pos_std != 1 (so that std,
    std^2 and std^4 differ), and the fixes scatter about the truth with that variance."""
    std, hstd = 2.5, 0.05
    cfg = preset("paper_fig7", duration=100.0, gps__pos_std=std, gps__heading_std=hstd)
    world = World(cfg, seeds=list(range(40)))
    world.reset()
    errs = []
    while not world.done:
        block = world.step_slot()
        for ev in block.events:
            if type(ev).__name__ == "GpsEvent":
                np.testing.assert_allclose(ev.R, np.diag([std**2, std**2, hstd**2]),
                                           rtol=1e-12)
                truth = block.truth[:, ev.index]
                e = (ev.z - truth)[ev.mask]
                e[:, 2] = _wrap(e[:, 2])
                errs.append(e)
    e = np.concatenate(errs)
    assert len(e) > 3000
    var = e.var(axis=0)
    # sample variances within 10 % (n > 3000: the standard error is ~2.6 %)
    np.testing.assert_allclose(var, [std**2, std**2, hstd**2], rtol=0.1)
    assert np.abs(e.mean(axis=0)[:2]).max() < 0.2


def test_observations_stay_in_their_space_when_features_saturate():
    """A 1,200 s episode without any fix: the time since the last fix passes its bound,
    and every observation must still be inside its Box at every step."""
    env = parallel_env(estimator="alg2", mission_time=1200.0)
    obs, _ = env.reset(seed=0)
    spaces = {a: env.observation_space(a) for a in env.agents}
    hit_top = {a: np.zeros(spaces[a].shape, bool) for a in env.agents}
    steps = 0
    while env.agents:
        for a, o in obs.items():
            assert spaces[a].contains(o), (a, steps, o[o > spaces[a].high])
            hit_top[a] |= o >= spaces[a].high
        acts = {a: 0 for a in env.agents}
        acts["cauv"] = 1 + steps % 3
        obs, _, _, _, _ = env.step(acts)
        steps += 1
    assert steps == 240
    assert any(h.any() for h in hit_top.values())  # some feature reached its upper bound


def test_decoded_covariance_is_at_least_the_quantization_variance():
    """A zero (or tiny) covariance decodes to at least the rounding variance of the
    fields that carry it (position at 1 cm: (0.01)^2 / 12 per axis)."""
    from estimators.base import POSE_COV_UPLINK

    B = 4
    msg = {"id": np.ones(B, np.int64), "time": np.zeros(B), "x": np.linspace(0, 3, B),
           "y": np.zeros(B), "theta": np.zeros(B),
           "cov": np.stack([np.zeros((3, 3)), 1e-12 * np.eye(3), 1e-8 * np.eye(3),
                            np.diag([1e-6, 1e-6, 1e-12])])}
    out = POSE_COV_UPLINK.roundtrip(msg, True)
    cov = out["cov"]
    pos_var = 0.01**2 / 12
    ang_var = (2 * math.pi / 65536) ** 2 / 12
    for b in range(B):
        w = np.linalg.eigvalsh(cov[b])
        assert w.min() > 0
        assert cov[b, 0, 0] >= pos_var and cov[b, 1, 1] >= pos_var
        assert cov[b, 2, 2] >= ang_var
        assert np.all(np.diag(cov[b]) >= np.diag(msg["cov"][b]))


def _exactly_psd(M) -> bool:
    """Whether a float64 symmetric 3 x 3 matrix is PSD, in exact rational arithmetic
    (every principal minor >= 0): no eigensolver round-off in the verdict."""
    from fractions import Fraction

    (a, b, c), (d, e, f), (g, h, i) = [[Fraction(float(v)) for v in row] for row in M]
    return min(a, e, i, a * e - b * d, a * i - c * g, e * i - f * h,
               a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)) >= 0


def test_joseph_form_keeps_ill_conditioned_updates_psd():
    """2,000 range-like updates with R = 1e-6 on priors whose variances span 1e-3 .. 3e9:
    every Joseph posterior is exactly PSD; the plain (I - K H) P form on the same updates
    is not (12 of 2,000 here), so a kernel that drops the Joseph form fails."""
    from estimators.ekf import joseph_update

    rng = np.random.default_rng(0)
    B = 2000
    Q, _ = np.linalg.qr(rng.normal(size=(B, 3, 3)))
    scales = 10.0 ** rng.uniform(-3, 9.5, size=(B, 3))
    P = np.einsum("bij,bj,bkj->bik", Q, scales, Q)
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    H = rng.normal(size=(B, 1, 3))
    y = rng.normal(size=(B, 1))
    R = np.full((B, 1, 1), 1e-6)
    assert all(_exactly_psd(m) for m in P)
    _, Pj, res = joseph_update(np.zeros((B, 3)), P, H, y, R)
    assert res.applied.all()
    assert sum(not _exactly_psd(m) for m in Pj) == 0
    # the plain form on the same updates, as the mutant computes it
    S = np.einsum("bmi,bij,bnj->bmn", H, P, H) + R
    K = np.einsum("bij,bmj->bim", P, H) / S[:, 0, 0][:, None, None]
    Pp = P - np.einsum("bim,bmj->bij", K, np.einsum("bmi,bij->bmj", H, P))
    Pp = 0.5 * (Pp + np.swapaxes(Pp, 1, 2))
    assert sum(not _exactly_psd(m) for m in Pp) > 0  # the test tells the two forms apart


@pytest.mark.parametrize("name", ["alg1", "alg2", "ci"])
def test_reply_delivers_every_decoded_field(name):
    """The CAUV's reply reaches the sender through its byte encoding: x and y on the 1 cm
    grid (each decoded into its own field), the heading re-attached near the sender's own
    unwrapped heading (no 2 pi jump), the covariance inflated by the rounding."""
    cfg = preset("paper_table1", acoustic__quantize=True)
    world = World(cfg, seeds=[0, 1])
    est = estimator_from_config(name, cfg)
    est.reset(*world.reset())
    block = world.step_slot()
    tx, rng = block.events
    drive_block(est, block.odometry(), [tx])  # the transmission only: est._tx is set
    B = est.B
    mean_tx = np.array([[3.14159, 12.3456789, 7.0], [-2.71828, -0.0049, -9.5]])
    cov_tx = np.stack([np.diag([0.3, 0.2, 0.01])] * B)
    rep = est.reply_to_sender(rng, mean_tx, cov_tx, np.ones(B, bool))
    got = rep["mean_tx"]
    assert rep["ok"].all()
    for i in (0, 1):  # each position field quantized on its own, at 1 cm
        assert np.all(np.abs(got[:, i] - mean_tx[:, i]) <= 0.005 + 1e-12)
        np.testing.assert_allclose(got[:, i] * 100, np.round(got[:, i] * 100), atol=1e-6)
    assert np.all(np.abs(got[:, 2] - mean_tx[:, 2]) < 1e-4)  # same branch of the angle
    assert np.all(rep["cov_tx"][:, 0, 0] >= cov_tx[:, 0, 0])
    np.testing.assert_allclose(rep["cov_tx"], cov_tx, rtol=0.01, atol=1e-4)


def test_position_std_feature_is_the_root_of_the_position_variances():
    """infos' position_std_m and the first observation feature of every vehicle are
    sqrt(P_xx + P_yy) of its own belief (scaled by POS_SCALE in the observation)."""
    from coopnav_env.observation import POS_SCALE

    cfg = preset("default", initial__belief_pos_std=2.0, initial__belief_heading_std=0.1)
    env = parallel_env(estimator="alg2", mission_time=60.0, scenario=cfg)
    obs, infos = env.reset(seed=3)
    # at reset (a diagonal covariance): sqrt(2) * 2 m, the CAUV's table of FAUV stds too
    for a in env.possible_agents:
        np.testing.assert_allclose(obs[a][0], math.sqrt(8.0) / POS_SCALE, rtol=1e-6)
    np.testing.assert_allclose(env._core.table_std, math.sqrt(8.0), rtol=1e-12)
    for step in range(6):
        obs, _, _, _, infos = env.step({a: (1 + step % 3 if a == "cauv" else 0)
                                        for a in env.agents})
        _, cov = env._core.est.beliefs()
        for v, a in enumerate(env.possible_agents):
            want = math.sqrt(cov[0, v, 0, 0] + cov[0, v, 1, 1])
            assert abs(cov[0, v, 0, 1]) > 1e-6 or step == 0  # the cross term is no stand-in
            np.testing.assert_allclose(infos[a]["position_std_m"], want, rtol=1e-12)
            np.testing.assert_allclose(obs[a][0], want / POS_SCALE, rtol=1e-6)


def test_hold_slots_default_is_one_slot_at_the_surface():
    """A surfacing command is held for the ascent (and GPS acquisition) plus ``dwell``
    slots (default 1)."""
    import dataclasses

    from agents.base import spec_of

    spec = spec_of(dict(estimator="prediction"))  # 10 s up, 5 s slots
    assert spec.event_hold() == 3  # 2 slots rising, 1 at the surface
    assert spec.event_hold(2) == 4
    assert dataclasses.replace(spec, surface_time=0.0).event_hold() == 1
    # the ascent's round-off is not a slot
    assert dataclasses.replace(spec, surface_time=10.0 + 1e-12).event_hold() == 3
    assert dataclasses.replace(spec, acquisition_time=30.0).event_hold() == 9
    assert spec.event_cost() == 3 * 5.0 + 10.0
