"""examples/research/planner_surfacing_diagnostic.py: the planner's surfacing against greedy's."""

from __future__ import annotations

import runpy
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

SCRIPT = (Path(__file__).resolve().parents[1] / "examples" / "research"
          / "planner_surfacing_diagnostic.py")


@pytest.fixture(scope="module")
def diag():
    return SimpleNamespace(**runpy.run_path(str(SCRIPT), run_name="diagnostic"))


def test_counts_cover_every_offer_and_repeat_bit_identically(diag):
    a = diag.diagnose("coopnav/Spread-v1", episodes=3, seed=90_000_000, batch=2,
                      mission_time=300.0)
    assert a["offers"] > 0
    assert sum(a["share"].values()) == pytest.approx(1.0)
    assert all(0.0 <= v <= 1.0 for v in a["share"].values())
    # the planner sometimes takes greedy's own pick (it is among its candidates)
    assert a["share"]["same"] > 0
    # the same counts in batches of another size (the planner is independent of its batch)
    b = diag.diagnose("coopnav/Spread-v1", episodes=3, seed=90_000_000, batch=3,
                      mission_time=300.0)
    assert a == b


def test_cli_refuses_no_episodes():
    r = subprocess.run([sys.executable, str(SCRIPT), "--episodes", "0"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "--episodes must be >= 1" in r.stderr


@pytest.mark.parametrize("source", ["planner", "model"])
def test_hybrid_takes_each_component_from_its_source(diag, source):
    """The hybrid's range target comes from one policy and its surfacing from the other, as
    each would decide on the same beliefs."""
    import numpy as np

    from agents.evaluation import make_policy
    from agents.learned.artifacts import load_policy, pretrained_path
    from coopnav_env.env import Core, make_env_config

    task = "coopnav/Spread-v1"
    model = str(pretrained_path(task))
    kw = {"task": task, "mission_time": 100.0}
    cfg = make_env_config(**kw)
    core = Core(cfg, 3)
    core.reset([np.random.SeedSequence(s) for s in (7, 8, 9)])
    planner, student = make_policy("planner", kw, seed=1), load_policy(model, env=kw)
    planner.reset()
    student.reset()
    h = diag.Hybrid(kw, model, source, seed=1)
    h.reset()
    ap, am = planner.act(core.belief_view()), student.act(core.obs)
    a = h.act(core.belief_view())
    rng, surf = (am, ap) if source == "planner" else (ap, am)
    np.testing.assert_array_equal(a[:, 0], rng[:, 0])
    np.testing.assert_array_equal(a[:, 1:], surf[:, 1:])
    out = diag.hybrid(task, model, episodes=2, mission_time=100.0)
    assert set(out["rows"]) == {"planner", "model", "model ranges, planner surfaces",
                                "planner ranges, model surfaces"}
    assert out["rows"]["planner"]["vs_planner_pct"] == 0.0
    assert all(np.isfinite(r["cauv_error_m"]) for r in out["rows"].values())
