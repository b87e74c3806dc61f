"""examples/research/planner_range_diagnostic.py: its joint gain is the SEKF's own update."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluation import make_policy
from coopnav_env.env import Core, make_env_config
from estimators.alg2_slam_ekf import sekf_predict_reference
from estimators.ekf import joseph_update, range_measurement
from estimators.models import wrap

SCRIPT = (Path(__file__).resolve().parents[1] / "examples" / "research"
          / "planner_range_diagnostic.py")
TASK = "coopnav/DeepSurfacing-v1"


@pytest.fixture(scope="module")
def diag():
    spec = importlib.util.spec_from_file_location("planner_range_diagnostic", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _core(slots: int) -> tuple[Core, float]:
    core = Core(make_env_config(task=TASK), 4)
    core.reset([np.random.SeedSequence(s) for s in range(4)])
    greedy = make_policy("greedy", {"task": TASK})
    for _ in range(slots):
        a = greedy.act_batch(core.obs.copy())
        core.step(a[:, 0], a[:, 1:] == 1)
    return core, greedy.spec.range_var


def test_joint_gain_is_the_joseph_update(diag):
    core, rv = _core(12)
    est = core.est
    g = diag.joint_gains(core.belief_view(), rv)
    mean, cov = est.beliefs()
    B, N = mean.shape[:2]
    assert np.all(g["joint"] > 0)
    cross = False
    for i in range(1, N):
        ab = est.absolute[:, i]
        x_p, P_p, *_ = sekf_predict_reference(
            est.x, est.P, est.anchor, est.rekf_d, est.rekf_P, mean[:, 0, 2], est.table,
            np.full(B, i), True, est.rekf_d[:, i], wrap(mean[:, i, 2]),
            np.where(ab[:, None, None], cov[:, i], est.rekf_P[:, i]), ab, mean[:, i, 0],
            mean[:, i, 1], est.first, est.fej)
        xr = x_p.reshape(B, N, 3)
        _, Ha, Hb = range_measurement(xr[:, 0, :2], xr[:, 0, 2], None, xr[:, i, :2],
                                      xr[:, i, 2], None)
        H = np.zeros((B, 1, 3 * N))
        H[:, 0, :3] = Ha
        H[:, 0, 3 * i:3 * i + 3] += Hb
        _, P_new, _ = joseph_update(x_p, P_p, H, np.zeros((B, 1)), np.array([[rv]]),
                                    mask=np.ones(B, bool))
        removed = np.trace(P_p[:, :2, :2], axis1=1, axis2=2) - \
            np.trace(P_new[:, :2, :2], axis1=1, axis2=2)
        np.testing.assert_allclose(g["joint"][:, i - 1], removed, rtol=1e-9)
        cross |= bool(np.any(np.abs(P_p[:, :3, 3 * i:3 * i + 3]) > 1e-6))
    assert cross  # after a few ranges the correlations exist, so the test means something
    assert not np.allclose(g["joint"], g["blockdiag"])


def test_without_correlations_joint_is_blockdiag(diag):
    core, rv = _core(0)  # the start: no cross-covariances yet
    g = diag.joint_gains(core.belief_view(), rv)
    np.testing.assert_allclose(g["joint"], g["blockdiag"], rtol=1e-12)


def test_evaluation_seeds_are_refused():
    r = subprocess.run([sys.executable, str(SCRIPT), "--seed", str(10**9 - 2), "--episodes",
                        "4"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "training seeds" in r.stderr and "--seed" in r.stderr
