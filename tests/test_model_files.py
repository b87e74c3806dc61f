"""Model files checked on loading: the weights' checksum, the task and the observation
layout; damaged or mismatched models are refused with one line naming the file."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from cli_fuzz import error_line, run_cli

from agents.learned.artifacts import (
    PRETRAINED_DIR,
    load_policy,
    obs_fingerprint,
    pretrained_path,
    weights_checksum,
)

SPREAD, PAPER = "coopnav/Spread-v1", "coopnav/Paper-v1"
SHIPPED = sorted(PRETRAINED_DIR.glob("*/*.zip"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_models_carry_their_checksum_and_layout(path):
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["weights_sha256"] == weights_checksum(path)
    assert meta["task"] == f"coopnav/{path.parent.name}"
    assert meta["obs_fingerprint"] == obs_fingerprint({"task": meta["task"]})


def test_layout_fingerprints_tell_the_tasks_apart():
    prints = {t: obs_fingerprint({"task": t}) for t in (SPREAD, PAPER, "coopnav/LargeTeam-v1")}
    assert len(set(prints.values())) == 3
    # the mission time and the budget scale fractions, they are no layout of their own
    assert obs_fingerprint({"task": SPREAD, "mission_time": 100.0,
                            "surfacing_budget": 5.0}) == prints[SPREAD]
    assert obs_fingerprint({}) != prints[PAPER]  # v0 observations


def copy_model(tmp_path: Path, task: str = SPREAD) -> Path:
    src = pretrained_path(task)
    dst = tmp_path / "model.zip"
    shutil.copy(src, dst)
    shutil.copy(src.with_suffix(".json"), dst.with_suffix(".json"))
    return dst


def rezip(path: Path, name: str, data: bytes) -> None:
    """Replace one member of a zip (as a user repacking a model would)."""
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members[name] = data
    with zipfile.ZipFile(path, "w") as z:
        for n, d in members.items():
            z.writestr(n, d)


def test_a_copy_loads_and_decides_like_the_original(tmp_path):
    p = copy_model(tmp_path)
    obs = np.zeros((2, load_policy(p).spec.obs_dim), np.float32)
    np.testing.assert_array_equal(load_policy(p).act(obs),
                                  load_policy(pretrained_path(SPREAD)).act(obs))


def test_another_tasks_weights_in_the_zip_are_refused(tmp_path):
    p = copy_model(tmp_path)
    with zipfile.ZipFile(pretrained_path(PAPER)) as z:
        rezip(p, "policy.pth", z.read("policy.pth"))
    with pytest.raises(ValueError, match="the weights do not match the checksum"):
        load_policy(p)


def test_flipped_weight_bytes_are_refused(tmp_path):
    p = copy_model(tmp_path)
    with zipfile.ZipFile(p) as z:
        data = bytearray(z.read("policy.pth"))
    data[len(data) // 2] ^= 0xFF
    rezip(p, "policy.pth", bytes(data))
    code, _, err = run_cli(["evaluate", "--task", SPREAD, "--policy", p, "--episodes", "1",
                            "--quiet"])
    line = error_line(code, err)
    assert str(p) in line and "checksum" in line


def test_another_tasks_metadata_is_refused(tmp_path):
    p = copy_model(tmp_path)
    shutil.copy(pretrained_path(PAPER).with_suffix(".json"), p.with_suffix(".json"))
    with pytest.raises(ValueError, match=f"{p}: the weights do not match"):
        load_policy(p)


@pytest.mark.parametrize("text,words", [("", "empty file"), ("{", "not valid JSON"),
                                        ("[1, 2]", "expected a JSON object")])
def test_unreadable_metadata_names_its_file(tmp_path, text, words):
    p = copy_model(tmp_path)
    p.with_suffix(".json").write_text(text)
    code, _, err = run_cli(["evaluate", "--policy", p, "--episodes", "1", "--quiet"])
    line = error_line(code, err)
    assert str(p.with_suffix(".json")) in line and words in line


def test_a_damaged_zip_names_its_file(tmp_path):
    p = copy_model(tmp_path)
    p.write_bytes(b"PK\x03\x04 not a zip at all")
    with pytest.raises(ValueError, match=f"{p}: not a readable model zip"):
        load_policy(p)


def test_a_model_in_another_tasks_env_is_refused(tmp_path):
    """The model file's task does not win over --task (it used to run Spread silently)."""
    p = copy_model(tmp_path)
    code, _, err = run_cli(["evaluate", "--task", PAPER, "--policy", p, "--episodes", "1",
                            "--quiet"])
    line = error_line(code, err)
    assert "trained on coopnav/Spread-v1" in line and f"--task {PAPER}" in line
    with pytest.raises(ValueError, match="another observation layout"):
        load_policy(p, env={"task": PAPER})
    with pytest.raises(ValueError, match="another observation layout"):
        load_policy(p, env={"estimator": "alg2"})  # the v0 env
    pol = load_policy(p, env={"task": SPREAD, "mission_time": 100.0})  # its own task
    assert pol.spec.max_steps == 10


def test_the_task_is_checked_where_the_layouts_agree(tmp_path):
    """Two tasks of one layout (Heterogeneous and LongCycle share theirs): the task still
    tells them apart."""
    het, lc = "coopnav/Heterogeneous-v1", "coopnav/LongCycle-v1"
    assert obs_fingerprint({"task": het}) == obs_fingerprint({"task": lc})
    p = copy_model(tmp_path, het)
    with pytest.raises(ValueError, match=f"trained on task {het}, not {lc}"):
        load_policy(p, env={"task": lc})


def test_a_model_without_checksum_loads_with_a_warning(tmp_path):
    p = copy_model(tmp_path)
    meta = json.loads(p.with_suffix(".json").read_text())
    del meta["weights_sha256"]
    p.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match="no weights checksum"):
        pol = load_policy(p)
    assert pol.act(np.zeros((1, pol.spec.obs_dim), np.float32)).shape == (1, 4)


def test_an_input_size_mismatch_is_refused_before_the_first_action(tmp_path):
    """Metadata that says advice where the network has none: refused at loading, not with
    a matrix-shape error at the first action."""
    p = copy_model(tmp_path, PAPER)
    meta = json.loads(p.with_suffix(".json").read_text())
    assert meta["advice_candidates"]
    meta["advice_candidates"] = False
    p.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="the model reads 84 input features; this env gives 78"):
        load_policy(p)


def test_nan_observations_are_refused_by_a_model():
    pol = load_policy(pretrained_path(SPREAD))
    obs = np.full((1, pol.spec.obs_dim), np.nan, np.float32)
    with pytest.raises(ValueError, match="observations must be finite"):
        pol.act(obs)
