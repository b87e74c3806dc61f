"""FEJ and second-moment variants: they reduce to their parents, and FEJ keeps the
team's global translation and rotation unobservable (no information gained along them)."""

from __future__ import annotations

import numpy as np
import pytest

from coopnav_env import preset
from coopnav_env.runner import estimator_from_config
from coopnav_env.world import World
from estimators import available, drive_block, make_estimator
from estimators.models import OdometryBlock, apply_phi
from estimators.second_order import second_order_window

NEW = ("prediction_som", "alg2_fej", "alg2_fej_som", "alg2_fej_so", "cekf_fej", "cekf_fej_som",
       "cekf_fej_so")
INSTANT = dict(acoustic__sound_speed=float("inf"), acoustic__guard_time=0.0,
               acoustic__quantize=False, gps__schedule="none")


def _run(cfg, names, runs=6, seed=2, setup=None, **kw):
    world = World(cfg, seeds=seed, batch=runs)
    mean0, cov0 = world.reset()
    ests = {}
    for n in names:
        e = estimator_from_config(n, cfg, **kw.get(n, {}))
        if setup is not None:
            setup(e)
        e.reset(mean0, cov0)
        ests[n] = e
    trk = {n: [] for n in names}
    while not world.done:
        block = world.step_slot()
        odo = block.odometry()
        for n, e in ests.items():
            trk[n].append(drive_block(e, odo, block.events))
    return ests, {n: np.concatenate(t, axis=1) for n, t in trk.items()}


def test_registered():
    have = available()
    for n in NEW:
        assert n in have


# ----------------------------------------------------------------------- the window itself
def _block(seed=1, B=3, T=40, N=2, q=(0.02, 0.01, 1e-3)):
    rng = np.random.default_rng(seed)
    u = np.zeros((B, T, N, 3))
    u[..., 0] = 1.0
    u[..., 1] = 0.2
    u[..., 2] = rng.normal(0.0, 0.3, (B, T, N))
    return OdometryBlock(u, 0.1, q), rng


def test_second_order_window_tends_to_the_first_order_one():
    odo, rng = _block(q=(1e-6, 5e-7, 1e-8))
    mean = rng.normal(size=(odo.B, odo.N, 3))
    P = np.zeros((odo.B, odo.N, 3, 3))
    P[...] = np.diag([0.5, 0.4, 1e-9])
    out, d, S, traj = second_order_window(odo, mean, P[..., 2, 2], 5, 37)
    lm, ld, lS, (lP,) = odo.window(mean, 5, 37, covs=(P,))
    assert np.abs(out - lm).max() < 1e-7
    assert np.abs(d - ld).max() < 1e-7
    assert np.abs(S - lS).max() < 1e-8 * np.abs(lS).max()
    np.testing.assert_allclose(traj[:, -1], out, rtol=0, atol=0)
    np.testing.assert_allclose(traj, odo.mean_traj(mean, 5, 37), atol=1e-7)


def test_second_order_window_matches_monte_carlo_moments():
    """Large heading noise: the closed forms equal sampled moments of the unicycle."""
    q, dt, T = (2e-2, 5e-3, 0.35), 0.1, 60
    u = np.zeros((1, T, 1, 3))
    u[..., 0] = 1.0
    u[..., 1] = 0.1
    u[0, :, 0, 2] = 0.5 * np.sin(0.2 * np.arange(T))
    odo = OdometryBlock(u, dt, q)
    m0 = np.array([[[3.0, -1.0, 0.7]]])
    P0 = np.array([[0.3, 0.05, 0.02], [0.05, 0.2, -0.03], [0.02, -0.03, 0.2]])
    out, d, S, _ = second_order_window(odo, m0, np.array([[P0[2, 2]]]), 0, T)
    Pk = apply_phi(P0[None], d[0], S[0])[0]
    rng = np.random.default_rng(0)
    M = 200_000
    x = rng.multivariate_normal(m0[0, 0], P0, M)
    for t in range(T):
        n = rng.normal(size=(M, 3)) * np.sqrt(q)
        vx, vy, w = u[0, t, 0, 0] - n[:, 0], u[0, t, 0, 1] - n[:, 1], u[0, t, 0, 2] - n[:, 2]
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        x[:, 0] += dt * (c * vx - s * vy)
        x[:, 1] += dt * (s * vx + c * vy)
        x[:, 2] += dt * w
    np.testing.assert_allclose(x.mean(0), out[0, 0], atol=0.02)
    np.testing.assert_allclose(np.cov(x.T), Pk, atol=0.01 * np.abs(Pk).max())
    # the first-order window misses them by far more
    _, _, _, (lP,) = odo.window(m0, 0, T, covs=(P0[None, None],))
    assert np.abs(lP[0, 0] - np.cov(x.T)).max() > 10 * 0.01 * np.abs(Pk).max()
    assert np.all(np.linalg.eigvalsh(S[0, 0]) > -1e-12)


