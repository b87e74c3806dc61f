"""coopnav calibrate and coopnav replay --config: the fit, its TOML, and bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_replay import write_dataset

from coopnav_env import preset
from coopnav_env.calibration import (
    calibration_settings,
    fit_calibration,
    load_calibration,
    replay_input_from_world,
)
from coopnav_env.cli import main
from coopnav_env.config import OdometryNoise
from coopnav_env.replay.driver import effective_samples, prepare, replay
from coopnav_env.replay.mrclam import load_mrclam

DEG = math.pi / 180
#: each simulated vehicle's own speed scale error and gyro bias, and a known Q
ODO = tuple(OdometryNoise(var_vx=0.02, var_vy=0.005, var_turn=DEG ** 2, speed_scale=s, gyro_bias=b)
            for s, b in ((0.05, 0.002), (-0.03, -0.004), (0.08, 0.0), (0.0, 0.006)))
SIM = preset("paper_table1", duration=1200.0, vehicle_odometry=ODO)
#: what the calibration should find: densities = per-step variance x dt
Q_TRUE = (0.02 * 0.1, 0.005 * 0.1, DEG ** 2 * 0.1)
SMALL_FIT = ["--window", "2", "--density-windows", "2", "4", "8", "--chunk", "10"]


@pytest.fixture(scope="module")
def sim_fits():
    return [fit_calibration(replay_input_from_world(SIM, seed=s), 0.0, 1200.0) for s in range(3)]


def test_calibration_recovers_the_simulators_noise_and_biases(sim_fits):
    covered = 0
    for cal in sim_fits:
        for q, (lo, hi) in zip(Q_TRUE, cal.q_density_ci95):
            covered += lo <= q <= hi
        for (subj, r), o in zip(sorted(cal.robots.items()), ODO):
            assert abs(r.speed_scale - o.speed_scale) <= 1.96 * r.speed_scale_se, subj
            assert abs(r.gyro_bias - o.gyro_bias) <= 1.96 * r.gyro_bias_se, subj
            assert abs(r.turn_scale) <= 1.96 * r.turn_scale_se  # none in the simulator
            assert abs(r.crab_angle) <= 1.96 * r.crab_angle_se + 1e-12
        lo, hi = cal.range_std_ci95
        assert lo <= math.sqrt(SIM.acoustic.range_var) <= hi
        # the simulated range noise is white and does not grow with the distance
        assert cal.range_corr_time < 0.5 and cal.range_rel < 0.01
        for lo, hi in cal.bias_rw_ci95:  # the simulated biases are constant
            assert lo == 0.0 <= hi
    # 95 % intervals: at least 8 of the 9 (3 seeds x 3 densities) hold the truth
    assert covered >= 8


def test_calibration_toml_round_trip(tmp_path, sim_fits):
    cal = sim_fits[0]
    path = tmp_path / "cal.toml"
    path.write_text(cal.to_toml())
    got = load_calibration(path)
    assert got["replay"]["q_density"] == cal.q_density
    assert got["replay"]["range_std"] == cal.range_std
    assert got["replay"]["range_corr_time"] == cal.range_corr_time
    assert got["replay"]["start"] == cal.fit_start + cal.fit_duration
    assert got["bias"] == {"bias_std": cal.bias_prior_std, "bias_rw": cal.bias_rw}
    for subj, r in cal.robots.items():
        assert got["odometry"][subj] == (r.speed_scale, r.turn_scale, r.gyro_bias, r.crab_angle)
    s = calibration_settings(got, slot=5.0)
    assert s.q_density == cal.q_density and s.slot == 5.0 and s.bias_rw == cal.bias_rw
    assert [r[0] for r in s.odometry_correction] == sorted(cal.robots)
    # a second write of what was read gives the same file
    assert load_calibration(path) == got
    # without the odometry model the replay's controls are left as recorded
    path.write_text(cal.to_toml().replace("apply = true", "apply = false"))
    assert load_calibration(path)["odometry"] is None


def test_fit_window_is_checked():
    inp = replay_input_from_world(preset("paper_table1", duration=100.0), seed=0)
    with pytest.raises(ValueError, match="fit window"):
        fit_calibration(inp, 50.0, 80.0)
    with pytest.raises(ValueError, match="window must be a finite number"):
        fit_calibration(inp, window=-1.0)
    with pytest.raises(ValueError, match="density_windows must be at least 3"):
        fit_calibration(inp, density_windows=(5.0, 10.0))


def test_the_odometry_model_corrects_the_replay(tmp_path):
    ds = write_dataset(tmp_path / "Biased", duration=60.0, turn_bias={2: 0.02})
    inp = prepare(load_mrclam(ds), 1)
    # the whole recording: the turn rates flip half way, which separates bias and scale
    cal = fit_calibration(inp, 0.0, inp.K * inp.settings.dt, window=2.0,
                          density_windows=(2.0, 4.0, 8.0), chunk=10.0)
    assert abs(cal.robots[2].gyro_bias - 0.02) < 1e-3
    assert abs(cal.robots[1].gyro_bias) < 1e-3 and abs(cal.robots[2].turn_scale) < 0.01
    path = tmp_path / "c.toml"
    path.write_text(cal.to_toml())
    s = calibration_settings(load_calibration(path), start=0.0)
    fixed = prepare(load_mrclam(ds), 1, s)
    assert np.abs(fixed.u[:, 1, 2] - inp.u[:, 1, 2]).max() > 0.01  # robot 2's turn rate
    r = replay(fixed, ["prediction"]).scores["prediction"]
    r0 = replay(prepare(load_mrclam(ds), 1, s.__class__(start=0.0)), ["prediction"])
    assert r.mean_error[1] < 0.5 * r0.scores["prediction"].mean_error[1]


# ----------------------------------------------------------------------------- commands
def test_calibrate_and_replay_commands(tmp_path, capsys):
    ds = write_dataset(tmp_path / "Synthetic_Dataset", duration=60.0, turn_bias={3: -0.01})
    out = tmp_path / "cal" / "ds.toml"
    assert main(["calibrate", "mrclam", str(ds), "--out", str(out), "--quiet",
                 *SMALL_FIT]) == 0
    printed = capsys.readouterr().out
    assert "noise densities" in printed and "gyro bias" in printed and str(out) in printed
    cal = load_calibration(out)
    start = cal["replay"]["start"]
    assert 29.0 < start < 31.0  # the end of the first half
    assert main(["replay", "mrclam", str(ds), "--config", str(out), "--json", "--quiet",
                 "--estimator", "alg2", "alg2_bias", "cekf_inv"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["start"] == start  # scored on the half the fit did not see
    assert doc["settings"]["q_density"] == list(cal["replay"]["q_density"])
    assert len(doc["settings"]["odometry_correction"]) == 3
    entry = doc["robots"]["1"]["alg2_bias"]
    lo, hi = entry["nees_bounds_95"]
    assert lo < 3.0 < hi and entry["nees_verdict"] in ("consistent", "overconfident",
                                                       "conservative")
    for robot in entry["per_robot"].values():
        assert len(robot["nees_bounds_95"]) == 2 and robot["nees_samples_effective"] >= 1
    # the command line wins over the file
    assert main(["replay", "mrclam", str(ds), "--config", str(out), "--json", "--quiet",
                 "--estimator", "alg2", "--start", "10", "--range-std", "0.3"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["start"] == 10.0 and doc["settings"]["range_std"] == 0.3
    # the text table shows the bounds and the verdict
    assert main(["replay", "mrclam", str(ds), "--config", str(out), "--quiet",
                 "--estimator", "alg2"]) == 0
    assert "95% bounds" in capsys.readouterr().out


@pytest.mark.parametrize("text, match", [
    ("[replay]\nq_density = [1e-3, 1e-4]\n", r"\[replay\] q_density must be a list of 3"),
    ("[replay]\nrange_std = -1\n", r"\[replay\] range_std must be a finite number"),
    ("[bias]\nprior_std = [0.01, 2.0]\n", r"\[bias\] prior_std\[1\]"),
    ("[bias]\nwalk = 1\n", "unknown key 'walk' in \\[bias\\]"),
    ("[noise]\nq = 1\n", r"unknown table \[noise\]"),
    ("[odometry.robots.1]\nspeed_scale = 0.9\n", r"\[odometry.robots.1\] speed_scale"),
    ("[odometry.robots.x]\nspeed_scale = 0.1\n", "keys must be robot numbers"),
    ("[odometry]\napply = 1\n", r"\[odometry\] apply must be true or false"),
    ("not = [toml\n", "not valid TOML"),
])
def test_replay_rejects_a_bad_calibration_before_any_work(tmp_path, capsys, text, match):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / "never"
    # the dataset is not even read (a missing folder would be the next error)
    assert main(["replay", "mrclam", str(tmp_path / "nowhere"), "--config", str(bad),
                 "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "Traceback" not in err
    import re

    assert re.search(match, err), err
    assert not out.exists()


def test_calibrate_rejects_bad_input(tmp_path, capsys):
    ds = write_dataset(tmp_path / "D", duration=60.0)
    out = tmp_path / "c.toml"
    # a truncated data file: the file and line are named, nothing is written
    odo = ds / "Robot2_Odometry.dat"
    odo.write_text(odo.read_text() + "1200000050.000 0.1\n")
    assert main(["calibrate", "mrclam", str(ds), "--out", str(out), "--quiet",
                 *SMALL_FIT]) == 2
    err = capsys.readouterr().err
    assert "Robot2_Odometry.dat" in err and "expected 3 columns" in err and not out.exists()
    ds = write_dataset(tmp_path / "E", duration=60.0)
    # a fit window that does not hold the windows
    assert main(["calibrate", "mrclam", str(ds), "--out", str(out), "--quiet"]) == 2
    assert "fit window" in capsys.readouterr().err and not out.exists()
    assert main(["calibrate", "mrclam", str(ds), "--out", str(out), "--quiet",
                 "--density-windows", "2", "4"]) == 2
    assert "at least 3 lengths" in capsys.readouterr().err
    assert main(["calibrate", "mrclam", str(ds), "--out", str(tmp_path), "--quiet"]) == 2
    assert "is an existing folder" in capsys.readouterr().err


def test_correlated_ranges_count_for_less():
    """A range taken soon after the previous one of its pair gets R coth(Delta / 2 tau)."""
    inp = replay_input_from_world(preset("paper_table1", duration=60.0), seed=0)
    import dataclasses

    base = inp.range_variances()
    assert np.allclose(base, inp.settings.range_var)
    inp.settings = dataclasses.replace(inp.settings, range_corr_time=5.0, range_rel=0.01)
    R = inp.range_variances()
    z = inp.ranges["z"]
    first = {}
    for i, r in enumerate(inp.ranges):
        key = (int(r["observer"]), int(r["target"]))
        expect = inp.settings.range_var + (0.01 * z[i]) ** 2
        if key in first:
            expect /= math.tanh((r["time"] - first[key]) / 10.0)
        first[key] = r["time"]
        assert R[i] == pytest.approx(expect)
    assert R.max() > 1.5 * base.max()


def test_effective_samples():
    rng = np.random.default_rng(0)
    iid = rng.normal(size=400)
    assert 250 < effective_samples(iid) <= 400
    ar = np.zeros(400)
    for i in range(1, 400):
        ar[i] = 0.95 * ar[i - 1] + rng.normal()
    assert effective_samples(ar) < 40
    assert effective_samples(np.ones(10)) == 10 and effective_samples(np.array([np.nan])) == 1
