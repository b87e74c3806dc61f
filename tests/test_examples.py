"""The example scripts run end to end at small sizes (so the README's commands do not rot)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_example(name: str, *args: str, timeout: float = 300) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, str(ROOT / "examples" / name), *args], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-2000:]
    return p.stdout


def test_q_interpretation_lists_every_reading():
    out = run_example("q_interpretation.py", "--runs", "3")
    assert "(literal)" in out and "(paper_table1)" in out
    assert out.count("\n") == 7  # header + 4 readings + 2 leg lengths


def test_cona_diagnostics_reports_both_settings():
    out = run_example("cona_diagnostics.py", "--runs", "3")
    rows = [r for r in out.splitlines()[1:] if r.strip()]
    assert len(rows) == 6 and sum("well-localized" in r for r in rows) == 3
    assert all(r.rstrip().endswith("%") for r in rows if "cona" in r)


def test_fig7_distance_prints_seven_windows_per_mission():
    out = run_example("fig7_distance.py", "--runs", "2")
    errs = [ln for ln in out.splitlines() if "CAUV error" in ln]
    assert len(errs) == 2 and all(len(ln.split(":")[1].split()) == 7 for ln in errs)


def test_fixed_schedules_table():
    out = run_example("fixed_schedules.py", "--episodes", "2")
    for policy in ("round_robin", "fig7", "fig8", "periodic"):
        assert f"| {policy} |" in out


@pytest.mark.filterwarnings("ignore")
def test_compare_policies_writes_table_plot_and_json(tmp_path):
    out = run_example("compare_policies.py", "--episodes", "2", "--out", str(tmp_path))
    assert "| greedy |" in out
    assert {p.name for p in tmp_path.iterdir()} >= {"comparison.png", "results.json",
                                                    "table.md"}
    res = json.loads((tmp_path / "results.json").read_text())
    assert set(res) == {"round_robin", "fig7", "fig8", "periodic", "greedy"}
    for name, r in res.items():
        assert r["policy"] == name and r["episodes"] == 2
        assert r["mean_cauv_error_m"] > 0 and r["surfacing_seconds"] >= 0


def test_train_ppo_example_trains_and_checks_the_goal(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = run_example("train_ppo.py", "--out", str(tmp_path / "ppo"), "--timesteps", "3000",
                      "--episodes", "2")
    assert (tmp_path / "ppo" / "model.zip").is_file()
    assert "PPO vs fig8" in out and ("goal MET" in out or "goal NOT met" in out)


def test_surfacing_bound_rows_and_monotone_surfacing():
    out = run_example("surfacing_bound.py", "--episodes", "3")
    rows = {ln[:26].strip(): ln[26:].split() for ln in out.splitlines()[1:8]}
    assert set(rows) == {"fig8", "all_surfaced", "fig7", "greedy 1x budget, 1 m",
                         "greedy 4x budget, 0.5 m", "greedy 8x budget, 0.25 m",
                         "greedy 8x budget, 0 m"}
    x = {k: float(v[2]) for k, v in rows.items()}  # surfacing time, multiples of fig8's
    assert x["fig8"] == 1.0 and x["all_surfaced"] > 10
    assert x["greedy 1x budget, 1 m"] <= 1.01 < x["greedy 4x budget, 0.5 m"] <= 4.01


def test_current_effect_table():
    out = run_example("current_effect.py", "--runs", "4", "--currents", "0", "0.1")
    rows = [ln for ln in out.splitlines() if ln.startswith("| 0")]
    assert len(rows) == 4 and all(ln.count("|") == 9 for ln in rows)
    err = {ln.split(":")[0]: [float(v) for v in ln.split("|")[2:-1]] for ln in rows
           if "error" in ln}
    assert min(err["| 0.1"]) > max(err["| 0"][3:5])  # the drift swamps Alg1/Alg2's gain
