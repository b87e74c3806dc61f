"""MRCLAM replay: recordings -> odometry blocks + range events -> estimators -> scores.

Synthetic recordings (written to tmp_path in the MRCLAM format, with
ground truth that is exactly consistent with the commanded odometry) check the
plumbing; the real Dataset 6 (``COOPNAV_MRCLAM_DIR``, default
/work/shared/data/mrclam/MRCLAM_Dataset6) checks that Alg2 beats dead
reckoning on recorded data.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from coopnav_env.cli import main
from coopnav_env.replay.driver import (
    ReplaySettings,
    _hold_average,
    default_estimators,
    prepare,
    replay,
    replay_dataset,
    result_key,
)
from coopnav_env.replay.mrclam import load_mrclam
from estimators import available, make_estimator
from estimators.base import POSE_COV_REPLY, POSE_COV_UPLINK, Estimator
from estimators.ekf import joseph_update, range_measurement

DS6 = Path(os.environ.get("COOPNAV_MRCLAM_DIR", "/work/shared/data/mrclam/MRCLAM_Dataset6"))
needs_ds6 = pytest.mark.skipif(not (DS6 / "Barcodes.dat").is_file(),
                               reason=f"MRCLAM Dataset 6 not found at {DS6} "
                                      f"(set COOPNAV_MRCLAM_DIR to its folder)")

T_UNIX = 1.2e9  # synthetic recordings use Unix-like timestamps, as MRCLAM does
BARCODES = {1: 5, 2: 14, 3: 41, 6: 63}  # subject -> barcode (6 is a landmark)
HDR = "# synthetic MRCLAM-format file for coopnav tests\n"


# --------------------------------------------------------------------------
# a synthetic recording in the MRCLAM format
# --------------------------------------------------------------------------
def _commands(k: int, duration: float):
    """Robot k's commands: v, w constant, w flips sign half way; start moving at t = 1 s."""
    v = 0.08 + 0.02 * k
    w = 0.15 * (-1) ** k

    def cmd(t):
        return v, (w if t < duration / 2 else -w)
    return cmd


_STARTS = {1: (0.0, 0.0, 0.0), 2: (3.0, 0.0, np.pi / 2), 3: (0.0, 3.0, np.pi)}


def _simulate(k: int, duration: float, turn_bias: float):
    """Truth (fine Euler, 1 ms) under zero-order-hold commands logged every 15 ms."""
    cmd = _commands(k, duration)
    t_odo = np.arange(1.0 + 0.004 * k, duration, 0.015)
    odo = np.array([(t, *cmd(t)) for t in t_odo])
    h = 1e-3
    tf = np.arange(0.0, duration + h / 2, h)
    idx = np.searchsorted(t_odo, tf, side="right") - 1
    v = np.where(idx >= 0, odo[np.maximum(idx, 0), 1], 0.0)
    w = np.where(idx >= 0, odo[np.maximum(idx, 0), 2], 0.0)
    x0, y0, th0 = _STARTS[k]
    th = th0 + np.concatenate([[0.0], np.cumsum(w[:-1] * h)])
    x = x0 + np.concatenate([[0.0], np.cumsum(v[:-1] * np.cos(th[:-1]) * h)])
    y = y0 + np.concatenate([[0.0], np.cumsum(v[:-1] * np.sin(th[:-1]) * h)])
    rec = odo.copy()
    rec[:, 2] += turn_bias  # what the robot *logs* (the truth moved with the unbiased command)
    return tf, np.stack([x, y, th], -1), rec


