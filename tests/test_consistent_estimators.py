"""The estimator variants: every combination of an architecture with FEJ, the second-moment
window and the second-order range update (:mod:`estimators.variants`) is built, equals its
parent in the limit where its choice cannot matter, keeps runs batch-independent and
branches with ``load_runs``; FEJ gains no information along the team's global translation
and rotation; the presets resolve under their old names."""

from __future__ import annotations

import functools
from dataclasses import fields, replace

import numpy as np
import pytest

from coopnav_env import preset
from coopnav_env.runner import estimator_from_config, run_monte_carlo
from coopnav_env.world import World
from estimators import (
    REGISTRY,
    available,
    canonical_name,
    drive_block,
    estimator_class,
    make_estimator,
)
from estimators.models import OdometryBlock, apply_phi
from estimators.second_order import second_order_window
from estimators.variants import ALIASES, PRESETS, RANGES, WINDOWS, Variant, variant_name

INSTANT = dict(acoustic__sound_speed=float("inf"), acoustic__guard_time=0.0,
               acoustic__quantize=False, gps__schedule="none")
DEFAULT = {"fej": False, "window": "first_order", "ranges": "linear"}
KW = dict(n_vehicles=3, dt=0.1, q=(0.02, 0.02, 1e-4), range_var=0.5)


def _combinations() -> list[Variant]:
    """Every combination the package's architectures implement."""
    available()  # the package's files are scanned
    out = []
    for base in REGISTRY.scanned:
        if not isinstance(REGISTRY.get(base), type):
            continue
        choices = estimator_class(base).choices
        for fej in (False, True) if "fej" in choices else (False,):
            for window in WINDOWS if "window" in choices else ("first_order",):
                for ranges in RANGES if "ranges" in choices else ("linear",):
                    out.append(Variant(base, fej, window, ranges))
    return out


COMBOS = _combinations()
NAMES = [v.name for v in COMBOS]
#: (child, the choice, parent): the child with that one choice back at its default
PAIRS = [(v.name, axis, Variant(**{**v.__dict__, axis: DEFAULT[axis]}).name)
         for v in COMBOS for axis in DEFAULT if getattr(v, axis) != DEFAULT[axis]]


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


#: the paper's noise, and the limit in which each choice cannot matter
SETTINGS = {
    "paper": {},
    # heading variance -> 0: the second-moment window is the first-order one, and the FEJ
    # Jacobians (they change only the J d terms, which multiply heading covariances) too
    "window": {"odometry__var_turn": 1e-12},
    "fej": {"odometry__var_turn": 1e-12},
    # relative-position covariance / range -> 0: no curvature term in the range update
    "ranges": {"odometry__var_turn": 1e-14, "odometry__var_vx": 1e-12,
               "odometry__var_vy": 1e-12},
}


@functools.cache
def _every_combination(setting: str):
    return _run(preset("paper_table1", duration=60.0, **SETTINGS[setting]), NAMES)


def test_every_combination_is_built_and_named_by_the_grammar():
    # the paper's architectures: 2 windows x (prediction, ci, cona, cona_modified), 4 alg1,
    # 8 alg2, 8 cekf; the invariant EKFs: 4 alg2_inv, 4 cekf_inv (window x ranges); the
    # bias filters have no choice: 5
    assert len(COMBOS) == 28 + 8 + 5
    assert len(set(NAMES)) == len(NAMES)
    for v in COMBOS:
        by_args = make_estimator(v.base, **KW, **v.options())
        by_name = make_estimator(v.name, **KW)
        assert by_args.name == by_name.name == v.name == canonical_name(v.name)
        assert type(by_args) is type(by_name) is estimator_class(v.name)
        assert (by_name.fej, by_name.window.name, by_name.ranges.name) == \
            (v.fej, v.window, v.ranges)
    assert make_estimator("alg2", **KW, fej=True, window="second_moment",
                          ranges="second_order").name == "alg2_fej_smw_sor"


