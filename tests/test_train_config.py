"""The training configuration declared once: its metadata, the generated flags, the TOML
checks, the budget markers, the resume rules, and every check before any output exists."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from pathlib import Path

import pytest
from cli_fuzz import error_line, run_cli, tree
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.budget import Budget
from agents.commands.train import add_arguments, config_from_args
from agents.learned.config import TrainConfig
from agents.learned.config_files import read_config_file, task_train_config
from agents.learned.plan import prepare
from agents.learned.schema import flag_of, markdown_table, metas, resume_fields
from coopnav_env.tasks import get_task

TASK = "coopnav/Spread-v1"
DOC = Path(__file__).resolve().parents[1] / "docs" / "guide" / "training.md"


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


@pytest.fixture
def no_training(monkeypatch):
    """Validation-only cases: a run that got past every check fails the test."""
    def refuse(*a, **k):
        raise AssertionError("a bad configuration was accepted and training started")

    monkeypatch.setattr("agents.learned.run.execute", refuse)


# ---------------------------------------------------------------------- metadata
def test_every_field_declares_its_metadata_and_the_flags_follow_it():
    fields = [f.name for f in dataclasses.fields(TrainConfig)]
    meta = metas(TrainConfig)
    assert list(meta) == fields  # nothing undeclared
    p = argparse.ArgumentParser()
    add_arguments(p)
    flags = set(re.findall(r"--[a-z][a-z-]*", p.format_help()))
    by_hand = {"out", "task", "scheduler"}  # --out, --task, --scheduler: their own flags
    for name, m in meta.items():
        assert m.help and (flag_of(name) in flags) == (m.flag or name in by_hand), name
        if m.kind == "bool" and m.flag:
            assert "--no-" + name.replace("_", "-") in flags
    # the search's finalists and refinement have flags now (the old CLI had none)
    assert {"--teacher-search-top", "--teacher-search-refine-episodes"} <= flags


def test_resume_rules_come_from_the_metadata():
    keys = set(resume_fields(TrainConfig))
    assert "advice_candidates" in keys  # the hand-kept list used to omit it
    assert {"out", "command", "checkpoint_every", "torch_threads",
            "warm_start_cache"}.isdisjoint(keys)
    assert {"learning_rate", "n_envs", "task", "method", "teacher_search"} <= keys


def test_the_cli_and_the_library_share_their_defaults(tmp_path):
    cfg, _ = config_from_args(parse("--timesteps", "10", "--out", str(tmp_path / "r")))
    lib = TrainConfig(timesteps=10, out=str(tmp_path / "r"))
    assert cfg.n_envs == lib.n_envs == 64  # the CLI said 64, the library 32
    assert cfg.env_kwargs == {}  # the env's own defaults, not a copy of them
    for c in (cfg, lib):
        c.validate()
        assert c.surfacing_budget == "fig8"
    t = TrainConfig(timesteps=10, out="x", task=TASK)
    t.validate()
    assert t.surfacing_budget == "task"
    assert t.env_arguments()["surfacing_budget"] == get_task(TASK).surfacing_budget


def test_the_docs_list_every_field_as_the_metadata_says():
    """docs/guide/training.md holds the generated table (regenerate it with
    ``python -c "from agents.learned.config import TrainConfig; from agents.learned.schema
    import markdown_table; print(markdown_table(TrainConfig))"``)."""
    assert markdown_table(TrainConfig) in DOC.read_text()


# ---------------------------------------------------------------------- Budget
@pytest.mark.parametrize("text,seconds", [("40", 40.0), ("inf", math.inf), ("Inf", math.inf),
                                          (125.0, 125.0), ("1e3", 1000.0)])
def test_budget_numbers(text, seconds):
    assert Budget.parse(text).resolve({}) == seconds


def test_budget_markers_resolve_in_their_env():
    from agents.schedules import fig8_budget

    assert Budget.parse("fig8").resolve({"estimator": "alg2"}) == 125.0
    assert Budget.parse("fig8").resolve({"task": TASK}) == fig8_budget({"task": TASK})
    assert Budget.parse("task").resolve({"task": TASK, "surfacing_budget": 5.0}) == \
        get_task(TASK).surfacing_budget
    b = Budget.parse("budget", markers=("budget",))
    assert b.resolve({"task": TASK, "surfacing_budget": 5.0}) == 5.0
    with pytest.raises(ValueError, match="'task' needs a task"):
        Budget.parse("task").resolve({"estimator": "alg2"})
    assert Budget.parse("inf").to_json() == "inf" and Budget.parse(40).to_json() == 40.0


@pytest.mark.parametrize("bad", ["-1", "0", "nan", "abc", "budget", True, None, -3.0, ""])
def test_budget_refuses_naming_the_field(bad):
    with pytest.raises(ValueError, match="^--surfacing-budget must be a positive number"):
        Budget.parse(bad, "--surfacing-budget")


def test_evaluate_reads_budget_markers_too(capsys):
    code, out, err = run_cli(["evaluate", "--task", TASK, "--policy", "round_robin",
                              "--episodes", "1", "--mission-time", "200", "--surfacing-budget",
                              "fig8", "--json", "--quiet"])
    assert code == 0, err
    from agents.schedules import fig8_budget

    assert json.loads(out)["env"]["surfacing_budget"] == fig8_budget(
        {"task": TASK, "mission_time": 200.0}) > 0


# ---------------------------------------------------------------------- files
def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "mine.toml"
    p.write_text(text)
    return p


def test_a_config_file_of_ones_own(tmp_path):
    p = write(tmp_path, 'task = "coopnav/Spread-v1"\n[central]\ntimesteps = 480\nn_envs = 4\n'
                        'n_steps = 20\nadvice = true\n[central.teacher_search]\n'
                        'threshold_m = [0.5, 1.0]\n[central.distill]\ntimesteps = 0\n'
                        'distill_iterations = 1\n')
    cfg, origins = config_from_args(parse("--config", str(p), "--out", str(tmp_path / "r"),
                                          "--n-steps", "10"))
    assert cfg.task == TASK and cfg.timesteps == 480 and cfg.n_envs == 4 and cfg.advice
    assert cfg.n_steps == 10 and origins["n_steps"] == "--n-steps"  # flags win
    assert origins["n_envs"] == f"{p}: [central] n_envs"
    assert cfg.teacher_search == {"threshold_m": [0.5, 1.0]}
    assert "--config" in cfg.command
    fields, _, task = read_config_file(p, "central", "distill")
    assert task == TASK and fields["timesteps"] == 0 and fields["distill_iterations"] == 1
    # the file replaces the task's file (no warm start from Spread-v1.toml here)
    assert task_train_config(TASK)["warm_start"] == "greedy" and cfg.warm_start is None


@pytest.mark.parametrize("text,words", [
    ('[central]\nlearning_rate = "abc"\n', ["[central] learning_rate", "'abc'"]),
    ('[central]\ngamma = "0.9"\n', ["[central] gamma", "in (0, 1]"]),
    ('[central]\nshield = "no"\n', ["[central] shield", "true or false"]),
    ('[central]\nadvice = 1\n', ["[central] advice", "true or false"]),
    ('[central]\nnet_arch = "big"\n', ["[central] net_arch", "positive integers"]),
    ('[central]\nn_envs = 8.0\n', ["[central] n_envs", "an integer"]),
    ('[central]\nlearning_rat = 0.1\n', ["[central]", "unknown key learning_rat", "allowed:"]),
    ('[decentralized]\nseeed = 1\n', ["[decentralized]", "unknown key seeed"]),
    ('[central.distill]\ndistill_betaa = 1\n', ["[central.distill]", "distill_betaa"]),
    ('[central]\ndistill = 3\n', ["central.distill must be a table"]),
    ('lr = 3\n', ["unknown top-level key lr"]),
    ('central = 3\n', ["central must be a table"]),
    ('[central\ntimesteps = 1\n', ["not valid TOML"]),
    ('task = 5\n', ["task must be a task id string"]),
])
def test_config_file_mistakes_name_the_file_table_and_key(tmp_path, text, words):
    p = write(tmp_path, text)
    with pytest.raises(ValueError) as e:
        config_from_args(parse("--config", str(p), "--timesteps", "10", "--out", "x"))
    msg = str(e.value)
    assert str(p) in msg and "\n" not in msg
    for w in words:
        assert w in msg, msg


@pytest.mark.parametrize("table,words", [
    ('[central.teacher_search]\ndwelll = [1, 2]\n',
     ["[central.teacher_search]", "unknown GeometricGreedy parameter dwelll", "allowed:"]),
    ('[central]\nteacher_kwargs = {dwelll = 2}\n',
     ["[central.teacher_kwargs]", "dwelll", "allowed:"]),
    ('[central]\nteacher_search = {threshold_m = 0.5}\n',
     ["[central.teacher_search]", "threshold_m", "non-empty list"]),
    ('[central.teacher_search]\nthreshold_m = [0.5, -1.0]\n',
     ["[central.teacher_search] threshold_m", "threshold_m must be"]),
    ('[central]\nenv_kwargs = {mission_tim = 100.0}\n',
     ["[central.env_kwargs]", "unknown argument 'mission_tim'"]),
])
def test_nested_tables_are_checked_before_any_output(tmp_path, table, words, no_training):
    p = write(tmp_path, f'task = "{TASK}"\n[central]\ntimesteps = 10\n' + table
              if not table.startswith("[central]") else
              f'task = "{TASK}"\n' + table.replace("[central]\n", "[central]\ntimesteps = 10\n"))
    out = tmp_path / "run"
    code, _, err = run_cli(["train", "--config", p, "--out", out, "--quiet"])
    line = error_line(code, err)
    for w in words:
        assert w in line, line
    assert not out.exists()


# ---------------------------------------------------------------------- the command line
@pytest.mark.parametrize("argv,words", [
    (["--learning-rate", "inf"], ["--learning-rate", "finite"]),
    (["--learning-rate", "abc"], ["--learning-rate", "'abc'"]),
    (["--gamma", "1.5"], ["--gamma", "(0, 1]"]),
    (["--n-envs", "0"], ["--n-envs", ">= 1"]),
    (["--seed", "100"], ["--seed", "[0, 99]"]),
    (["--net-arch", "64", "x"], ["--net-arch", "'64 x'"]),
    (["--reference", "fig8"], ["--reference", "round_robin, periodic, greedy"]),
    (["--scheduler", "swarm"], ["--scheduler", "central, decentralized"]),
    (["--surfacing-budget", "-1"], ["--surfacing-budget", "positive"]),
    (["--surfacing-cost", "-1"], ["surfacing_cost"]),
    (["--surfacing-cost", "nan"], ["--surfacing-cost", "finite"]),
    (["--mission-time", "7"], ["mission_time", "multiple"]),
    (["--estimator", "nope"], ["estimator", "nope"]),
    (["--task", "coopnav/Nope-v1"], ["task", "Nope"]),
    (["--advice-candidates", "--no-advice"], ["advice_candidates needs advice"]),
    (["--batch-size", "7"], ["--batch-size", "divide"]),
    (["--n-envs", "100000", "--n-steps", "100000"], ["GiB of memory"]),
    (["--advice-candidates"], ["advice_candidates needs a task"]),
    (["--timesteps", "100000000000"], ["training episodes"]),
    (["--method", "distill", "--timesteps", "5"], ["--timesteps", "must be 0"]),
    (["--method", "distill", "--timesteps", "0", "--mission-time", "200"],
     ["distill_teacher 'planner'", "v1"]),
    (["--mission-time", "20"], ["'fig8' is 0 vehicle-seconds"]),
    (["--task", TASK, "--surfacing-budget", "inf", "--reference", "periodic",
      "--no-teacher-search"], ["--reference 'periodic'", "finite surfacing budget"]),
])
def test_bad_flags_one_line_nothing_left_behind(tmp_path, argv, words, no_training):
    out = tmp_path / "run"
    base = [] if "--timesteps" in argv else ["--timesteps", "100"]
    code, _, err = run_cli(["train", "--out", out, "--quiet", *base, *argv])
    line = error_line(code, err)
    for w in words:
        assert w in line, line
    assert tree(tmp_path) == []


def test_a_task_file_error_names_the_task_file(tmp_path, monkeypatch, no_training):
    import agents.learned.config_files as cf

    d = tmp_path / "configs"
    d.mkdir()
    (d / "Spread-v1.toml").write_text("[central]\ntimesteps = 10\nshield = \"no\"\n")
    monkeypatch.setattr(cf, "CONFIG_DIR", d)
    code, _, err = run_cli(["train", "--task", TASK, "--out", tmp_path / "run", "--quiet"])
    line = error_line(code, err)
    assert f"{d / 'Spread-v1.toml'}: [central] shield must be true or false, got 'no'" in line


# ---------------------------------------------------------------------- resume
def tiny(out: Path, **kw) -> TrainConfig:
    args = dict(estimator="prediction", n_envs=2, n_steps=10, n_epochs=1, surfacing_budget=40.0,
                env_kwargs={"mission_time": 50.0}, checkpoint_every=20)
    return TrainConfig(timesteps=40, out=str(out), **{**args, **kw})


def test_resume_of_a_finished_run_trains_nothing(tmp_path):
    from agents.learned.run import train

    out = tmp_path / "run"
    first = train(tiny(out), progress=False)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    again = train(tiny(out), resume=True, progress=False)
    assert again.finished and again.timesteps == first.timesteps
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    code, stdout, err = run_cli(["train", "--estimator", "prediction", "--n-envs", "2",
                                 "--n-steps", "10", "--n-epochs", "1", "--surfacing-budget",
                                 "40", "--mission-time", "50", "--timesteps", "40",
                                 "--checkpoint-every", "20", "--out", out, "--resume",
                                 "--quiet"])
    assert code == 0, err
    assert "finished run" in stdout and "nothing to resume" in stdout
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # a change that blocks the resume is named, the run left as it was (advice_candidates:
    # the hand-kept list of resume keys used to miss it)
    saved = json.loads((out / "train_config.json").read_text())
    (out / "train_config.json").write_text(json.dumps({**saved, "advice_candidates": True}))
    with pytest.raises(ValueError, match="--resume: advice_candidates differs"):
        prepare(tiny(out), resume=True)
    (out / "train_config.json").write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="--resume: n_steps differs"):
        prepare(tiny(out, n_steps=20), resume=True)
    # a damaged checkpoint is refused before anything changes
    (out / "model.zip").unlink()
    ck = sorted((out / "checkpoints").glob("step_*.zip"))[-1]
    ck.write_bytes(ck.read_bytes()[:-7] + b"garbage")
    with pytest.raises(ValueError, match=f"{ck}"):
        prepare(tiny(out), resume=True)


