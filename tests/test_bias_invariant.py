"""The bias-augmented and invariant-EKF estimators: reductions to their parents, byte
counts, the simulator's speed scale error, and what the bias states buy when there are
biases."""

from __future__ import annotations

import numpy as np
import pytest
from estimator_helpers import random_range_geometry

from coopnav_env import preset
from coopnav_env.runner import run_monte_carlo
from coopnav_env.world import World
from estimators import estimator_class, family, make_estimator
from estimators.alg2_slam_ekf import ALG2_UPLINK
from estimators.base import POSE_COV_REPLY
from estimators.bias_augmented import ALG2_BIAS_REPLY, ALG2_BIAS_UPLINK, BiasAugmented
from estimators.ekf import range_measurement
from estimators.invariant_ekf import from_invariant, invariant_update, to_invariant
from estimators.messages import FIELD_BYTES, MessageLayout

NO_BIAS = {"bias_std": (0.0, 0.0), "bias_rw": (0.0, 0.0)}
SHORT = preset("paper_table1", duration=40.0)
#: two vehicles, exact messages, an instantaneous exchange: Alg2 is the centralized EKF
EXACT2 = preset("paper_table1", duration=40.0, n_auvs=2, acoustic__sound_speed=float("inf"),
                acoustic__guard_time=0.0, acoustic__quantize=False)


def _run(cfg, names, runs=4, seed=0, kwargs=None):
    return run_monte_carlo(cfg, names, runs=runs, seed=seed, progress=False,
                           estimator_kwargs=kwargs or {})


# ----------------------------------------------------------------------------- reductions
@pytest.mark.parametrize("parent", ["prediction", "alg2", "cekf"])
def test_bias_filters_without_bias_uncertainty_are_their_parents(parent):
    name = f"{parent}_bias"
    res = _run(SHORT, [parent, name], kwargs={name: NO_BIAS})
    np.testing.assert_allclose(res.err[name], res.err[parent], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.nees[name], res.nees[parent], rtol=1e-8)
    assert family(name) == parent and estimator_class(name).variant_of == parent


def test_two_vehicle_alg2_bias_is_the_centralized_bias_filter():
    # with uncertain (constant) biases: the window's bias Jacobian makes Alg2 exact again
    kw = {"bias_std": (0.05, 0.01), "bias_rw": (0.0, 0.0)}
    res = _run(EXACT2, ["alg2_bias", "cekf_bias", "alg2", "cekf"],
               kwargs={"alg2_bias": kw, "cekf_bias": kw})
    np.testing.assert_allclose(res.err["alg2_bias"], res.err["cekf_bias"], rtol=1e-9)
    # the bias states change the estimate (they are not a no-op)
    assert np.abs(res.err["alg2_bias"] - res.err["alg2"]).max() > 1e-3
    # bias random walks between SEKF steps are an approximation (module docstring): close
    rw = {"bias_std": (0.05, 0.01), "bias_rw": (1e-7, 1e-9)}
    res = _run(EXACT2, ["alg2_bias", "cekf_bias"], kwargs={"alg2_bias": rw, "cekf_bias": rw})
    np.testing.assert_allclose(res.err["alg2_bias"], res.err["cekf_bias"], rtol=1e-3)


@pytest.mark.parametrize("parent", ["alg2", "cekf"])
def test_invariant_filters_reduce_to_their_parents_at_small_noise(parent):
    small = preset("paper_table1_literal", duration=40.0, odometry__var_vx=1e-8,
                   odometry__var_vy=1e-8, odometry__var_turn=1e-10, acoustic__range_var=1e-4)
    name = f"{parent}_inv"
    res = _run(small, [parent, name])
    scale = res.err[parent].mean()
    # the invariant update differs by terms of the order of the correction squared
    assert np.abs(res.err[name] - res.err[parent]).max() < 1e-6 * scale
    # at the paper's noise they are different filters
    res = _run(SHORT, [parent, name])
    assert np.abs(res.err[name] - res.err[parent]).max() > 1e-4


@pytest.mark.parametrize("suffix", ["inv", "bias_inv", "inv_smw_sor"])
def test_two_vehicle_invariant_alg2_is_the_invariant_centralized_filter(suffix):
    a, c = f"alg2_{suffix}", f"cekf_{suffix}"
    kw = {"bias_std": (0.05, 0.01), "bias_rw": (0.0, 0.0)} if "bias" in suffix else {}
    res = _run(EXACT2, [a, c], kwargs={a: kw, c: kw})
    np.testing.assert_allclose(res.err[a], res.err[c], rtol=1e-9)