def write_dataset(root: Path, duration: float = 60.0, turn_bias: dict | None = None,
                  truth_end: dict | None = None, pairs=((1, 2), (2, 1), (1, 3), (3, 1), (2, 3)),
                  range_every: float = 0.5) -> Path:
    """Write a 3-robot MRCLAM-format folder; return it. Ranges are exact (mm)."""
    root.mkdir(parents=True, exist_ok=True)
    turn_bias = turn_bias or {}
    truth_end = truth_end or {}
    (root / "Barcodes.dat").write_text(
        HDR + "".join(f"  {s} \t {b}\n" for s, b in BARCODES.items()))
    (root / "Landmark_Groundtruth.dat").write_text(HDR + "  6 \t 1.0 \t 1.0 \t 0.001 \t 0.001\n")
    sims = {k: _simulate(k, duration, turn_bias.get(k, 0.0)) for k in (1, 2, 3)}
    for k, (tf, pose, odo) in sims.items():
        keep = np.arange(0, tf.size, 10)  # Vicon at 100 Hz
        keep = keep[tf[keep] <= truth_end.get(k, duration)]
        gt = np.column_stack([T_UNIX + tf[keep], pose[keep]])
        np.savetxt(root / f"Robot{k}_Groundtruth.dat", gt, fmt="%.3f %.8f %.8f %.8f",
                   header=HDR.strip("# \n"))
        o = np.column_stack([T_UNIX + odo[:, 0], odo[:, 1:]])
        np.savetxt(root / f"Robot{k}_Odometry.dat", o, fmt="%.3f %.6f %.6f",
                   header=HDR.strip("# \n"))
    rows = {k: [] for k in (1, 2, 3)}
    for obs, tgt in pairs:
        for t in np.arange(2.013 + 0.07 * obs + 0.011 * tgt, duration - 1, range_every):
            i = int(round(t / 1e-3))
            d = np.hypot(*(sims[obs][1][i, :2] - sims[tgt][1][i, :2]))
            rows[obs].append((T_UNIX + t, BARCODES[tgt], d, 0.1))
    rows[1].append((T_UNIX + 5.5, 63, 2.0, 0.0))  # a landmark: ignored
    rows[2].append((T_UNIX + 6.5, 99, 2.0, 0.0))  # an unknown barcode: dropped, counted
    for k, r in rows.items():
        r.sort()
        np.savetxt(root / f"Robot{k}_Measurement.dat", np.array(r), fmt="%.3f %d %.4f %.3f",
                   header=HDR.strip("# \n"))
    return root


@pytest.fixture(scope="module")
def synth(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("mrclam") / "Synthetic_Dataset")


class Recorder(Estimator):
    """Dead reckoning that records every range event and message it receives."""

    name = "recorder"
    uplink = POSE_COV_UPLINK

    def _reset_extra(self) -> None:
        self.seen = []

    def on_range(self, ev) -> None:
        m = ev.message
        self.seen.append(dict(time=ev.time, index=ev.index, tx_index=ev.tx_index,
                              tx_lag=ev.tx_lag, rx_lag=float(ev.rx_lag[0]),
                              sender=int(ev.sender[0]), z=float(ev.z[0]), r_var=ev.r_var,
                              msg=(float(m["x"][0]), float(m["y"][0])),
                              sender_mean=self.mean[0, ev.sender[0], :2].copy()))


class RangeEkf(Estimator):
    """A minimal Alg1-style update (CAUV + sender, no cross-covariance), for plumbing tests."""

    name = "test_range_ekf"
    uplink = POSE_COV_UPLINK
    downlink = POSE_COV_REPLY

    def on_range(self, ev) -> None:
        m = ev.message
        pc, Pc = self.mean[:, 0], self.cov[:, 0]
        pf = np.stack([m["x"], m["y"], m["theta"]], -1)
        x = np.concatenate([pc, pf], -1)
        P = np.zeros((self.B, 6, 6))
        P[:, :3, :3] = Pc
        P[:, 3:, 3:] = m["cov"]
        h, Ha, Hb = range_measurement(pc[:, :2], pc[:, 2], None, pf[:, :2], pf[:, 2], None)
        H = np.concatenate([Ha, Hb], -1)[:, None, :]
        x2, P2, r = joseph_update(x, P, H, (ev.z - h)[:, None], np.array([[ev.r_var]]),
                                  mask=ev.valid, gate=self.gate)
        self.mean[:, 0] = x2[:, :3]
        self.cov[:, 0] = P2[:, :3, :3]
        self.reply_to_sender(ev, x2[:, 3:], P2[:, 3:, 3:], r.applied)
        self.updates += r.applied
        self.rejected += ev.valid & ~r.applied


def _factories(**classes):
    return {name: (lambda cls=cls, **kw: cls(**kw)) for name, cls in classes.items()}


