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