def test_presets_keep_their_old_names_as_aliases():
    assert ALIASES == {"prediction_som": "prediction_smw", "alg2_fej_som": "alg2_fej_smw",
                       "alg2_fej_so": "alg2_fej_smw_sor", "cekf_fej_som": "cekf_fej_smw",
                       "cekf_fej_so": "cekf_fej_smw_sor"}
    have = available()
    for v, old in PRESETS:
        assert v.name in have and v.name in available(aliases=False)
        if old is not None:  # the old name builds exactly the preset
            assert old in have and old not in available(aliases=False)
            e = make_estimator(old, **KW)
            assert e.name == v.name and canonical_name(old) == v.name
    # an argument overrides a preset's choice (the old flag's name included)
    assert make_estimator("alg2_fej", **KW, first_estimates=False).name == "alg2"
    assert make_estimator("alg2_fej_so", **KW, ranges="linear").name == "alg2_fej_smw"


@pytest.mark.parametrize("name, match", [
    ("alg2_sor_fej", "estimator must be one of"),  # tokens out of the grammar's order
    ("alg3_fej", "estimator must be one of"),
    ("alg1_fej", "alg1 has no fej choice"),
    ("prediction_sor", "prediction has no ranges choice"),
])
def test_names_outside_the_grammar_are_refused(name, match):
    with pytest.raises(ValueError, match=match):
        make_estimator(name, **KW)


@pytest.mark.parametrize("kw, match", [
    ({"fej": "yes"}, "fej must be True or False"),
    ({"first_estimates": "yes"}, "first_estimates must be True or False"),
    ({"window": "third"}, "window must be one of 'first_order', 'second_moment'"),
    ({"ranges": "cubic"}, "ranges must be one of 'linear', 'second_order'"),
])
def test_choices_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        make_estimator("cekf", **KW, **kw)


# ----------------------------------------------------------------------- the limits
@pytest.mark.parametrize("child, axis, parent", PAIRS,
                         ids=[f"{c}-{p}" for c, _, p in PAIRS])
def test_each_choice_equals_its_parent_in_its_limit(child, axis, parent):
    """Every combination with one choice switched back is its parent where that choice
    cannot matter (``SETTINGS``), and differs clearly at the paper's noise."""
    ests, trk = _every_combination(axis)
    assert np.abs(trk[child] - trk[parent]).max() < 1e-6
    c, p = ests[child].cov, ests[parent].cov
    assert np.abs(c - p).max() < 1e-6 * np.abs(p).max()
    if hasattr(ests[parent], "P"):
        np.testing.assert_allclose(ests[child].P, ests[parent].P, rtol=0,
                                   atol=1e-6 * np.abs(ests[parent].P).max())
    ests, trk = _every_combination("paper")
    assert np.abs(trk[child] - trk[parent]).max() > 0.1
    assert np.abs(ests[child].cov - ests[parent].cov).max() > 1e-3 * np.abs(
        ests[parent].cov).max()


def test_every_combination_keeps_covariances_symmetric_psd():
    cfg = preset("paper_table1", duration=300.0, acoustic__packet_loss=0.2)
    ests, _ = _run(cfg, NAMES, runs=4)
    for e in ests.values():
        e.check_numerics()
        mean, cov = e.beliefs()
        np.testing.assert_allclose(cov, np.swapaxes(cov, -1, -2), rtol=1e-12, atol=1e-12)
        if hasattr(e, "P"):
            assert np.linalg.eigvalsh(e.P).min() > -1e-9


def test_every_combination_of_alg2_is_the_cekf_with_two_vehicles():
    """Section III's algebra survives every choice: with one FAUV Alg2 is the CEKF."""
    cfg = preset("paper_table1", n_auvs=2, duration=120.0, **INSTANT)
    pairs = [(v.name, variant_name("cekf", v.fej, v.window, v.ranges))
             for v in COMBOS if v.base == "alg2"]
    assert len(pairs) == 8
    ests, trk = _run(cfg, [n for pair in pairs for n in pair], runs=8)
    for a_name, c_name in pairs:
        a, c = ests[a_name], ests[c_name]
        assert int(a.updates.sum()) == int(c.updates.sum()) > 0
        assert np.abs(trk[a_name] - trk[c_name]).max() < 1e-8, a_name
        assert np.abs(a.cov - c.cov).max() < 1e-8
        np.testing.assert_allclose(a.P, c.P, atol=1e-8)