# ---------------------------------------------------------------------- property
FLAG_BAD = {
    "int": ["abc", "1.5", "", "-3", "nan", "1e400"],
    "float": ["abc", "nan", "inf", "-inf", "", "1e400", "0.1.2"],
    "choice": ["nope", "", "NONE", "Greedy"],
    "budget": ["-1", "0", "abc", "nan", "-inf", "task!"],
    "ints": ["0", "x", "-1", "1.5"],
}
TOML_BAD = {
    "int": ['"12"', "1.5", "true", "[1]", "-5"],
    "float": ['"abc"', '"0.9"', "true", "[0.1]", "nan", "inf", "-1e9"],
    "bool": ['"no"', "1", "0", '"true"', "[true]"],
    "choice": ['"nope"', "1", "true", '["greedy"]'],
    "budget": ['"soon"', "-5", "0", "true", "nan"],
    "ints": ['"big"', "[]", "[0]", "[64, -1]", "[64.5]", "64"],
    "str": ["5", "true", '""', "[1]"],
}
#: fields whose bad values the generic lists above would not make bad
SKIP = {"timesteps", "batch_size", "checkpoint_every", "teacher_search_top",
        "teacher_search_refine_episodes", "distill_iterations", "ent_coef"}


def _field_cases(kinds: dict[str, list[str]], flag: bool) -> list[tuple[str, str]]:
    out = []
    for name, m in metas(TrainConfig).items():
        if name in SKIP or (flag and not m.flag) or (not flag and not m.toml):
            continue
        for v in kinds.get(m.kind, []):
            if v in ("-3", "-5") and (m.lo is None or m.lo < -5):
                continue
            out.append((name, v))
    return out


