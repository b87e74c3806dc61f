"""Sweeps: identical results on both backends and any chunking; resume; bad files."""

from __future__ import annotations

import json

import pytest

from coopnav_env import sweep as sweep_mod
from coopnav_env.sweep import load_sweep, plan_tasks, run_sweep

SPEC = """
preset = "paper_table1"
runs = 6
chunk_runs = {chunk}
seeds = [0, 3]
estimators = ["prediction"]
[grid]
observation_time = [2.0, 5.0]
"acoustic.packet_loss" = [0.0, 0.2]
[scenario]
duration = 30.0
"""


def _spec(tmp_path, chunk=4, text=SPEC):
    p = tmp_path / f"s{chunk}.toml"
    p.write_text(text.format(chunk=chunk))
    return load_sweep(p)


def _per_run(out):
    chunks = [json.loads(p.read_text()) for p in (out / "chunks").glob("*.json")]
    res = {}
    for c in chunks:
        key = (json.dumps(c["point"], sort_keys=True), c["seed"])
        for i, e in enumerate(c["errors"]["prediction"]["cauv"]):
            res[key + (c["run_offset"] + i,)] = e
    return res


def test_local_sweep_chunking_and_resume(tmp_path, monkeypatch):
    spec = _spec(tmp_path, chunk=4)
    assert len(plan_tasks(spec)) == 2 * 2 * 2 * 2  # points x seeds x chunks
    rows = run_sweep(spec, tmp_path / "a", workers=2, progress=False)
    assert len(rows) == 8 and {r["runs"] for r in rows} == {6}
    # another chunking gives the same per-run numbers
    run_sweep(_spec(tmp_path, chunk=6), tmp_path / "b", workers=1, progress=False)
    assert _per_run(tmp_path / "a") == _per_run(tmp_path / "b")
    # resume: delete one chunk; only that one is recomputed
    victim = sorted((tmp_path / "a" / "chunks").glob("*.json"))[0]
    victim.unlink()
    calls = []
    real = sweep_mod.run_task
    monkeypatch.setattr(sweep_mod, "run_task", lambda t: calls.append(t["id"]) or real(t))
    rows2 = run_sweep(spec, tmp_path / "a", workers=1, progress=False)
    assert calls == [victim.stem]
    assert rows2 == rows
    assert (tmp_path / "a" / "sweep.csv").read_text().startswith("observation_time,")


def test_ray_backend_gives_identical_results(tmp_path):
    ray = pytest.importorskip("ray")
    spec = _spec(tmp_path, chunk=3)
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_sweep(spec, tmp_path / "ray", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert remote == local
    assert _per_run(tmp_path / "local") == _per_run(tmp_path / "ray")


@pytest.mark.parametrize("text, msg", [
    ("runs = 0\nestimators = ['prediction']\n", "runs must be an integer >= 1"),
    ("estimators = []\n", "estimators must be a non-empty list"),
    ("estimators = ['nope']\n", r"estimators \['nope'\] are not registered"),
    ("estimators = ['prediction']\n[grid]\nn_auvs = 3\n", "grid.n_auvs must be a non-empty list"),
    ("estimators = ['prediction']\n[grid]\nn_auvs = [1]\n", r"n_auvs must be an integer in \[2"),
    ("estimators = ['prediction']\nbogus = 1\n", "unknown sweep keys"),
])
def test_bad_sweep_files(tmp_path, text, msg):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=msg):
        load_sweep(p)


def test_example_sweep_file_covers_the_study_axes():
    # examples/sweep.toml: observation time x AUVs x estimator x outlier rate x seeds
    from pathlib import Path

    spec = load_sweep(Path(__file__).parent.parent / "examples" / "sweep.toml")
    assert set(spec.grid) == {"observation_time", "n_auvs", "acoustic.outlier_prob"}
    assert len(spec.estimators) >= 2 and len(spec.seeds) >= 2
    tasks = plan_tasks(spec)
    points = 1
    for values in spec.grid.values():
        points *= len(values)
    assert len(tasks) == points * len(spec.seeds) * -(-spec.runs // spec.chunk_runs)
    assert len({t["id"] for t in tasks}) == len(tasks)