# ----------------------------------------------------------------------- batches
def _surfacing(world, ests):
    """A different FAUV surfaces in each run, at times of its own (per-run windows)."""
    cmd = np.zeros((world.B, world.N), bool)
    runs = np.array([int(s.spawn_key[0]) for s in world.seeds])
    cmd[np.arange(world.B), 1 + (runs + world.slot // 3) % 3] = (world.slot + runs) % 4 < 2
    return np.full(world.B, 1 + world.slot % 3), cmd


class _Recording:
    """A window predictor that notes which estimators were given per-run windows."""

    def __init__(self, inner, name, seen):
        self.inner, self.name, self.seen = inner, name, seen

    def start(self, est):
        self.inner.start(est)

    def carry(self, est, j, k, shared=None):
        if isinstance(j, np.ndarray):
            self.seen.add(self.name)
        return self.inner.carry(est, j, k, shared)

    def finish(self, est):
        self.inner.finish(est)


def test_every_combination_splits_windows_run_by_run():
    """GPS fixes in some runs split only those runs' windows, whatever the window
    predictor: every run of a batch equals the same run computed alone, bit for bit."""
    cfg = preset("default", duration=120.0, gps__surface_time=3.0, gps__dive_time=2.0)
    seen: set[str] = set()

    def recording(name):
        def factory(c):
            e = estimator_from_config(name, c)
            e.window = _Recording(e.window, name, seen)
            return e
        return factory

    batch = run_monte_carlo(cfg, {n: recording(n) for n in NAMES}, runs=5, seed=7,
                            policy=_surfacing, progress=False, record=True)
    # every one with a window predictor was given windows of their own (the bias filters
    # have none: they predict one step at a time, per run)
    assert seen == {n for n in NAMES if "window" in estimator_class(n).choices}
    for r in (0, 3):
        alone = run_monte_carlo(cfg, NAMES, runs=1, seed=7, run_offset=r, policy=_surfacing,
                                progress=False, record=True)
        for n in NAMES:
            np.testing.assert_array_equal(batch.err[n][r], alone.err[n][0], err_msg=n)
            np.testing.assert_array_equal(batch.nees[n][r], alone.nees[n][0], err_msg=n)
            np.testing.assert_array_equal(batch.traj[n][r], alone.traj[n][0], err_msg=n)


def _take(ev, idx, B):
    """Runs ``idx`` of an event (its per-run arrays)."""
    return replace(ev, **{f.name: getattr(ev, f.name)[idx] for f in fields(ev)
                          if isinstance(getattr(ev, f.name), np.ndarray)
                          and getattr(ev, f.name).shape[:1] == (B,)})


def test_every_combination_branches_with_load_runs():
    """load_runs copies every per-run array (the window predictor's state included): the
    copied runs continue exactly as their source runs."""
    cfg = preset("paper_table1", duration=40.0)
    world = World(cfg, seeds=3, batch=4)
    mean0, cov0 = world.reset()
    ests = {n: estimator_from_config(n, cfg) for n in NAMES}
    for e in ests.values():
        e.reset(mean0, cov0)
    blocks = [world.step_slot() for _ in range(cfg.n_slots)]
    half = len(blocks) // 2
    for b in blocks[:half]:
        for e in ests.values():
            drive_block(e, b.odometry(), b.events)
    idx = np.array([2, 0])
    for n, src in ests.items():
        copy = estimator_from_config(n, cfg)
        copy.load_runs(src, idx)
        for b in blocks[half:]:
            odo = b.odometry()
            full = drive_block(src, odo, b.events)
            part = OdometryBlock(odo.u[idx], odo.dt, odo.q, raw=np.ascontiguousarray(
                odo.raw[idx]))
            got = drive_block(copy, part, [_take(ev, idx, 4) for ev in b.events])
            np.testing.assert_array_equal(got, full[idx], err_msg=n)
        # (CONA's fix covariance differs from its source's by 1 ulp with a batch of 2)
        np.testing.assert_allclose(copy.cov, src.cov[idx], rtol=1e-15, atol=1e-17, err_msg=n)
    other = estimator_from_config("alg2_fej", cfg)
    with pytest.raises(ValueError, match="load_runs needs a reset alg2_fej"):
        other.load_runs(ests["alg2"], idx)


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


def test_fej_changes_the_estimates_not_the_messages():
    from estimators.alg2_slam_ekf import ALG2_UPLINK

    ests, _ = _every_combination("paper")
    for v in COMBOS:
        if v.base == "alg2":  # the paper's 2-parameter Jacobian, 27-byte uplink, 18-byte reply
            e = ests[v.name]
            assert e.uplink is ALG2_UPLINK and e.uplink.size == 27 <= 32
            assert e.downlink.size == 18 and "jac" in e.uplink.names
            np.testing.assert_array_equal(e.bytes_sent, ests["alg2"].bytes_sent)


# ----------------------------------------------------------------------- observability
def _track(e):
    e.track_nullspace = True


FEJ = [v.name for v in COMBOS if v.fej]


@pytest.mark.parametrize("name", FEJ)
def test_fej_gains_no_information_along_the_unobservable_directions(name):
    """sum_k (H_k N_k)^2 / R along global x, y translation and rotation: zero with FEJ,
    clearly not without it (the standard filters' spurious information)."""
    cfg = preset("paper_table1", duration=120.0)
    ests, _ = _run(cfg, [name], runs=8, setup=_track)
    info = ests[name].null_info
    assert int(ests[name].updates.sum()) > 8 * 20
    # the same filters without FEJ, on the same runs
    std, _ = _run(cfg, [name], runs=8, setup=_track, **{name: {"fej": False}})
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


# ----------------------------------------------------------------------- reproduce, CLI
def test_table1_extra_rows_leave_the_papers_rows_bit_identical():
    from coopnav_env.reproduce import table1, table1_estimators

    rows = table1_estimators()
    alone = table1(runs=16, seed=0, estimators=rows, progress=False)
    both = table1(runs=16, seed=0, progress=False, estimators=table1_estimators(variants=True))
    extra = both["algorithms"].keys() - rows
    assert extra >= {v.name for v, _ in PRESETS} and not extra & set(ALIASES)  # no alias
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
               "--estimators", "prediction", "alg1", "alg2", "alg2_fej", "cekf_fej_smw",
               "cekf_fej_som"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    est = rep["estimators"]
    assert est["alg1"]["unobservable_anees"] is None  # no joint covariance
    for n in ("prediction", "alg2", "alg2_fej", "cekf_fej_smw"):
        assert est[n]["unobservable_anees"] > 0 and est[n]["rotation_anees"] > 0
        assert len(est[n]["unobservable_anees_per_slot"]) == rep["slots"]
    assert est["cekf_fej_som"] == est["cekf_fej_smw"]  # the old name: the same filter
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


def test_load_runs_keeps_per_vehicle_settings_when_the_batch_has_n_runs():
    """q (N, 3) per vehicle is a setting, not a per-run array, even when B = N."""
    q = np.array([[0.02, 0.02, 1e-4], [0.01, 0.01, 2e-4], [0.03, 0.02, 1e-4]])
    src = make_estimator("alg2", n_vehicles=3, dt=0.1, q=q, range_var=0.5)
    src.reset(np.zeros((3, 3, 3)), np.tile(np.eye(3), (3, 3, 1, 1)))
    copy = make_estimator("alg2", n_vehicles=3, dt=0.1, q=q, range_var=0.5)
    copy.load_runs(src, np.array([2, 0, 1, 1, 0]))
    assert copy.B == 5 and copy.x.shape == (5, 9)
    np.testing.assert_array_equal(copy.q, q)
