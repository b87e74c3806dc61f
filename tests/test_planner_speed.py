"""benchmarks/planner_speed.py, benchmarks/planner_ladder.py and ``coopnav bench --planner``:
measured figures, refused bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from coopnav_env.cli import main

ROOT = Path(__file__).resolve().parents[1]
SPEED = ROOT / "benchmarks" / "planner_speed.py"
LADDER = ROOT / "benchmarks" / "planner_ladder.py"


def _run(script: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                          cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin",
                                         "MPLBACKEND": "Agg"})


def test_speed_against_itself_pairs_identical_episodes(tmp_path):
    """This tree as its own baseline: both sides are timed (ms > 0) and, each in its own
    process and batch, play bit-identical episodes (a paired change of exactly 0)."""
    out = tmp_path / "speed.json"
    r = _run(SPEED, "--tasks", "coopnav/Paper-v1", "--policies", "planner", "--episodes",
             "2", "--mission-time", "30", "--baseline-dir", str(ROOT), "--threads", "1",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    (row,) = doc["rows"]
    assert row["ms_old"] > 0 and row["ms_new"] > 0
    assert row["speedup"] == pytest.approx(row["ms_old"] / row["ms_new"])
    assert row["cpu_ms_old"] > 0 and row["cpu_speedup"] > 0
    assert row["per_episode_old"] == row["per_episode_new"] and row["change_pct"] == 0.0
    assert "| coopnav/Paper-v1 | planner |" in r.stdout


@pytest.mark.parametrize(("script", "args", "message"), [
    (SPEED, ["--episodes", "0"], "--episodes and --threads must be >= 1"),
    (LADDER, ["--seed", str(10**9 - 5), "--episodes", "10"], "training seeds"),
    (LADDER, ["--variant", "rh5"], "--variant must be NAME:KEY=VALUE")])
def test_bad_input_is_one_clear_error(script, args, message):
    r = _run(script, *args)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_ladder_pairs_variants_on_the_same_episodes(capsys):
    import runpy

    mod = runpy.run_path(str(LADDER), run_name="ladder")
    assert mod["parse_variant"]("rh:range_horizon=5,search=joint") == \
        ("rh", {"range_horizon": 5, "search": "joint"})
    doc = mod["ladder"]("coopnav/Paper-v1", 2, 0, 2, {"same": {}}, mission_time=30.0)
    rows = doc["rows"]
    assert rows["same"]["per_episode"] == rows["planner"]["per_episode"]
    assert rows["same"]["vs_planner_pct"][0] == 0.0
    assert set(rows) == {"greedy", "planner", "same"}


def test_bench_planner_section(capsys, tmp_path):
    from coopnav_env.tasks import task_ids

    out = tmp_path / "b.json"
    assert main(["bench", "--planner", "--quick", "--json", "--out", str(out)]) == 0
    r = json.loads(capsys.readouterr().out)
    assert {(x["task"], x["policy"]) for x in r["rows"]} == \
        {(t, p) for t in task_ids() for p in ("planner", "privileged")}
    assert all(x["decision_ms"] > 0 for x in r["rows"])
    assert json.loads(out.read_text())["rows"] == r["rows"]
    assert main(["bench", "--planner", "--quick"]) == 0
    assert "ms per decision" in capsys.readouterr().out