# --------------------------------------------------------------------------
# odometry
# --------------------------------------------------------------------------
def test_hold_average_is_the_exact_bin_mean_of_the_held_commands():
    odo = np.array([[0.05, 1.0, 0.5], [0.25, 3.0, -0.5], [0.30, 0.0, 0.0]])
    times = np.arange(5) * 0.1
    u = _hold_average(odo, odo[:, 0], times, 0.1)
    # [0, .1): 0 before the first command, then 1 for 0.05 s -> 0.5
    np.testing.assert_allclose(u[:, 0], [0.5, 1.0, 2.0, 0.0, 0.0])
    np.testing.assert_allclose(u[:, 1], [0.25, 0.5, 0.0, 0.0, 0.0])


def test_dead_reckoning_follows_consistent_odometry(synth):
    ds = load_mrclam(synth)
    inp = prepare(ds, 1)
    assert inp.u[:, :, 1].max() == 0.0  # unicycle controls: vy = 0
    res = replay(inp, ["prediction"])
    sc = res.scores["prediction"]
    # truth and log agree exactly: only the 0.1 s Euler grid separates them
    assert np.all(sc.mean_error < 0.02), sc.mean_error
    assert np.all(sc.scored_seconds > 50)
    # a wrong mapping of (v, w) would not stay within 2 cm: make sure the test can fail
    inp.u[..., 2] *= 1.05
    assert replay(inp, ["prediction"]).scores["prediction"].mean_error.max() > 0.05


def test_replay_is_deterministic(synth):
    ds = load_mrclam(synth)
    a = replay(prepare(ds, 2), _factories(r=RangeEkf)).scores["r"].traj
    b = replay(prepare(ds, 2), _factories(r=RangeEkf)).scores["r"].traj
    assert np.array_equal(a, b)


# --------------------------------------------------------------------------
# ranges -> events
# --------------------------------------------------------------------------
def _run_recorder(ds, cauv, settings=None):
    inp = prepare(ds, cauv, settings)
    holder = {}

    def factory(**kw):
        holder["est"] = Recorder(**kw)
        return holder["est"]
    replay(inp, {"rec": factory})
    return inp, holder["est"].seen


def test_range_events_pair_the_cauv_with_a_fauv(synth):
    ds = load_mrclam(synth)
    for cauv in (1, 2, 3):
        inp, seen = _run_recorder(ds, cauv)
        assert inp.subjects[0] == cauv and sorted(inp.subjects) == [1, 2, 3]
        rr = ds.robot_ranges()
        involved = (rr["observer"] == cauv) | (rr["target"] == cauv)
        assert len(seen) == int(involved.sum()) == inp.stats["used"]
        assert inp.stats["fauv_fauv_dropped"] == int((~involved).sum()) > 0
        for s in seen:
            assert s["index"] == s["tx_index"] and s["tx_lag"] == 0.0 and s["rx_lag"] == 0.0
            assert s["r_var"] == pytest.approx(0.17 ** 2)
            assert 1 <= s["sender"] <= 2
            # the message is the FAUV's own belief (quantized to 1 cm)
            np.testing.assert_allclose(s["msg"], s["sender_mean"], atol=0.006)
            # the recorded range is the CAUV-FAUV distance at the snapped step
            k = int(round(s["time"] / inp.settings.dt))
            tr = inp.truth[k]
            d = np.hypot(*(tr[0, :2] - tr[s["sender"], :2]))
            assert s["z"] == pytest.approx(d, abs=0.015)


def test_direction_selects_who_measured(synth):
    ds = load_mrclam(synth)
    rr = ds.robot_ranges()
    n_by = int(np.sum(rr["observer"] == 1))
    n_of = int(np.sum(rr["target"] == 1))
    _, by = _run_recorder(ds, 1, ReplaySettings(direction="cauv"))
    _, of = _run_recorder(ds, 1, ReplaySettings(direction="fauv"))
    _, both = _run_recorder(ds, 1)
    assert (len(by), len(of), len(both)) == (n_by, n_of, n_by + n_of)


