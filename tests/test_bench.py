"""`coopnav bench --json`: every documented figure is measured and printed."""

from __future__ import annotations

import json

from coopnav_env.bench import filterpy_table1_run
from coopnav_env.cli import main

KEYS = {"table1_s", "filterpy_table1_s_extrapolated", "env_steps_per_s", "mpe_steps_per_s",
        "vector_env_steps_per_s", "ppo_env_time_fraction"}


def test_bench_json_has_every_figure(capsys, tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", "--out", str(out)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert KEYS <= set(r)
    assert r["table1_s"] > 0 and r["filterpy_table1_s_extrapolated"] > 0
    assert r["env_steps_per_s"] > 0
    assert set(r["vector_env_steps_per_s"]) == {"1", "4", "8"}
    assert all(v > 0 for v in r["vector_env_steps_per_s"].values())
    assert r["mpe_steps_per_s"] is None or r["mpe_steps_per_s"] > 0
    assert r["ppo_env_time_fraction"] is None or 0 < r["ppo_env_time_fraction"] < 1
    assert json.loads(out.read_text())["machine"]["cpus"] >= 1
    if r["ppo_env_time_fraction"] is not None:
        d = r["details"]
        fl = d["noise_floor"]
        assert fl["draws_per_copy_step"] == 50 * 4 * 3  # sub-steps x AUVs x 3 odometry components
        assert fl["draws_us_per_copy_step"] > 0 and fl["chain_us_per_copy_step"] > 0
        assert abs(fl["us_per_copy_step"] - fl["draws_us_per_copy_step"]
                   - fl["chain_us_per_copy_step"]) < 1e-9
        # the floor counts part of the env's work only: below the measured share
        assert 0 < fl["ppo_env_time_fraction_floor"] < r["ppo_env_time_fraction"]
        assert d["ppo"]["env_us_per_step"] > fl["us_per_copy_step"]


def test_filterpy_baseline_is_a_real_filter():
    # the baseline loop cooperates (Alg1) and beats its own dead reckoning on average
    alg1 = sum(filterpy_table1_run(s, "alg1", duration=150.0) for s in range(3))
    pred = sum(filterpy_table1_run(s, "prediction", duration=150.0) for s in range(3))
    assert alg1 < pred
