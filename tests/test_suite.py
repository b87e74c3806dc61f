"""``coopnav suite``: chunks on local processes and Ray, resume, the writers, bad flags, and
the shipped reference files made again by the command they record."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pytest

import agents.suite as suite_mod
from agents.suite import REFERENCE_POLICIES, SuiteSpec, plan_chunks, run_suite
from coopnav_env.cli import main
from coopnav_env.tasks import get_task, suite_tasks, task_references

ROOT = Path(__file__).resolve().parents[1]
TINY = ("coopnav/Paper-v1", "coopnav/Spread-v1")


def tiny(chunk: int, **kw) -> SuiteSpec:
    return SuiteSpec(tasks=TINY, episodes=3, chunk_episodes=chunk, mission_time=60.0, **kw)


def per_episode(out: Path) -> dict:
    res = {}
    for tid in TINY:
        t = get_task(tid)
        doc = json.loads((out / f"{t.name}-v{t.version}.json").read_text())
        for name, p in doc["policies"].items():
            res[(tid, name)] = p["per_episode"]
    return res


@pytest.fixture(scope="module")
def local_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("suite")
    run_suite(tiny(3), base / "one", workers=1, progress=False)
    run_suite(tiny(1), base / "three", workers=2, progress=False)
    return base


def test_chunks_cover_every_task_policy_and_episode_once():
    chunks = plan_chunks(tiny(2))
    assert len(chunks) == 2 * 6 * 2 and len({c["id"] for c in chunks}) == len(chunks)
    for tid in TINY:
        for name in REFERENCE_POLICIES:
            mine = sorted((c["seed"], c["episodes"]) for c in chunks
                          if c["task"] == tid and c["policy"] == name)
            assert mine == [(10**9, 2), (10**9 + 2, 1)]
    assert {c["policy_seed"] for c in chunks} == {0}  # never an episode seed
    assert plan_chunks(tiny(2, policy_seed=7))[0]["policy_seed"] == 7
    assert [c["id"] for c in plan_chunks(tiny(2))] == [c["id"] for c in chunks]  # stable


def test_any_chunking_gives_the_same_episodes(local_runs):
    """One chunk of 3 episodes in a batch of 3 on one worker, or 3 chunks of one episode
    on two workers: bit-identical episodes for every reference policy (the search
    policies included: their imagined futures are keyed per episode, not per batch)."""
    a, b = per_episode(local_runs / "one"), per_episode(local_runs / "three")
    assert set(a) == set(b) == {(t, n) for t in TINY for n in REFERENCE_POLICIES}
    for key in a:
        assert len(a[key]["cauv_error_m"]) == 3
        assert all(np.isfinite(a[key]["cauv_error_m"]))
        assert a[key] == b[key], key


def test_ray_gives_the_local_episodes(local_runs, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_suite(tiny(3), tmp_path / "ray", backend="ray", progress=False)
    finally:
        ray.shutdown()
    # bit-identical per episode, for every policy, at the same chunking
    assert per_episode(tmp_path / "ray") == per_episode(local_runs / "one")


def test_resume_recomputes_only_missing_chunks(local_runs, tmp_path, monkeypatch):
    import shutil

    out = tmp_path / "again"
    shutil.copytree(local_runs / "one", out)
    victim = sorted((out / "chunks").glob("*.json"))[3]
    victim.unlink()
    calls = []
    real = suite_mod.run_chunk
    monkeypatch.setattr(suite_mod, "run_chunk", lambda c: calls.append(c["id"]) or real(c))
    run_suite(tiny(3), out, workers=1, progress=False)
    assert calls == [victim.stem]
    assert per_episode(out) == per_episode(local_runs / "one")
    calls.clear()
    run_suite(tiny(3), out, workers=1, progress=False, redo=True)  # --redo: all again
    assert len(calls) == len(plan_chunks(tiny(3)))


def test_an_interrupted_run_resumes_where_it_stopped(local_runs, tmp_path, monkeypatch):
    out = tmp_path / "cut"
    real = suite_mod.run_chunk
    calls = []

    def flaky(c):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(c["id"])
        return real(c)
    monkeypatch.setattr(suite_mod, "run_chunk", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_suite(tiny(3), out, workers=1, progress=False)
    kept = {p.stem for p in (out / "chunks").glob("*.json")}
    assert kept == set(calls) and not list(out.glob("*-v1.json"))
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    calls2 = []
    monkeypatch.setattr(suite_mod, "run_chunk", lambda c: calls2.append(c["id"]) or real(c))
    run_suite(tiny(3), out, workers=1, progress=False)
    assert not set(calls2) & kept and len(calls2) + len(kept) == len(plan_chunks(tiny(3)))
    assert per_episode(out) == per_episode(local_runs / "one")


def test_the_writers_fill_their_markers_with_scores(tmp_path, capsys):
    docs, readme = tmp_path / "suite.md", tmp_path / "README.md"
    docs.write_text("intro\n<!-- suite-tables -->\nold\n<!-- /suite-tables -->\nend\n")
    readme.write_text("top\n<!-- suite-headline -->\nold\n<!-- /suite-headline -->\ntail\n")
    out = tmp_path / "run"
    assert main(["suite", "--tasks", "coopnav/Paper-v1", "--episodes", "2", "--chunk-episodes",
                 "2", "--policies", "round_robin", "fig8", "periodic", "greedy", "planner",
                 "privileged", "--workers", "1", "--quiet", "--out", str(out), "--docs",
                 str(docs), "--readme", str(readme), "--write-references",
                 str(tmp_path / "refs"), "--figures", str(tmp_path / "fig")]) == 0
    printed = capsys.readouterr().out
    text = docs.read_text()
    assert text.startswith("intro\n<!-- suite-tables -->\n") and text.endswith(
        "<!-- /suite-tables -->\nend\n") and "old" not in text
    assert "### coopnav/Paper-v1" in text and "| score |" in text and "vs greedy" in text
    assert "### Where the planner goal stands" in text and "of 1 tasks" in text
    assert "| privileged (reference) |" in text and "100.0 ± " in text
    assert "](fig/task_paper.png)" in text and (tmp_path / "fig" / "task_paper.png").is_file()
    head = readme.read_text()
    assert head.startswith("top\n") and head.endswith("tail\n") and "old" not in head
    refs = task_references("coopnav/Paper-v1", tmp_path / "refs")
    row = next(ln for ln in head.splitlines() if ln.startswith("| Paper-v1 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cells) == 7 and cells[1] == f"{refs.e_fixed:.3f} ({refs.best_fixed})"
    assert "±" in cells[5] and "±" in cells[6]  # greedy's and the planner's scores, CIs
    assert (out / "suite.md").read_text().strip() in printed
    doc = json.loads((out / "Paper-v1.json").read_text())
    assert doc["references"] == refs.to_json()
    assert doc["policies"][refs.best_fixed]["summary"]["score"] == 0.0
    assert doc["policies"]["privileged"]["per_episode"]["cauv_error_m"] == list(
        refs.privileged_cauv_error_m)
    assert refs.command == ("coopnav suite --tasks coopnav/Paper-v1 --policies round_robin fig8 "
                            "periodic privileged --episodes 2 --seed 1000000000 --policy-seed 0 "
                            "--chunk-episodes 2 --n-envs 2 --write-references")


def _err(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("coopnav: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("argv, msg", [
    (["--tasks", "coopnav/Nope-v1"], "task must be one of"),
    (["--policies", "nope"], "policy must be one of"),
    (["--policies", "round_robin", "round_robin"], "round_robin given twice"),
    (["--policies", "missing/model.zip"], "no such model file"),
    (["--tasks", "coopnav/Spread-v1", "--policies", "agents/pretrained/Paper-v1/model.zip"],
     "cannot run on coopnav/Spread-v1"),
    (["--tasks", "coopnav/Paper-v1", "--policies", "pretrained", "--seed", "0"],
     "overlaps the model's training seeds"),
    (["--import", "no_such_module_here"], "--import no_such_module_here: cannot import"),
    (["--mission-time", "-5"], "--mission-time must be a positive number"),
    (["--write-references", "--policies", "greedy", "privileged"],
     "needs the policies round_robin, fig8, periodic"),
    (["--write-references", "--mission-time", "60"], "the tasks' own missions only"),
    (["--docs", "PLAIN"], "--docs PLAIN: has no <!-- suite-tables -->"),
    (["--readme", "PLAIN"], "--readme PLAIN: has no <!-- suite-headline -->"),
    (["--docs", "MISSING"], "no such file"),
    (["--write-references", "AFILE"], "is an existing file, expected a folder"),
])
def test_bad_flags_fail_before_any_work(argv, msg, tmp_path, capsys, monkeypatch):
    plain, afile = tmp_path / "plain.md", tmp_path / "afile"
    plain.write_text("no markers\n")
    afile.write_text("x")
    argv = [{"PLAIN": str(plain), "MISSING": str(tmp_path / "nope.md"),
             "AFILE": str(afile)}.get(a, a) for a in argv]
    monkeypatch.setattr(suite_mod, "run_chunk", lambda c: pytest.fail("work started"))
    monkeypatch.chdir(ROOT)
    out = tmp_path / "out"
    assert main(["suite", "--episodes", "2", *argv, "--out", str(out), "--quiet"]) == 2
    line = _err(capsys)
    assert msg.replace("PLAIN", str(plain)) in line, line
    assert not out.exists()


@pytest.mark.parametrize("argv", [["--episodes", "0"], ["--workers", "0"],
                                  ["--chunk-episodes", "-1"], ["--backend", "spark"],
                                  ["--seed", "-3"]])
def test_bad_numbers_and_choices_are_usage_errors(argv, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["suite", *argv, "--out", str(tmp_path / "out")])
    assert e.value.code == 2 and "Traceback" not in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_task_suite_example_is_the_command(tmp_path):
    import os
    import subprocess
    import sys

    out = tmp_path / "s"
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, str(ROOT / "examples" / "task_suite.py"), "--tasks",
                        "coopnav/Paper-v1", "--episodes", "2", "--mission-time", "30",
                        "--policies", "round_robin", "greedy", "--out", str(out)],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "| greedy |" in p.stdout and (out / "Paper-v1.json").is_file()


# ------------------------------------------------------------- the shipped references
REPRO_EPISODES = 2


@pytest.mark.parametrize("task", [t.id for t in suite_tasks()])
def test_the_recorded_command_makes_the_shipped_references(task, tmp_path):
    """The command a reference file records, rerun on its first seeds, gives the same
    per-episode CAUV errors bit for bit (the chunk layout is the command's own)."""
    refs = task_references(task)
    assert refs is not None
    argv = shlex.split(refs.command)
    assert argv[:2] == ["coopnav", "suite"] and argv[-1] == "--write-references"
    n = min(REPRO_EPISODES, refs.episodes)
    argv[argv.index("--episodes") + 1] = str(n)
    out = tmp_path / "out"
    # two workers: the two privileged episodes (the cost) run side by side
    assert main([*argv[1:], str(tmp_path / "refs"), "--out", str(out), "--workers", "2",
                 "--quiet"]) == 0
    t = get_task(task)
    doc = json.loads((out / f"{t.name}-v{t.version}.json").read_text())
    got = doc["policies"]
    assert got[refs.best_fixed]["per_episode"]["cauv_error_m"] == list(
        refs.fixed_cauv_error_m[:n])
    assert got["privileged"]["per_episode"]["cauv_error_m"] == list(
        refs.privileged_cauv_error_m[:n])
    assert got["privileged"]["per_episode"]["seed"] == list(refs.seeds[:n])