def test_invariant_filters_compose_with_the_window_predictor_and_the_range_updater():
    kw = dict(n_vehicles=3, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)
    e = make_estimator("alg2_inv_smw_sor", **kw)
    assert (e.window.name, e.ranges.name, e.fej) == ("second_moment", "second_order", False)
    assert family("alg2_inv_smw_sor") == "alg2" and family("cekf_inv_sor") == "cekf"
    # FEJ is what the invariant update replaces; the bias filters have no choice at all
    with pytest.raises(ValueError, match="alg2_inv has no fej choice"):
        make_estimator("alg2_inv", fej=True, **kw)
    with pytest.raises(ValueError, match="cekf_bias has no window choice"):
        make_estimator("cekf_bias", window="second_moment", **kw)


def test_invariant_range_jacobian_annihilates_the_team_motion():
    """In the invariant coordinates a rigid motion of the team is the same xi for every
    vehicle whatever the estimate: N = [I3; I3]; every range row, lever arms included,
    is orthogonal to it (the filter gains no information along it)."""
    rng = np.random.default_rng(3)
    B = 50
    pa, tha, la, pb, thb, lb = random_range_geometry(rng, B, 30, 1)
    _, Ha, Hb = range_measurement(pa, tha, la, pb, thb, lb)
    x = np.column_stack([pa, tha, pb, thb])
    H = np.concatenate([Ha, Hb], axis=1)[:, None, :]
    N = np.tile(np.eye(3), (2, 1))
    # the standard rows do see the team's rotation about the origin
    std_info = np.abs(np.einsum("bmn,nk->bmk", H, N)).max()
    assert std_info > 1e-2
    # invariant rows: H_xi = H T^-1 (what invariant_update uses), T^-1 = [[I, J p], [0, 1]]
    Hxi = H.copy()
    for o in (0, 3):
        Hxi[:, 0, o + 2] += -Hxi[:, 0, o] * x[:, o + 1] + Hxi[:, 0, o + 1] * x[:, o]
    assert np.abs(np.einsum("bmn,nk->bmk", Hxi, N)).max() < 1e-12
    # the coordinate change is a congruence: to_invariant and from_invariant invert
    A = rng.normal(size=(B, 6, 6))
    P = A @ A.transpose(0, 2, 1)
    np.testing.assert_allclose(from_invariant(x, to_invariant(x, P)), P, rtol=1e-10, atol=1e-10)


def test_invariant_update_leaves_unapplied_runs_bit_identical():
    rng = np.random.default_rng(0)
    B = 6
    x = rng.normal(0, 10, (B, 6))
    A = rng.normal(size=(B, 6, 6))
    P = A @ A.transpose(0, 2, 1) + np.eye(6)
    H = rng.normal(size=(B, 1, 6))
    y = rng.normal(size=(B, 1))
    mask = np.array([True, False, True, False, True, True])
    xn, Pn, res = invariant_update(x, P, H, y, np.array([[0.5]]), mask)
    assert np.array_equal(xn[~mask], x[~mask]) and np.array_equal(Pn[~mask], P[~mask])
    assert not np.array_equal(xn[mask], x[mask])
    w = np.linalg.eigvalsh(Pn)
    assert w.min() > 0 and np.allclose(Pn, Pn.transpose(0, 2, 1))


# ----------------------------------------------------------------------------- bytes
def test_bias_messages_fit_the_frame():
    assert ALG2_BIAS_UPLINK.size == ALG2_UPLINK.size + 2 * FIELD_BYTES["f16"] == 31
    assert ALG2_BIAS_REPLY.size == POSE_COV_REPLY.size + 2 * FIELD_BYTES["f16"] \
        + FIELD_BYTES["cov2"] == 27
    # the pose-bias cross-correlations (6 int8) do not fit: 33 > 32 (module docstring)
    assert ALG2_BIAS_REPLY.size + 6 == 33
    est = make_estimator("alg2_bias", n_vehicles=4, dt=0.1, q=(0.02, 0.02, 1e-4),
                         range_var=0.5)
    assert est.uplink.size <= est.frame_bytes and est.downlink.size <= est.frame_bytes
    with pytest.raises(ValueError, match="31 bytes, more than frame_bytes=30"):
        make_estimator("alg2_bias", n_vehicles=4, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5,
                       frame_bytes=30)
    # every exchange costs one uplink and one reply
    res = _run(SHORT, ["alg2_bias", "alg2"], runs=2)
    n_slots = SHORT.n_slots
    assert np.all(res.bytes_sent["alg2_bias"] == n_slots * (31 + 27))
    assert np.all(res.bytes_sent["alg2"] == n_slots * (27 + 18))