FLAG_CASES = _field_cases(FLAG_BAD, flag=True)
TOML_CASES = _field_cases(TOML_BAD, flag=False)
NESTED_CASES = [
    "[central.teacher_search]\ndwelll = [1, 2]\n",
    "[central.teacher_search]\nthreshold_m = 0.5\n",
    "[central.teacher_search]\nthreshold_m = []\n",
    '[central.teacher_search]\nthreshold_m = ["a"]\n',
    "[central.teacher_search]\nmax_away = [0]\n",
    "[central.teacher_kwargs]\nthreshold = 1.0\n",
    "[central.teacher_kwargs]\ndwell = 0\n",
    "[central.env_kwargs]\nmission_time = 7.0\n",
    '[central.env_kwargs]\nreward_mode = "fun"\n',
    "[central.distill]\nnope = 1\n",
    "[central]\ndistill = 1\n",
    "[central\n",
    "central = 1\n",
    "surprise = 1\n",
]
GOOD_FLAGS = [[], ["--n-envs", "4"], ["--seed", "7"], ["--no-events"], ["--advice"],
              ["--scheduler", "decentralized"], ["--reference", "greedy"],
              ["--warm-start", "none"], ["--n-steps", "30"], ["--method", "ppo"]]


@st.composite
def bad_train_inputs(draw):
    """A `coopnav train` invocation with exactly one mistake (a flag's value, a config
    file's key or value, a nested table) among valid settings."""
    argv = ["--task", TASK, "--timesteps", "100"] if draw(st.booleans()) else \
        ["--timesteps", "100"]
    argv += draw(st.sampled_from(GOOD_FLAGS))
    kind = draw(st.sampled_from(["flag", "toml", "nested"]))
    text = None
    if kind == "flag":
        name, v = draw(st.sampled_from(FLAG_CASES))
        argv += [f"{flag_of(name)}={v}"]  # "=": values such as -inf are no flags
        expect = [flag_of(name)]
    elif kind == "toml":
        name, v = draw(st.sampled_from(TOML_CASES))
        text = f'task = "{TASK}"\n[central]\ntimesteps = 100\n{name} = {v}\n'
        expect = [f"[central] {name}"]
    else:
        text = f'task = "{TASK}"\n[central]\ntimesteps = 100\n' + draw(st.sampled_from(
            NESTED_CASES))
        expect = []
    return argv, text, expect


@settings(max_examples=500, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=bad_train_inputs())
def test_random_bad_train_inputs_give_one_line_and_leave_nothing(case, tmp_path_factory,
                                                                 no_training):
    argv, text, expect = case
    root = tmp_path_factory.mktemp("fuzz")
    if text is not None:
        (root / "cfg.toml").write_text(text)
        argv = [*argv, "--config", str(root / "cfg.toml")]
    code, _, err = run_cli(["train", *argv, "--out", root / "run", "--quiet"])
    line = error_line(code, err)
    for w in expect:
        assert w in line, (argv, text, line)
    if text is not None:
        assert str(root / "cfg.toml") in line or any(
            w in line for w in ("teacher_search", "teacher_kwargs", "env_kwargs")), line
    assert tree(root) == (["cfg.toml"] if text is not None else [])
