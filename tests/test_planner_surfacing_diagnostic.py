"""benchmarks/planner_surfacing_diagnostic.py: the planner's surfacing against greedy's."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "planner_surfacing_diagnostic.py"


@pytest.fixture(scope="module")
def diag():
    spec = importlib.util.spec_from_file_location("planner_surfacing_diagnostic", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_counts_cover_every_offer_and_repeat_bit_identically(diag):
    a = diag.diagnose("coopnav/Spread-v1", episodes=3, seed=90_000_000, batch=2,
                      mission_time=300.0)
    assert a["offers"] > 0
    assert sum(a["share"].values()) == pytest.approx(1.0)
    assert all(0.0 <= v <= 1.0 for v in a["share"].values())
    # the planner sometimes takes greedy's own pick (it is among its candidates)
    assert a["share"]["same"] > 0
    b = diag.diagnose("coopnav/Spread-v1", episodes=3, seed=90_000_000, batch=3,
                      mission_time=300.0)
    assert a["share"] == b["share"] and a["offers"] == b["offers"]  # any batch, same counts


def test_cli_refuses_no_episodes():
    r = subprocess.run([sys.executable, str(SCRIPT), "--episodes", "0"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "--episodes must be >= 1" in r.stderr