def test_slot_thins_ranges_to_one_per_slot(synth):
    ds = load_mrclam(synth)
    inp, seen = _run_recorder(ds, 1, ReplaySettings(slot=5.0))
    t = np.array([s["time"] for s in seen])
    slots = np.floor(inp.ranges["time"] / 5.0)
    assert len(seen) == len(np.unique(slots)) == inp.stats["used"]
    assert 10 <= len(seen) <= 12  # ~57 s of ranges -> one per 5 s slot
    assert np.all(np.diff(t) > 0)
    inp, seen = _run_recorder(ds, 1, ReplaySettings(slot=5.0, schedule="round_robin"))
    slots = np.floor(inp.ranges["time"] / 5.0).astype(int)
    np.testing.assert_array_equal(inp.ranges["sender"], 1 + slots % 2)


def test_cooperative_update_reduces_a_biased_cauv_drift(tmp_path):
    root = write_dataset(tmp_path / "biased", turn_bias={1: 0.03})
    ds = load_mrclam(root)
    res = replay(prepare(ds, 1), {"prediction": lambda **kw: make_estimator("prediction", **kw),
                                  "r": lambda **kw: RangeEkf(**kw)})
    dr, co = res.scores["prediction"], res.scores["r"]
    assert dr.mean_error[0] > 0.3  # the biased gyro log drifts
    assert co.mean_error[0] < 0.7 * dr.mean_error[0]  # measured: 0.49 m vs 0.97 m
    assert co.updates > 100 and co.bytes_sent > 0


@pytest.mark.skipif("alg2" not in available(),
                    reason="alg2 is not registered on this branch (estimators branch not merged)")
def test_alg2_reduces_a_biased_cauv_drift(tmp_path):
    root = write_dataset(tmp_path / "biased", turn_bias={1: 0.03})
    res = replay(prepare(load_mrclam(root), 1), ["prediction", "alg2"])
    assert res.scores["alg2"].mean_error[0] < 0.7 * res.scores["prediction"].mean_error[0]


# --------------------------------------------------------------------------
# ground truth windows, missing files
# --------------------------------------------------------------------------
def test_scoring_only_where_truth_exists(tmp_path):
    root = write_dataset(tmp_path / "short", truth_end={3: 40.0})
    ds = load_mrclam(root)
    inp = prepare(ds, 1)  # default: ends at the last common truth time
    assert inp.K * inp.settings.dt == pytest.approx(40.0, abs=0.11)
    long = prepare(ds, 1, ReplaySettings(duration=59.0))
    sc = replay(long, ["prediction"]).scores["prediction"]
    v3 = long.subjects.index(3)
    assert sc.scored_seconds[v3] == pytest.approx(40.1, abs=0.11)
    assert sc.scored_seconds[0] == pytest.approx(59.1, abs=0.11)
    assert np.all(np.isfinite(sc.mean_error)) and np.all(np.isfinite(sc.nees))


def test_truth_gap_is_not_scored(tmp_path):
    root = write_dataset(tmp_path / "gap")
    p = root / "Robot2_Groundtruth.dat"
    lines = p.read_text().splitlines(keepends=True)
    kept = [ln for ln in lines if ln.startswith("#")
            or not 20.0 < float(ln.split()[0]) - T_UNIX < 25.0]
    p.write_text("".join(kept))
    inp = prepare(load_mrclam(root), 1)
    v2 = inp.subjects.index(2)
    gap = (inp.times > 20.05) & (inp.times < 24.95)
    assert not inp.truth_ok[gap, v2].any() and inp.truth_ok[~gap, v2].all()


def test_missing_robot_file_is_reported_not_fatal(tmp_path, capsys):
    root = write_dataset(tmp_path / "Missing")
    (root / "Robot3_Odometry.dat").unlink()
    rc = main(["replay", "mrclam", str(root), "--json", "--estimator", "dead_reckoning"])
    assert rc == 0
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["skipped_robots"] == [3]
    assert any("robot 3 skipped" in w and "Robot3_Odometry.dat" in w for w in doc["warnings"])
    assert "robot 3 skipped" in out.err
    assert doc["cauv_info"]["1"]["fauvs"] == [2]
    rc = main(["replay", "mrclam", str(root), "--cauv", "3", "--quiet"])
    assert rc == 2
    assert "skipped" in capsys.readouterr().err