def test_second_order_window_rejects_bad_input():
    odo, rng = _block()
    mean = rng.normal(size=(odo.B, odo.N, 3))
    with pytest.raises(ValueError, match="heading_var"):
        second_order_window(odo, mean, -np.ones((odo.B, odo.N)), 0, 5)
    with pytest.raises(ValueError, match="heading_var"):
        second_order_window(odo, mean, np.ones((odo.B, 1)), 0, 5)
    with pytest.raises(ValueError, match="mean"):
        second_order_window(odo, mean[:, :1], np.ones((odo.B, odo.N)), 0, 5)
    with pytest.raises(ValueError, match="window"):
        second_order_window(odo, mean, np.ones((odo.B, odo.N)), 5, 2)


@pytest.mark.parametrize("name", ["alg2_fej", "cekf_fej"])
def test_first_estimates_flag_is_validated(name):
    with pytest.raises(ValueError, match="first_estimates"):
        make_estimator(name, n_vehicles=3, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5,
                       first_estimates="yes")


# ----------------------------------------------------------------------- reductions
@pytest.mark.parametrize("child,parent", [("alg2_fej", "alg2"), ("cekf_fej", "cekf")])
def test_fej_switched_off_is_the_parent(child, parent):
    cfg = preset("paper_table1", duration=60.0)
    ests, trk = _run(cfg, [child, parent], **{child: {"first_estimates": False}})
    np.testing.assert_array_equal(trk[child], trk[parent])
    np.testing.assert_array_equal(ests[child].cov, ests[parent].cov)


@pytest.mark.parametrize("child,parent", [("prediction_som", "prediction"),
                                          ("alg2_fej_som", "alg2_fej"),
                                          ("cekf_fej_som", "cekf_fej")])
def test_second_order_variants_reduce_to_their_parent_at_small_noise(child, parent):
    cfg = preset("paper_table1", duration=60.0, odometry__var_turn=1e-12)
    ests, trk = _run(cfg, [child, parent])
    assert np.abs(trk[child] - trk[parent]).max() < 1e-6
    c, p = ests[child].cov, ests[parent].cov
    assert np.abs(c - p).max() < 1e-6 * np.abs(p).max()


@pytest.mark.parametrize("child,parent", [("alg2_fej_so", "alg2_fej_som"),
                                          ("cekf_fej_so", "cekf_fej_som")])
def test_second_order_range_reduces_to_first_order_with_small_uncertainty(child, parent):
    cfg = preset("paper_table1", duration=60.0, odometry__var_turn=1e-14,
                 odometry__var_vx=1e-12, odometry__var_vy=1e-12)
    ests, trk = _run(cfg, [child, parent])
    assert int(ests[child].updates.sum()) > 0
    assert np.abs(trk[child] - trk[parent]).max() < 1e-8
    assert np.abs(ests[child].cov - ests[parent].cov).max() < 1e-8


