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


def test_bench_docs_writes_its_printout_between_the_markers(capsys, tmp_path):
    page = tmp_path / "speed.md"
    page.write_text("# Speed\n\nbefore\n<!-- bench-output -->\nold figures\n"
                    "<!-- /bench-output -->\nafter\n")
    assert main(["bench", "--quick", "--docs", str(page)]) == 0
    printed = capsys.readouterr().out
    text = page.read_text()
    assert "old figures" not in text
    assert text.startswith("# Speed\n\nbefore\n<!-- bench-output -->\n`coopnav bench --quick` on ")
    assert text.endswith("```\n<!-- /bench-output -->\nafter\n")
    body = text.split("```text\n", 1)[1].split("\n```", 1)[0]
    assert body.splitlines() == [ln for ln in printed.splitlines() if not ln.endswith(" ...")]
    assert "Table I (4 runs x 300 s" in body and "vector env: B = 1:" in body


def test_bench_docs_is_checked_before_any_work(capsys, tmp_path):
    page = tmp_path / "speed.md"
    page.write_text("# Speed, no markers\n")
    assert main(["bench", "--quick", "--docs", str(page)]) == 2
    err = capsys.readouterr().err
    assert "--docs" in err
    assert "has no <!-- bench-output --> ... <!-- /bench-output --> markers" in err
    assert main(["bench", "--quick", "--docs", str(tmp_path / "nope.md")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["bench", "--planner", "--docs", str(page)]) == 2
    assert page.read_text() == "# Speed, no markers\n"
