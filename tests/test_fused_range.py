"""The one-call range event, uplink, reply and transmission equal the per-call arithmetic
they replaced, bit for bit (``np.array_equal`` on every state array).

The references below are the former Python paths, built from the public per-call pieces
(:func:`~estimators.ekf.range_measurement`, :func:`~estimators.ekf.range_row`,
:func:`~estimators.ekf.joseph_update`, ``MessageLayout.decode(encode(.))``, the step
kernels): Alg2's ``update_range``, its ``make_message`` and uplink round trip,
``reply_to_sender`` and ``on_tx``. Each is run on a copy of an estimator at every event
of a few simulated slots (B = 1 and B > 1, GPS fixes, lost ranges, absolute messages), and
on events without a message.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from coopnav_env import World, preset
from coopnav_env.runner import estimator_from_config
from estimators import alg2_slam_ekf as alg2
from estimators import base, exchange
from estimators.alg2_slam_ekf import FLAG_ABSOLUTE
from estimators.cona import CONA_REPLY
from estimators.ekf import joseph_update, range_measurement, range_row
from estimators.events import GpsEvent, RangeEvent, TxEvent
from estimators.models import f64, wrap

# the kernel makes the update (linear ranges, the EKF's update) / it stops before it
FUSED = ["alg2", "alg2_fej", "alg2_fej_smw"]
SPLIT = ["alg2_inv", "alg2_fej_so"]


def _rows(a, s):
    return a[np.arange(len(s)), s]


def ref_make_message(est, tx):
    s = tx.sender
    m = _rows(est.mean, s)
    absolute = _rows(est.absolute, s)
    cov = np.where(absolute[:, None, None], _rows(est.cov, s), _rows(est.rekf_P, s))
    return {"id": s, "time": np.full(est.B, tx.time), "x": m[:, 0], "y": m[:, 1],
            "theta": wrap(m[:, 2]), "cov": cov, "jac": _rows(est.rekf_d, s),
            "flags": np.where(absolute, FLAG_ABSOLUTE, 0)}


def ref_uplink(est, tx):
    msg = ref_make_message(est, tx)
    if not est.quantize:
        return {k: np.array(v, float) for k, v in msg.items()}
    return est.uplink.decode(est.uplink.encode(msg))


def ref_on_tx(est, tx):
    s = tx.sender
    est._tx = {"index": tx.index, "sender": s.copy(), "mean": _rows(est.mean, s),
               "cov": _rows(est.cov, s)}
    est._fix_since_tx[np.arange(est.B), s] = False
    if est.uplink is not None:
        est.bytes_sent += tx.active * est.uplink.size


def ref_reply(est, ev, mean_tx, cov_tx, ok):
    s = ev.sender
    ok = ok & ~_rows(est._fix_since_tx, s)
    mean_tx = np.array(mean_tx, float, copy=True)
    cov_tx = np.array(cov_tx, float, copy=True)
    if est.downlink is not None:
        est.bytes_sent += ok * est.downlink.size
        if est.quantize and ok.any():
            have = est.downlink.names
            full = {"id": s, "x": mean_tx[:, 0], "y": mean_tx[:, 1],
                    "theta": wrap(mean_tx[:, 2]), "cov": cov_tx, "time": np.full(est.B, ev.time),
                    "flags": np.zeros(est.B, np.int64)}
            lay = est.downlink
            msg = lay.decode(lay.encode({k: full[k] for k in have}))
            for i, f in enumerate(("x", "y")):
                if f in have:
                    mean_tx[:, i] = msg[f]
            if "theta" in have:
                mean_tx[:, 2] += wrap(msg["theta"] - mean_tx[:, 2])
            if "cov" in have:
                cov_tx = msg["cov"]
    B, odo = est.B, est.odo
    new_mean, d, S, (newP,) = odo.window_unchecked(
        mean_tx.reshape(B, 1, 3), ev.tx_index, est.k, est.q, (f64(cov_tx).reshape(B, 1, 3, 3),),
        odo.vehicles(s))
    exchange.put_vehicle_kernel(ok, s, new_mean[:, 0], newP[:, 0], est.mean, est.cov)
    return {"ok": ok, "mean_tx": mean_tx, "cov_tx": cov_tx, "d": d[:, 0], "S": S[:, 0]}


def ref_update_range(est, ev, valid):
    """Alg2's range update as it was: one call per step of the algorithm."""
    B, N = est.B, est.N
    s = ev.sender
    lever = est.cauv_lever(ev)
    x_p, P_p, step = est._sekf_predict(s, ev.message)
    xr = x_p.reshape(B, N, 3)
    x0, xs = xr[:, 0], _rows(xr, s)
    h, Ha, Hb = range_measurement(x0[:, :2], x0[:, 2], lever, xs[:, :2], xs[:, 2], None)
    H = range_row(s, Ha, Hb, 3 * N, 3)
    corr, R = est.ranges.terms(ev, P_p, s, h, Ha)
    y = (ev.z - h if corr is None else ev.z - h - corr)[:, None]
    if type(est)._joint_update is base.Estimator._joint_update:
        x_new, P_new, res = joseph_update(x_p, P_p, H, y, R, mask=valid, gate=est.gate)
    else:
        x_new, P_new, res = est._joint_update(x_p, P_p, H, y, R, valid)
    ok = res.applied
    est.rejected += valid & ~ok
    est.updates += ok
    if not ok.any():
        return
    est._keep_first(ok, step, ev, lever)
    sent, Ps = np.empty((B, 3)), np.empty((B, 3, 3))
    alg2._sekf_accept_kernel(ok, x_new, P_new, s, est._tx["mean"], est.x, est.P, sent, Ps)
    rep = ref_reply(est, ev, sent, Ps, ok)
    alg2._restart_rekf_kernel(rep["ok"], s, rep["mean_tx"], rep["d"], rep["S"], est.anchor,
                              est.table, est.rekf_d, est.rekf_P, est.absolute)
    alg2._commit_cauv_kernel(ok, est.x, est.P, est.mean, est.cov, est.anchor, est.rekf_P,
                             est.rekf_d)