def test_second_order_range_terms_closed_form():
    """P_r = s^2 I: correction s^2 / (2 h), extra variance s^4 / (2 h^2); zero along u."""
    from estimators.range_second_order import range_second_order_terms

    B, N, h, s2 = 3, 3, np.array([10.0, 20.0, 40.0]), 4.0
    P = np.zeros((B, 3 * N, 3 * N))
    P[:, 0:2, 0:2] = 0.5 * s2 * np.eye(2)
    P[:, 6:8, 6:8] = 0.5 * s2 * np.eye(2)
    u = np.tile([0.6, 0.8], (B, 1))
    corr, R = range_second_order_terms(P, np.full(B, 2), h, u, 0.5)
    np.testing.assert_allclose(corr, s2 / (2 * h), rtol=1e-14)
    np.testing.assert_allclose(R[:, 0, 0], 0.5 + s2 ** 2 / (2 * h ** 2), rtol=1e-14)
    # uncertainty along the line of sight only: no curvature term
    P2 = np.zeros_like(P)
    P2[:, 0:2, 0:2] = 3.0 * np.outer(u[0], u[0])
    corr, R = range_second_order_terms(P2, np.full(B, 1), h, u, 0.5)
    np.testing.assert_allclose(corr, 0.0, atol=1e-15)
    np.testing.assert_allclose(R[:, 0, 0], 0.5, atol=1e-15)


def test_second_order_changes_things_at_the_paper_noise():
    cfg = preset("paper_table1", duration=100.0)
    ests, trk = _run(cfg, ["prediction_som", "prediction"])
    assert np.abs(trk["prediction_som"] - trk["prediction"]).max() > 1e-3


def test_fej_alg2_equals_fej_cekf_with_two_vehicles():
    """Section III's algebra survives FEJ: with one FAUV Alg2 is still the CEKF."""
    cfg = preset("paper_table1", n_auvs=2, duration=120.0, **INSTANT)
    for pair in (("alg2_fej", "cekf_fej"), ("alg2_fej_som", "cekf_fej_som"),
                 ("alg2_fej_so", "cekf_fej_so")):
        ests, trk = _run(cfg, list(pair), runs=8)
        a, c = ests[pair[0]], ests[pair[1]]
        assert int(a.updates.sum()) == int(c.updates.sum()) > 0
        assert np.abs(trk[pair[0]] - trk[pair[1]]).max() < 1e-8
        assert np.abs(a.cov - c.cov).max() < 1e-8
        np.testing.assert_allclose(a.P, c.P, atol=1e-8)


def test_fej_changes_the_estimates_not_the_messages():
    cfg = preset("paper_table1", duration=60.0)
    ests, trk = _run(cfg, ["alg2_fej", "alg2", "cekf_fej", "cekf", "alg2_fej_so"])
    assert np.abs(trk["alg2_fej"] - trk["alg2"]).max() > 1e-4
    assert np.abs(trk["cekf_fej"] - trk["cekf"]).max() > 1e-4
    # the paper's 2-parameter Jacobian message in the same 27-byte uplink, 18-byte reply
    from estimators.alg2_slam_ekf import ALG2_UPLINK

    for n in ("alg2_fej", "alg2_fej_so"):
        e = ests[n]
        assert e.uplink is ALG2_UPLINK and e.uplink.size == 27 <= 32
        assert e.downlink.size == 18
        assert "jac" in e.uplink.names
        np.testing.assert_array_equal(e.bytes_sent, ests["alg2"].bytes_sent)


# ----------------------------------------------------------------------- observability
def _track(e):
    e.track_nullspace = True


@pytest.mark.parametrize("name", ["cekf_fej", "alg2_fej", "cekf_fej_som", "alg2_fej_som",
                                  "cekf_fej_so", "alg2_fej_so"])
def test_fej_gains_no_information_along_the_unobservable_directions(name):
    """sum_k (H_k N_k)^2 / R along global x, y translation and rotation: zero with FEJ,
    clearly not without it (the standard filters' spurious information)."""
    cfg = preset("paper_table1", duration=120.0)
    ests, _ = _run(cfg, [name], runs=8, setup=_track)
    info = ests[name].null_info
    assert int(ests[name].updates.sum()) > 8 * 20
    # the same filters without FEJ, on the same runs
    std, _ = _run(cfg, [name], runs=8, setup=_track, **{name: {"first_estimates": False}})
    spurious = std[name].null_info
    assert np.all(info[:, :2] < 1e-18)  # translation: invariant for both
    assert np.all(spurious[:, :2] < 1e-18)
    assert info[:, 2].max() < 1e-12, info[:, 2].max()  # rotation: zero with FEJ
    assert spurious[:, 2].min() > 1e-3, spurious[:, 2].min()  # and not without
    # the propagated null space is the null space at the first estimates
    from estimators.centralized_fej import team_nullspace

    e = ests[name]
    first = np.concatenate([e.first, np.zeros(e.first.shape[:2] + (1,))], axis=2)
    np.testing.assert_allclose(e.null, team_nullspace(first), atol=1e-8)


