"""What a newcomer meets first: the README's snippets, the first run, the printed tables."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from coopnav_env.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_gymnasium_make_works_in_a_fresh_interpreter():
    """The id as the README writes it must work without importing coopnav_env first."""
    ids = re.findall(r'gymnasium\.make\("([^"]+)"\)', README)
    assert "coopnav_env:coopnav/Scheduling-v0" in ids
    code = ("import gymnasium\n"
            "env = gymnasium.make('coopnav_env:coopnav/Scheduling-v0')\n"
            "obs, _ = env.reset(seed=0)\n"
            "print(obs.shape)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-1500:]
    assert p.stdout.strip().startswith("(")


def test_readme_names_the_extras_and_the_mrclam_source():
    assert '".[observability]"' in README
    assert "asrl.utias.utoronto.ca/datasets/mrclam" in README
    for name in ("Barcodes.dat", "Robot1_Groundtruth.dat", "Robot1_Odometry.dat",
                 "Robot1_Measurement.dat"):
        assert name in README
    assert "PLACEHOLDER" not in README


def test_first_run_says_it_compiles(monkeypatch, tmp_path, capsys):
    import coopnav_kernels as threads

    monkeypatch.setattr(threads, "kernels_cached", lambda: False)
    assert main(["reproduce", "table1", "--runs", "2", "--out", str(tmp_path / "a"),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("compiling the numba kernels once") == 1
    monkeypatch.setattr(threads, "kernels_cached", lambda: True)
    assert main(["reproduce", "table1", "--runs", "2", "--out", str(tmp_path / "b"),
                 "--quiet"]) == 0
    assert "compiling" not in capsys.readouterr().err


def test_kernels_cached_reads_numba_s_cache():
    from coopnav_kernels import kernels_cached

    assert isinstance(kernels_cached(), bool)
    # once both core kernels have run in this process, they are in numba's cache
    import numpy as np

    from estimators.ekf import joseph_update
    from estimators.models import OdometryBlock

    OdometryBlock(np.zeros((2, 3, 2, 3)), 0.1).window(np.zeros((2, 2, 3)), 0, 3)
    joseph_update(np.zeros((2, 3)), np.eye(3)[None].repeat(2, 0), np.eye(3), np.zeros((2, 3)),
                  np.eye(3))
    assert kernels_cached()


def test_evaluate_prints_no_empty_column_and_plain_settings(capsys):
    assert main(["evaluate", "--policy", "round_robin", "--episodes", "2", "--n-envs", "2",
                 "--mission-time", "20", "--quiet"]) == 0
    out = capsys.readouterr().out
    head, rule = out.splitlines()[:2]
    assert "CAUV vs" not in head and head.count("|") == 7 and rule.count("---") == 6
    last = out.strip().splitlines()[-1]
    assert "{" not in last and "'" not in last
    assert "env: estimator alg2, mission_time 20.0" in last
