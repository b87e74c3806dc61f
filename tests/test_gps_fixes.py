"""GPS events in a row go through one compiled call (``Estimator.gps_fixes``): the same
numbers, bit for bit, as the per-event hooks (advance to the fix in the runs with one,
on_gps, mark), whatever the runs' masks."""

from __future__ import annotations

import numpy as np
import pytest

from estimators import drive_block, make_estimator
from estimators.events import GpsEvent
from estimators.models import OdometryBlock, integrate

N, T, DT = 4, 40, 0.5
R_GPS = np.diag([4.0, 4.0, 0.01])


def _events(rng: np.random.Generator, B: int, cauv: bool) -> list[GpsEvent]:
    """Fixes at sub-steps 3, 3, 7, 8, ..., 30: per-run masks drawn at random (a run
    without a fix, every run with one, a repeated sub-step), the CAUV's column only if
    ``cauv``."""
    out = []
    for i, k in enumerate((3, 3, 7, 8, 12, 13, 20, 26, 30)):
        mask = rng.random((B, N)) < (0.9 if i == 4 else 0.4)
        if i == 4:
            mask[:, 1] = True  # every run has a fix here
        if i == 6:
            mask[:] = False  # a fix-less event
            mask[0, 2] = True
        if not cauv:
            mask[:, 0] = False
        z = rng.normal(0.0, 20.0, (B, N, 3))
        z[..., 2] = rng.uniform(-4.0, 4.0, (B, N))
        out.append(GpsEvent(index=k, time=k * DT, mask=mask, z=z, R=R_GPS * (1 + 0.1 * i)))
    return out


def _start(name: str, B: int, q, seed: int):
    rng = np.random.default_rng(seed)
    est = make_estimator(name, n_vehicles=N, dt=DT, q=q, range_var=1.0)
    mean0 = rng.normal(0.0, 30.0, (B, N, 3))
    A = rng.normal(0.0, 1.0, (B, N, 3, 3))
    est.reset(mean0, A @ A.swapaxes(-1, -2) + np.eye(3))
    u = np.empty((B, T, N, 3))
    u[..., 0] = rng.uniform(0.5, 2.0, (B, T, N))
    u[..., 1] = rng.normal(0.0, 0.2, (B, T, N))
    u[..., 2] = rng.normal(0.0, 0.1, (B, T, N))
    odo = OdometryBlock(u, DT, q, integrate(np.zeros((B, N, 3)), u, DT))
    truth = rng.normal(0.0, 30.0, (B, N, T)) + 1j * rng.normal(0.0, 30.0, (B, N, T))
    return est, odo, truth, rng


def _state(est) -> dict:
    return {k: v for k, v in est.save_runs().state.items() if k != "window_state"}


def _assert_same(a, b, where: str = "state") -> None:
    """Equal values (arrays with ``np.array_equal``), through dicts, tuples and lists."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.array_equal(a, b), where
    else:
        assert a == b, where


Q_ISO = (0.01, 0.01, 0.002)
Q_PER_VEHICLE = np.array([[0.02, 0.005, 0.002], [0.01, 0.01, 0.001], [0.03, 0.01, 0.004],
                          [0.01, 0.02, 0.002]])


@pytest.mark.parametrize("name", ["alg2", "alg2_fej", "alg2_inv", "prediction", "alg1", "ci"])
@pytest.mark.parametrize("B", [1, 7])
@pytest.mark.parametrize("q", [Q_ISO, Q_PER_VEHICLE], ids=["q_iso", "q_per_vehicle"])
@pytest.mark.parametrize("lagging", [False, True])
def test_fixes_in_one_call_equal_the_per_event_hooks(name, B, q, lagging):
    cauv = not name.startswith("alg2")  # Alg2's CAUV fix is an SEKF step: the hooks'
    out = []
    for fused in (False, True):
        est, odo, truth, rng = _start(name, B, q, 5)
        events = _events(rng, B, cauv)
        if B == 1:  # at B = 1 every event has a fix (as the World sends them)
            for ev in events:
                ev.mask[0, 1] = True
        est.begin_block(odo)
        if lagging:  # start with runs behind (a fix at sub-step 2 in some runs only)
            first = GpsEvent(2, 2 * DT, rng.random((B, N)) < 0.5, events[0].z, R_GPS)
            first.mask[:, 0] = cauv and first.mask[:, 0]
            est.advance(2, runs=first.mask.any(axis=1))
            est.on_gps(first)
            est.mark()
        if fused:
            mask = np.stack([ev.mask for ev in events], axis=1)
            assert est._gps_extras(mask) is not None  # the compiled path serves this filter
            est.on_gps = None  # ... and never calls the per-event hook
            est.gps_fixes(events)
            del est.on_gps
        else:
            for ev in events:
                est.advance(ev.index, runs=ev.mask.any(axis=1))
                est.on_gps(ev)
                est.mark()
        mid = _state(est)
        est.advance(T)
        out.append((mid, _state(est), est.track.array.copy(),
                    est.track.position_error(truth), est.track.position_error(truth, True)))
    (m0, s0, a0, e0, t0), (m1, s1, a1, e1, t1) = out
    _assert_same(m0, m1)
    _assert_same(s0, s1)
    assert np.array_equal(a0, a1) and np.array_equal(e0, e1) and np.array_equal(t0, t1)


def test_filters_without_a_compiled_fix_take_the_hooks():
    est, odo, _, rng = _start("cona", 3, Q_ISO, 1)
    events = _events(rng, 3, True)
    assert est._gps_extras(np.stack([ev.mask for ev in events], axis=1)) is None
    alg2, _, _, _ = _start("alg2", 3, Q_ISO, 1)  # a CAUV fix: Alg2's SEKF step
    assert alg2._gps_extras(np.stack([ev.mask for ev in events], axis=1)) is None
    calls = []
    est.begin_block(odo)
    on_gps = est.on_gps
    est.on_gps = lambda ev: (calls.append(ev.index), on_gps(ev))
    est.gps_fixes(events)
    assert calls == [ev.index for ev in events]


def test_drive_block_hands_consecutive_fixes_over_together(monkeypatch):
    est, odo, _, rng = _start("alg2", 2, Q_ISO, 2)
    events = _events(rng, 2, False)
    calls = []
    gps_fixes = est.gps_fixes
    monkeypatch.setattr(est, "gps_fixes", lambda evs: (calls.append(len(evs)), gps_fixes(evs)))
    drive_block(est, odo, events)
    assert calls == [len(events)]


def test_fixes_cut_into_slices_of_runs_give_the_same_numbers():
    """A batch large enough to be split over threads (the pool) equals the unsplit call."""
    import coopnav_kernels as ck

    out = []
    try:
        for threads in (1, 2):
            ck.set_threads(threads)
            ck.set_twin_mode("never")
            est, odo, _, rng = _start("alg2", 64, Q_PER_VEHICLE, 3)
            est.begin_block(odo)
            est.gps_fixes(_events(rng, 64, False))
            est.advance(T)
            out.append((_state(est), est.track.array.copy()))
    finally:
        ck.set_threads(None)
        ck.set_twin_mode(None)
    _assert_same(out[0][0], out[1][0])
    assert np.array_equal(out[0][1], out[1][1])
