"""The observation spec only encodes; the env's core keeps the contact table and the masks.

The hashes below were recorded on the tree before the contact table and the masks moved
out of :class:`~coopnav_env.observation.ObservationSpec` (the same rollouts, seeded, with
fixed random actions): the observations and masks must stay bit for bit what they were.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from coopnav_env import parallel_env
from coopnav_env.contacts import NO_EXCHANGES, apply_masks, record_slot
from coopnav_env.observation import V0_SCALES, ObservationSpec, ObservationState, make_spec

RECORDED = {
    None: "e7112f4fc2cfa29863fc",
    "coopnav/Paper-v1": "7a9933002151a12e9530",
    "coopnav/Spread-v1": "fb08d7750385c6deea86",
    "coopnav/LargeTeam-v1": "859fff1e39b5baa6032d",
}


def _rollout_hash(task: str | None, steps: int = 40, seed: int = 11) -> str:
    env = parallel_env(task=task) if task else parallel_env()
    env.reset(seed=seed)
    rng = np.random.default_rng(5)
    h = hashlib.sha256(env.state().tobytes())
    for _ in range(steps):
        a = {"cauv": int(rng.integers(0, env.n_fauvs + 1))}
        a.update({f"fauv_{i}": int(rng.integers(0, 2)) for i in range(1, env.n_fauvs + 1)})
        _, _, _, _, infos = env.step(a)
        h.update(env.state().tobytes())
        for ag in env.possible_agents:
            h.update(infos[ag]["action_mask"].tobytes())
    return h.hexdigest()[:20]


@pytest.mark.parametrize("task", list(RECORDED), ids=lambda t: str(t))
def test_observations_and_masks_are_bit_identical_to_the_recorded_ones(task):
    assert _rollout_hash(task) == RECORDED[task]


#: the v0 env and every v1 task, with truth infos: observations, rewards and every info key,
#: recorded on the tree before the single env's step was made faster
RECORDED_STEPS = {
    None: "2c6ab043ac4002a34e90",
    "coopnav/DeepSurfacing-v1": "ad7a08f5c9cf5ebfc116",
    "coopnav/Heterogeneous-v1": "4798d653eabba6eb46be",
    "coopnav/LargeTeam-v1": "8d5f4d89d762ec44525e",
    "coopnav/LongCycle-v1": "885f2c323a7fc7939e78",
    "coopnav/Paper-v1": "2e0761a97ef4cfda9300",
    "coopnav/Spread-v1": "94dacb4d35561a3a7455",
}


@pytest.mark.parametrize("task", list(RECORDED_STEPS), ids=lambda t: str(t))
def test_observations_rewards_and_infos_are_bit_identical_to_the_recorded_ones(task):
    env = parallel_env(task=task, truth_infos=True) if task else parallel_env()
    env.reset(seed=3)
    rng = np.random.default_rng(8)
    h = hashlib.sha256(env.state().tobytes())
    for _ in range(30):
        a = {"cauv": int(rng.integers(0, env.n_fauvs + 1))}
        a.update({f"fauv_{i}": int(rng.integers(0, 2)) for i in range(1, env.n_fauvs + 1)})
        _, rewards, _, _, infos = env.step(a)
        h.update(env.state().tobytes())
        h.update(np.array([rewards[ag] for ag in env.possible_agents]).tobytes())
        for ag in env.possible_agents:
            h.update(repr(sorted((k, v.tobytes() if isinstance(v, np.ndarray) else v)
                                 for k, v in infos[ag].items())).encode())
    assert h.hexdigest()[:20] == RECORDED_STEPS[task]

def _state(spec: ObservationSpec, B: int, rng: np.random.Generator) -> ObservationState:
    N, n = spec.n + 1, spec.n
    return ObservationState(
        t=55.0, t_fix=rng.uniform(0, 50, (B, N)), t_range=rng.uniform(0, 50, (B, N)),
        surfaced=rng.random((B, N)) < 0.5, transit=rng.random((B, N)) < 0.5, time_left=0.4,
        budget_left=rng.uniform(0, 1, B), table_std=rng.uniform(0, 30, (B, n)),
        last_range=rng.uniform(0, 900, (B, n)), report_pos=rng.normal(0, 300, (B, n, 2)),
        report_shape=np.stack([rng.uniform(0, 5, (B, n)), rng.uniform(0, 5, (B, n)),
                               rng.uniform(-1, 1, (B, n))], -1),
        obs=np.full((B, spec.dim), np.nan, np.float32))


def _beliefs(B: int, N: int, rng: np.random.Generator):
    A = rng.normal(0, 1, (B, N, 3, 3))
    cov = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(3)
    return rng.normal(0, 200, (B, N, 3)), cov


@pytest.mark.parametrize("version", ["v0", "v1"])
def test_encode_is_pure_and_fills_every_column(version):
    """Encoding reads the state and writes only ``st.obs``: twice gives the same features,
    the contact table is unchanged, every column is written and within its bounds."""
    rng = np.random.default_rng(0)
    spec = make_spec(version, 3, 120, 600.0, 125.0)
    st = _state(spec, 5, rng)
    mean, cov = _beliefs(5, 4, rng)
    before = {k: np.copy(v) for k, v in vars(st).items() if k != "obs"}
    assert spec.encode(st, cov, mean, lambda d: np.exp(-d / 800.0))
    first = st.obs.copy()
    assert np.isfinite(first).all()
    assert (first >= spec.low).all() and (first <= spec.high).all()
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(st, k), v, err_msg=k)
    st.obs[:] = np.nan
    assert spec.encode(st, cov, mean, lambda d: np.exp(-d / 800.0))
    np.testing.assert_array_equal(st.obs, first)
    cov[2, 1, 2, 2] = np.inf
    assert not spec.encode(st, cov, mean, lambda d: np.exp(-d / 800.0))


def _encode_v1_reference(spec: ObservationSpec, st: ObservationState, cov, mean, delivery):
    """The v1 features written with numpy, one feature at a time (the encoder's reference)."""
    B, N = st.t_fix.shape
    pxx, pyy = np.maximum(cov[..., 0, 0], 0.0), np.maximum(cov[..., 1, 1], 0.0)
    pth = np.maximum(cov[..., 2, 2], 0.0)
    sx, sy = np.sqrt(pxx), np.sqrt(pyy)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(sx * sy > 0, cov[..., 0, 1] / np.maximum(sx * sy, 1e-300), 0.0)
    t = st.t
    own = {"position_std": np.sqrt(pxx + pyy), "cov_sx": sx, "cov_sy": sy, "cov_rho": rho,
           "heading_std": np.sqrt(pth), "time_since_fix": t - st.t_fix,
           "time_since_range": t - st.t_range, "surfaced": st.surfaced.astype(float),
           "in_transit": st.transit.astype(float)}
    rel = st.report_pos - mean[:, None, 0, :2]
    table = {"position_std": st.table_std, "report_sx": st.report_shape[..., 0],
             "report_sy": st.report_shape[..., 1], "report_rho": st.report_shape[..., 2],
             "time_since_contact": t - st.t_range[:, 1:], "last_range": st.last_range,
             "rel_x": rel[..., 0], "rel_y": rel[..., 1],
             "p_deliver": delivery(np.hypot(rel[..., 0], rel[..., 1]))}
    out = np.empty((B, spec.dim), np.float32)
    for cols, val, physical in [(spec.own_cols(k, "all"), v, True) for k, v in own.items()] + [
            (spec.own_cols("time_remaining", "all"), np.full((B, N), st.time_left), False),
            (spec.own_cols("budget_remaining", "all"),
             np.broadcast_to(st.budget_left[:, None], (B, N)), False)] + [
            (spec.table_cols(k), v, True) for k, v in table.items()]:
        if physical:
            val = (val - spec._offset[cols]) / spec._scale[cols]
        out[:, cols] = np.clip(val, spec.low[cols], spec.high[cols])
    return out


@pytest.mark.parametrize("B", [1, 3, 40])
def test_the_v1_encoder_equals_its_numpy_reference_bit_for_bit(B):
    """Random states with the edge values (zeros, negative zeros, variances below zero,
    values beyond the clipping bounds, rho at a zero std): the same float32 bits."""
    rng = np.random.default_rng(B)
    spec = make_spec("v1", 3, 120, 600.0, 125.0, pos_scale=5.0, time_scale=50.0,
                     range_scale=300.0)
    N = 4
    st = _state(spec, B, rng)
    mean, cov = _beliefs(B, N, rng)
    edges = [lambda b: cov[b].__imul__(1e4),  # beyond the clipping bound
             lambda b: cov[b, :, 0, 0].fill(-0.0), lambda b: cov[b, :, 1, 1].fill(-1e-12),
             lambda b: cov[b, :, :2, :2].fill(0.0), lambda b: cov[b, :, 0, 1].fill(-0.0),
             lambda b: st.t_fix[b].fill(st.t), lambda b: st.report_shape[b].fill(-0.0),
             lambda b: st.table_std[b].fill(-0.0), lambda b: st.last_range[b].fill(0.0),
             lambda b: st.report_pos[b].__setitem__(slice(None), mean[b, 0, :2])]
    for j, edge in enumerate(edges):
        for b in range(B):
            if rng.random() < 0.3 or B == 1 and j % 3 == 0:
                edge(b)
    delivery = lambda d: 0.9 / (1.0 + np.exp((d - 800.0) / 120.0))  # noqa: E731
    assert spec.encode(st, cov, mean, delivery)
    want = _encode_v1_reference(spec, st, cov, mean, delivery)
    np.testing.assert_array_equal(st.obs.view(np.int32), want.view(np.int32))


def test_the_v0_encoder_takes_its_scales_and_columns_from_the_spec():
    """The v0 kernel writes where the spec says, scaled as the spec says: a spec with
    twice the position scale halves the position features, nothing else moves."""
    rng = np.random.default_rng(1)
    spec = make_spec("v0", 2, 120, 600.0)
    assert {k: spec.scales[k.split("_")[0]] for k in V0_SCALES} == V0_SCALES
    wide = ObservationSpec("v0", 2, 120, mission_time=600.0, pos_scale=20.0)
    st = _state(spec, 3, rng)
    st.table_std[:] = 2.0  # inside both scales' clipping
    mean, cov = _beliefs(3, 3, rng)
    cov *= 0.05
    assert spec.encode(st, cov, mean, None)
    a = st.obs.copy()
    assert wide.encode(st, cov, mean, None)
    b = st.obs.copy()
    pos = np.concatenate([spec.own_cols("position_std", "all"),
                          spec.table_cols("position_std")])
    np.testing.assert_allclose(b[:, pos], a[:, pos] / 2, rtol=1e-6)
    rest = np.setdiff1d(np.arange(spec.dim), pos)
    np.testing.assert_array_equal(b[:, rest], a[:, rest])
    ps = np.sqrt(cov[:, :, 0, 0] + cov[:, :, 1, 1])
    np.testing.assert_allclose(a[:, spec.own_cols("position_std", "all")],
                               np.minimum(ps / 10.0, 10.0), rtol=1e-6)
    np.testing.assert_allclose(a[:, spec.table_cols("last_range")],
                               np.minimum(st.last_range / 100.0, 10.0), rtol=1e-6)


@pytest.mark.parametrize("reports", [False, True])
def test_record_slot_keeps_the_contact_table_and_the_masks(reports):
    """Against a numpy reference: a delivered exchange with FAUV s updates the CAUV's and
    FAUV s's range times, the last range, the reported std (and with ``reports`` the
    reported position and shape); the masks follow transit and the budget."""
    rng = np.random.default_rng(2)
    B, N = 6, 4
    n = N - 1
    mean, cov = _beliefs(B, N, rng)
    delivered = np.array([True, False, True, True, False, True])
    target = np.array([1, 2, 3, 2, 1, 1], np.int64)
    z = rng.uniform(10, 900, B)
    transit = rng.random((B, N)) < 0.5
    budget_ok = np.array([True, False, True, False, True, True])
    arrays = {"t_range": rng.uniform(0, 50, (B, N)), "last_range": rng.uniform(0, 9, (B, n)),
              "table_std": rng.uniform(0, 9, (B, n)), "report_pos": rng.normal(0, 9, (B, n, 2)),
              "report_shape": rng.uniform(0, 1, (B, n, 3))}
    want = {k: v.copy() for k, v in arrays.items()}
    pos_std = np.empty((B, N))
    cm, fm = np.empty((B, n + 1), np.int8), np.empty((B, n, 2), np.int8)
    record_slot(cov, mean, 60.0, delivered, target, z, True, reports, transit, budget_ok,
                pos_std, arrays["t_range"], arrays["last_range"], arrays["table_std"],
                arrays["report_pos"], arrays["report_shape"], cm, fm)
    ps = np.sqrt(np.maximum(cov[..., 0, 0] + cov[..., 1, 1], 0.0))
    np.testing.assert_array_equal(pos_std, ps)
    for b in np.nonzero(delivered)[0]:
        s = target[b]
        want["t_range"][b, [0, s]] = 60.0
        want["last_range"][b, s - 1] = z[b]
        want["table_std"][b, s - 1] = ps[b, s]
        if reports:
            want["report_pos"][b, s - 1] = mean[b, s, :2]
            sx, sy = math.sqrt(cov[b, s, 0, 0]), math.sqrt(cov[b, s, 1, 1])
            want["report_shape"][b, s - 1] = (sx, sy, cov[b, s, 0, 1] / (sx * sy))
    for k in arrays:
        np.testing.assert_array_equal(arrays[k], want[k], err_msg=k)
    np.testing.assert_array_equal(cm, np.c_[np.ones(B), ~transit[:, 1:]])
    np.testing.assert_array_equal(fm[..., 0], 1)
    np.testing.assert_array_equal(fm[..., 1], np.repeat(budget_ok[:, None], n, 1))
    # no exchange: only the std and the masks are written
    again = {k: v.copy() for k, v in arrays.items()}
    record_slot(cov, mean, 65.0, *NO_EXCHANGES[:1], NO_EXCHANGES[1], NO_EXCHANGES[2], True,
                reports, transit, budget_ok, pos_std, arrays["t_range"], arrays["last_range"],
                arrays["table_std"], arrays["report_pos"], arrays["report_shape"], cm, fm)
    for k in arrays:
        np.testing.assert_array_equal(arrays[k], again[k], err_msg=k)


def test_apply_masks_plays_the_no_ops_and_flags_them():
    cm = np.array([[1, 0, 1, 1], [1, 1, 1, 1]], np.int8)
    fm = np.array([[[1, 1]] * 3, [[1, 0]] * 3], np.int8)
    target = np.array([1, 3], np.int64)
    surface = np.array([[True, False, True], [True, True, False]])
    tgt, full = np.empty(2, np.int64), np.empty((2, 4), bool)
    inv_c, inv_f = np.empty(2, bool), np.empty((2, 3), bool)
    apply_masks(cm, fm, target, surface, tgt, full, inv_c, inv_f)
    np.testing.assert_array_equal(tgt, [0, 3])
    np.testing.assert_array_equal(inv_c, [True, False])
    np.testing.assert_array_equal(full, [[False, True, False, True], [False] * 4])
    np.testing.assert_array_equal(inv_f, [[False] * 3, [True, True, False]])