def test_covariances_stay_symmetric_psd():
    cfg = preset("paper_table1", duration=300.0, acoustic__packet_loss=0.2)
    ests, _ = _run(cfg, list(NEW), runs=6)
    for e in ests.values():
        e.check_numerics()
        mean, cov = e.beliefs()
        np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), rtol=1e-12, atol=1e-12)
        if hasattr(e, "P"):
            assert np.linalg.eigvalsh(e.P).min() > -1e-9


def test_runs_are_batch_independent():
    """A run's numbers are the same alone or in a batch (bit-identical)."""
    from coopnav_env.rng import run_seeds

    cfg = preset("paper_table1", duration=60.0)
    names = ["alg2_fej_so", "cekf_fej_so", "alg2_fej_som", "cekf_fej_som", "prediction_som"]
    _, full = _run(cfg, names, runs=3, seed=run_seeds(4, 3))
    _, alone = _run(cfg, names, runs=1, seed=run_seeds(4, 1, offset=2))
    for n in names:
        np.testing.assert_array_equal(full[n][2:], alone[n])


# ----------------------------------------------------------------------- reproduce, CLI
def test_table1_extra_rows_leave_the_papers_rows_bit_identical():
    from coopnav_env.reproduce import table1, table1_estimators

    rows = table1_estimators()
    alone = table1(runs=16, seed=0, estimators=rows, progress=False)
    both = table1(runs=16, seed=0, progress=False)
    assert list(both["algorithms"]) == table1_estimators(variants=True)
    assert both["algorithms"].keys() - rows >= {"alg2_fej", "cekf_fej_so"}
    for n in rows:
        for key in ("mean_error_m", "variance", "nees_cauv", "fauv_mean_error_m"):
            assert both["algorithms"][n][key] == alone["algorithms"][n][key], (n, key)


def test_consistency_command_unobservable_nees_and_plot(tmp_path, capsys):
    import json

    from coopnav_env.cli import main

    cfg = tmp_path / "short.toml"
    cfg.write_text('preset = "paper_table1"\nduration = 60.0\n')
    png = tmp_path / "p" / "nees.png"
    rc = main(["consistency", "--config", str(cfg), "--runs", "6", "--json", "--plot", str(png),
               "--estimators", "prediction", "alg1", "alg2", "alg2_fej", "cekf_fej_som"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    est = rep["estimators"]
    assert est["alg1"]["unobservable_anees"] is None  # no joint covariance
    for n in ("prediction", "alg2", "alg2_fej", "cekf_fej_som"):
        assert est[n]["unobservable_anees"] > 0 and est[n]["rotation_anees"] > 0
        assert len(est[n]["unobservable_anees_per_slot"]) == rep["slots"]
    assert rep["bounds_95"]["rotation_1dof"][0] < 1 < rep["bounds_95"]["rotation_1dof"][1]


def test_unobservable_nees_is_basis_free_and_chi2():
    """z^T (W^T P W)^-1 z for e ~ N(0, P): mean 3 (and 1 for the rotation alone)."""
    from coopnav_env.commands.consistency import unobservable_nees

    rng = np.random.default_rng(3)
    B, N = 4000, 3
    A = rng.normal(size=(3 * N, 3 * N))
    P = A @ A.T / (3 * N) + 0.1 * np.eye(3 * N)
    x = rng.normal(scale=20.0, size=(B, 3 * N))
    e = rng.multivariate_normal(np.zeros(3 * N), P, B)
    u3, u1 = unobservable_nees(x, np.broadcast_to(P, (B, 3 * N, 3 * N)).copy(), x + e)
    assert abs(u3.mean() - 3.0) < 0.15 and abs(u1.mean() - 1.0) < 0.08
