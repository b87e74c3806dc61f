"""The check phase of ``coopnav train`` and ``coopnav suite``, and the file modes of models.

Every check of these commands runs in the CLI's check phase (``check(args)``), before the
command's ``run`` starts and before the numba compile notice: a refused command creates
nothing, computes nothing and prints one line. Model zips and checkpoints get the permission
bits any other output file gets (``0o666`` less the umask), not ``mkstemp``'s 0600.
"""

from __future__ import annotations

import json
import os
import stat
import zipfile
from pathlib import Path

import pytest
from cli_fuzz import error_line, run_cli, tree

import agents.commands.suite as suite_cmd
import agents.commands.train as train_cmd
import coopnav_kernels
from agents.learned.artifacts import save_checkpoint, save_model, weights_checksum


@pytest.fixture
def runs(monkeypatch):
    """Replaces ``run`` of train and suite by a recorder (the parser binds ``run`` when it
    is built, per call of the CLI): a check left to ``run`` is then never made, and a bad
    input passes. The kernel cache looks warm (no compile notice, no warming process)."""
    calls = []

    def recorder(name):
        def run(args):
            calls.append((name, args))
            return 0
        return run

    monkeypatch.setattr(train_cmd, "run", recorder("train"))
    monkeypatch.setattr(suite_cmd, "run", recorder("suite"))
    monkeypatch.setattr(coopnav_kernels, "kernels_cached", lambda: True)
    return calls


@pytest.mark.parametrize("argv,words", [
    (["--learning-rate", "inf"], ["--learning-rate", "finite"]),
    (["--surfacing-cost", "nan"], ["--surfacing-cost", "finite"]),
    (["--mission-time", "7"], ["mission_time", "multiple"]),
    (["--estimator", "nope"], ["estimator", "nope"]),
    (["--task", "coopnav/Nope-v1"], ["task", "Nope"]),
    (["--n-envs", "100000", "--n-steps", "100000"], ["GiB of memory"]),
])
def test_train_refuses_in_its_check_phase(tmp_path, runs, argv, words):
    out = tmp_path / "a" / "run"
    code, _, err = run_cli(["train", "--timesteps", "100", "--out", out, "--quiet", *argv])
    line = error_line(code, err)
    for w in words:
        assert w in line, line
    assert runs == [] and tree(tmp_path) == []


def test_train_hands_its_checked_plan_to_run(tmp_path, runs):
    out = tmp_path / "run"
    code, _, err = run_cli(["train", "--timesteps", "100", "--n-envs", "3", "--out", out,
                            "--quiet"])
    assert code == 0, err
    [(name, args)] = runs
    assert name == "train" and args.plan.cfg.n_envs == 3 and args.plan.cfg.timesteps == 100
    assert not out.exists()  # the check phase wrote nothing


@pytest.mark.parametrize("argv,words", [
    (["--policies", "nope"], ["policy must be one of", "'nope'"]),
    (["--tasks", "coopnav/Nope-v1"], ["task must be one of", "Nope"]),
    (["--extra-policies", "missing/model.zip"], ["model.zip"]),
    (["--import", "no_such_module_xyz"], ["--import no_such_module_xyz"]),
    (["--mission-time", "-1"], ["--mission-time"]),
    (["--docs", "nofile.md"], ["--docs nofile.md", "suite-tables"]),
    (["--readme", "nofile.md"], ["--readme nofile.md", "suite-headline"]),
    (["--policies", "fig8", "--write-references", "refs"],
     ["--write-references needs the policies"]),
    (["--backend", "ray", "--policies", "nope"], ["'nope'"]),
])
def test_suite_refuses_in_its_check_phase(tmp_path, runs, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(["suite", "--episodes", "2", "--chunk-episodes", "2",
                            "--out", "a/suite", "--figures", "b/figs", *argv])
    line = error_line(code, err)
    for w in words:
        assert w in line, line
    assert runs == [] and tree(tmp_path) == []


def test_suite_refuses_an_unwritable_figures_folder_in_its_check_phase(tmp_path, runs):
    (tmp_path / "afile").write_text("")
    code, _, err = run_cli(["suite", "--out", tmp_path / "s", "--figures",
                            tmp_path / "afile" / "figs"])
    assert "--figures" in error_line(code, err)
    assert runs == [] and tree(tmp_path) == ["afile"]


def test_suite_hands_its_checked_spec_to_run(tmp_path, runs):
    code, _, err = run_cli(["suite", "--tasks", "coopnav/Spread-v1", "--policies", "fig8",
                            "--episodes", "4", "--chunk-episodes", "2", "--n-envs", "5",
                            "--out", tmp_path / "s"])
    assert code == 0, err
    [(name, args)] = runs
    assert name == "suite" and args.spec.tasks == ("coopnav/Spread-v1",)
    assert args.spec.policies == ("fig8",) and args.spec.n_envs == 2  # at most a chunk
    assert tree(tmp_path) == []


# ------------------------------------------------------------ model file modes
class _ZipModel:
    """Saves like an SB3 model: a zip holding ``policy.pth``."""

    def save(self, path):
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("policy.pth", b"weights")
            z.writestr("data", b"{}")


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_model_files_honour_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        js = save_model(_ZipModel(), tmp_path / "m" / "model.zip", {"task": None})
        ck = save_checkpoint(_ZipModel(), tmp_path / "run", 20, {"episodes": 1})
    finally:
        os.umask(old)
    for p in (tmp_path / "m" / "model.zip", js, ck, ck.with_suffix(".json")):
        assert stat.S_IMODE(p.stat().st_mode) == mode, p
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["model.json", "model.zip"]
    assert json.loads(js.read_text()) == {
        "task": None, "weights_sha256": weights_checksum(tmp_path / "m" / "model.zip")}


def test_a_replaced_model_keeps_its_mode(tmp_path):
    p = tmp_path / "model.zip"
    save_model(_ZipModel(), p, {})
    os.chmod(p, 0o640)
    save_model(_ZipModel(), p, {"again": True})
    assert stat.S_IMODE(p.stat().st_mode) == 0o640
    assert json.loads(p.with_suffix(".json").read_text())["again"] is True


def test_a_failed_save_leaves_no_temporary_file(tmp_path):
    class Broken:
        def save(self, path):
            Path(path).write_bytes(b"half")
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        save_model(Broken(), tmp_path / "model.zip", {})
    assert tree(tmp_path) == []