def _assert_same_state(a, b):
    va, vb = vars(a), vars(b)
    assert va.keys() == vb.keys()
    for k in va:
        x, y = va[k], vb[k]
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), k
        elif isinstance(x, dict) and k == "_tx":
            for f in x:
                assert np.array_equal(x[f], y[f]), f"_tx[{f!r}]"


def _assert_same_message(got, want):
    assert list(got) == list(want)
    for k in want:
        assert np.array_equal(got[k], want[k]), k


def _drive(name, B, seed, quantize=True, slots=10, **scenario):
    """Run ``slots`` slots, checking every Tx, range and message against the references."""
    cfg = preset("paper_table1", n_auvs=4, duration=5.0 * slots + 5.0,
                 acoustic__quantize=quantize, acoustic__packet_loss=0.3, **scenario)
    world = World(cfg, seeds=list(range(seed, seed + B)))
    est = estimator_from_config(name, cfg)
    est.reset(*world.reset())
    seen = {"tx": 0, "range": 0, "applied": 0, "absolute": 0}
    for _ in range(slots):
        block = world.step_slot()
        est.begin_block(block.odometry())
        pending = None
        for ev in block.events:
            if type(ev) is GpsEvent:
                est.advance(ev.index, runs=ev.mask.any(axis=1))
                est.on_gps(ev)
            elif type(ev) is TxEvent:
                est.advance(ev.index)
                ref = copy.deepcopy(est)
                ref_on_tx(ref, ev)
                est.on_tx(ev)
                _assert_same_state(est, ref)
                pending = est.uplink_message(ev)
                _assert_same_message(pending, ref_uplink(ref, ev))
                _assert_same_message(est.make_message(ev), ref_make_message(ref, ev))
                seen["tx"] += 1
                seen["absolute"] += int((pending["flags"] & FLAG_ABSOLUTE).sum())
            elif type(ev) is RangeEvent:
                est.advance(ev.index)
                valid = np.asarray(ev.valid, bool)
                if pending is None or not valid.any():
                    continue
                for msg in (pending, None):  # the uplink, and a range without a message
                    rev = copy.copy(ev)
                    rev.message = msg
                    ref = copy.deepcopy(est)
                    ref_update_range(ref, rev, valid)
                    trial = copy.deepcopy(est) if msg is None else est
                    trial.update_range(rev, valid)
                    _assert_same_state(trial, ref)
                seen["range"] += 1
                seen["applied"] += int(est.updates.sum())
        est.advance(block.odometry().T)
    return seen