# --------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------
def test_cli_json_schema_and_out(synth, tmp_path, capsys):
    out = tmp_path / "res"
    rc = main(["replay", "mrclam", str(synth), "--cauv", "all", "--json", "--quiet",
               "--out", str(out), "--slot", "2"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["dataset"] == "Synthetic_Dataset"
    assert set(doc["robots"]) == {"1", "2", "3"}
    for cauv, entry in doc["robots"].items():
        assert set(entry) == {result_key(n) for n in default_estimators()}
        dr = entry["dead_reckoning"]
        assert isinstance(dr["mean_error_m"], float) and dr["mean_error_m"] < 0.02
        assert set(dr["per_robot"]) == {"1", "2", "3"}
        assert dr["per_robot"][cauv]["mean_error_m"] == dr["mean_error_m"]
    assert json.loads((out / "replay.json").read_text())["robots"] == doc["robots"]
    npz = np.load(out / "trajectories_cauv2.npz")
    assert list(npz["subjects"]) == [2, 1, 3]
    assert npz["est_dead_reckoning"].shape == npz["truth"].shape


def test_cli_bad_arguments(synth, capsys):
    assert main(["replay", "mrclam", str(synth), "--cauv", "7", "--quiet"]) == 2
    assert "--cauv must be robot numbers among [1, 2, 3]" in capsys.readouterr().err
    assert main(["replay", "mrclam", str(synth), "--estimator", "nope", "--quiet"]) == 2
    assert "--estimator must be among" in capsys.readouterr().err
    assert main(["replay", "mrclam", str(synth / "nowhere")]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert main(["replay", "mrclam", str(synth), "--start", "100", "--quiet"]) == 2
    assert "start=100" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", "mrclam", str(synth), "--slot", "-1"])


@pytest.mark.parametrize("field,value,match", [
    ("dt", 0.0, r"dt must be a finite number in \(0, 1\]"), ("slot", 0.01, "slot must be >= dt"),
    ("schedule", "tdma", "schedule must be one of first, round_robin"),
    ("direction", "up", "direction must be one of both, cauv, fauv"),
    ("gate_prob", 1.5, "gate_prob must be in"), ("q_density", (1, 2), "q_density must be 3"),
    ("range_std", -1.0, r"range_std must be a finite number in \(0, 100\]"),
    ("block_steps", 0, "block_steps must be"),
])
def test_settings_validation(field, value, match):
    with pytest.raises(ValueError, match=match):
        ReplaySettings(**{field: value})


# --------------------------------------------------------------------------
# Dataset 6
# --------------------------------------------------------------------------
@needs_ds6
def test_ds6_dead_reckoning_replay():
    ds = load_mrclam(DS6)
    inp = prepare(ds, 1)
    assert inp.K * inp.settings.dt == pytest.approx(771.9, abs=0.2)  # robot 1's truth ends
    assert inp.stats["used"] == inp.stats["cauv_measured_fauv"] + inp.stats["fauv_measured_cauv"]
    sc = replay(inp, ["prediction"]).scores["prediction"]
    # commanded odometry drifts by metres over 13 min (README: ~6 % of distance travelled)
    assert np.all((sc.mean_error > 0.3) & (sc.mean_error < 10.0))
    assert np.all(np.isfinite(sc.nees))


@needs_ds6
@pytest.mark.skipif("alg2" not in available(),
                    reason="alg2 is not registered on this branch; it comes with the "
                           "estimators branch (run this test after merging)")
def test_ds6_alg2_beats_dead_reckoning_on_a_slice():
    """200-300 s of Dataset 6, every robot as the CAUV in turn, all CAUV-FAUV ranges."""
    ds = load_mrclam(DS6)
    s = ReplaySettings(start=200.0, duration=100.0)
    doc, _ = replay_dataset(ds, ds.subjects, ["prediction", "alg2"], s)
    dr = np.array([doc["robots"][str(c)]["dead_reckoning"]["mean_error_m"]
                   for c in ds.subjects])
    a2 = np.array([doc["robots"][str(c)]["alg2"]["mean_error_m"] for c in ds.subjects])
    assert a2.mean() < dr.mean(), (a2, dr)
    assert a2.mean() < 0.8 * dr.mean(), (a2, dr)