def test_cov2_field_roundtrip():
    lay = MessageLayout("t", (("c", "cov2"),))
    assert lay.size == 5
    P = np.array([[[4e-4, -1e-6], [-1e-6, 1e-5]], [[1e-2, 9e-3], [9e-3, 1e-2]]])
    got = lay.roundtrip({"c": P})["c"]
    sd, sd_got = np.sqrt(np.diagonal(P, axis1=1, axis2=2)), np.sqrt(
        np.diagonal(got, axis1=1, axis2=2))
    assert np.all(sd_got >= sd) and np.allclose(sd_got, sd, rtol=1e-3)  # rounded up
    rho, rho_got = P[:, 0, 1] / sd.prod(1), got[:, 0, 1] / sd_got.prod(1)
    assert np.all(np.abs(rho_got) <= np.abs(rho) + 1e-12) and np.allclose(rho_got, rho,
                                                                            atol=1 / 127)
    assert np.all(np.linalg.eigvalsh(got) > 0)
    with pytest.raises(ValueError, match="cov2"):
        lay.encode({"c": np.array([[[np.inf, 0.0], [0.0, 1.0]]])})


# ----------------------------------------------------------------------------- behaviour
def test_bias_arguments_are_checked():
    kw = dict(n_vehicles=3, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)
    with pytest.raises(ValueError, match=r"bias_std\[1\]"):
        make_estimator("cekf_bias", bias_std=(0.01, -1.0), **kw)
    with pytest.raises(ValueError, match=r"bias_rw must be 2 numbers or an array of shape"):
        make_estimator("alg2_bias", bias_rw=(0.0, 0.0, 0.0), **kw)
    est = make_estimator("prediction_bias", bias0=[[0.01, 0.0], [0.0, 0.001], [0, 0]], **kw)
    assert est.bias0.shape == (3, 2) and issubclass(type(est), BiasAugmented)


def test_simulator_speed_scale_is_off_by_default_and_scales_the_measured_speed():
    base = preset("paper_table1", duration=20.0)
    w0 = World(base, seeds=[1])
    b0 = w0.step_slot()
    w1 = World(base.with_(odometry__speed_scale=0.0), seeds=[1])
    np.testing.assert_array_equal(w1.step_slot().u_meas, b0.u_meas)
    quiet = base.with_(odometry__var_vx=0.0, odometry__var_vy=0.0, odometry__var_turn=0.0)
    scaled = World(quiet.with_(odometry__speed_scale=0.08), seeds=[1]).step_slot()
    ref = World(quiet, seeds=[1]).step_slot()
    np.testing.assert_allclose(scaled.u_meas[..., :2], 1.08 * ref.u_meas[..., :2])
    np.testing.assert_array_equal(scaled.u_meas[..., 2], ref.u_meas[..., 2])
    np.testing.assert_array_equal(scaled.truth, ref.truth)  # the vehicles move as before
    # a per-run, per-vehicle draw, after the gyro biases (which stay the same)
    cfg = quiet.with_(odometry__gyro_bias_std=0.01, odometry__speed_scale_std=0.05)
    w = World(cfg, seeds=[2, 3])
    g = World(quiet.with_(odometry__gyro_bias_std=0.01), seeds=[2, 3])
    np.testing.assert_array_equal(w.bias, g.bias)
    assert w.speed_scale.shape == (2, 4) and np.all(w.speed_scale != 0)
    with pytest.raises(ValueError, match=r"odometry.speed_scale must be in \[-0.5, 0.5\]"):
        base.with_(odometry__speed_scale=0.7)


def test_bias_states_pay_off_when_the_odometry_is_biased():
    """With simulated speed scale errors and gyro biases the bias filters beat their parents
    by far, and the centralized one is consistent (its CAUV NEES near 3)."""
    cfg = preset("paper_table1_literal", duration=200.0, odometry__speed_scale_std=0.05,
                 odometry__gyro_bias_std=0.003)
    kw = {"bias_std": (0.05, 0.003), "bias_rw": (0.0, 0.0)}
    names = ["alg2", "alg2_bias", "cekf", "cekf_bias"]
    res = _run(cfg, names, runs=24, kwargs={"alg2_bias": kw, "cekf_bias": kw})
    e = {n: res.err[n][:, 0].mean() for n in names}
    assert e["alg2_bias"] < 0.6 * e["alg2"] and e["cekf_bias"] < 0.6 * e["cekf"]
    assert 2.0 < res.nees["cekf_bias"][:, 0].mean() < 4.5 < res.nees["cekf"][:, 0].mean()


def test_bias_filters_are_batch_independent():
    names = ["alg2_bias", "cekf_bias", "alg2_bias_inv", "alg2_inv"]
    full = run_monte_carlo(SHORT, names, runs=3, seed=5, progress=False)
    alone = run_monte_carlo(SHORT, names, runs=1, seed=5, run_offset=2, progress=False)
    for n in names:
        np.testing.assert_array_equal(full.err[n][2:], alone.err[n])