@pytest.mark.parametrize("name", FUSED + SPLIT)
@pytest.mark.parametrize("B", [1, 5])
def test_the_range_event_equals_the_per_call_path(name, B):
    seen = _drive(name, B, 3, gps__schedule="random_every", gps__interval=10.0)
    assert seen["tx"] >= 4 and seen["range"] >= 3 and seen["applied"] > 0 and seen["absolute"]
    est = estimator_from_config(name, preset("paper_table1", n_auvs=4))
    assert est._fused_range == (name in FUSED)


def test_absolute_messages_and_unquantized_runs_are_covered():
    seen = _drive("alg2", 4, 11, slots=12, gps__schedule="random_every", gps__interval=15.0)
    assert seen["absolute"] > 0  # FAUVs surfaced: absolute messages went through the kernel
    assert _drive("alg2", 3, 5, quantize=False)["range"] >= 3


def test_reply_of_a_partial_layout_equals_the_dict_path():
    """A position-only downlink (CONA_modified's): only x and y pass through the bytes."""
    cfg = preset("paper_table1", n_auvs=3, duration=60.0)
    world = World(cfg, seeds=[1, 2, 3])
    est = estimator_from_config("alg1", cfg)
    est.reset(*world.reset())
    block = world.step_slot()
    est.begin_block(block.odometry())
    ev = next(e for e in block.events if type(e) is RangeEvent)
    tx = next(e for e in block.events if type(e) is TxEvent)
    est.advance(tx.index)
    est.on_tx(tx)
    est.advance(ev.index)
    rng = np.random.default_rng(0)
    mean_tx = est._tx["mean"] + rng.normal(0, 0.3, (3, 3))
    cov_tx = est._tx["cov"] * 1.7
    for layout in (est.downlink, CONA_REPLY):
        a, b = copy.deepcopy(est), copy.deepcopy(est)
        a.downlink = b.downlink = layout
        got = a.reply_to_sender(ev, mean_tx, cov_tx, np.array([True, False, True]))
        want = ref_reply(b, ev, mean_tx, cov_tx, np.array([True, False, True]))
        for k in want:
            assert np.array_equal(got[k], want[k]), (layout.name, k)
        _assert_same_state(a, b)


def test_a_value_the_encoding_refuses_is_named():
    cfg = preset("paper_table1", n_auvs=3, duration=60.0)
    world = World(cfg, seeds=[1, 2])
    est = estimator_from_config("alg2", cfg)
    est.reset(*world.reset())
    block = world.step_slot()
    est.begin_block(block.odometry())
    tx = next(e for e in block.events if type(e) is TxEvent)
    est.advance(tx.index)
    est.mean[:, :, 0] = math.nan
    with pytest.raises(ValueError, match="message field 'x' must be finite"):
        est.uplink_message(tx)
    assert np.isnan(f64(est.make_message(tx)["x"])).all()  # unquantized: delivered as given


def test_a_layout_with_a_field_the_kernel_cannot_fill_is_refused_by_name():
    from estimators.messages import MessageLayout

    odd = MessageLayout("odd_reply", (("id", "id"), ("x", "pos"), ("speed", "pos")))
    with pytest.raises(ValueError, match=r"alg1's reply: message 'odd_reply' has fields it "
                                         r"does not fill: \['speed'\]"):
        odd.sources(exchange.REPLY_NAMES, "alg1's reply")
