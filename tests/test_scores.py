"""Normalized task scores, the task reference files and per-episode evaluation JSON."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from agents.evaluation import METRICS, EvalResult
from agents.scores import (
    best_fixed,
    normalized_score,
    references_apply,
    references_from_results,
    score_difference,
    score_fields,
)
from coopnav_env.cli import main
from coopnav_env.metrics import ci95
from coopnav_env.tasks import (
    Task,
    TaskReferences,
    get_task,
    references_path,
    suite_tasks,
    task_references,
)

SEED = 10**9


def refs(f=(1.0, 2.0, 3.0), p=(0.5, 1.0, 1.5), seed=SEED, task="coopnav/Paper-v1"):
    return TaskReferences(task=task, seeds=tuple(range(seed, seed + len(f))), best_fixed="fig8",
                          fixed_cauv_error_m=tuple(f), privileged_cauv_error_m=tuple(p))


def result(errors, seed=SEED, name="x", surfacing=None, task="coopnav/Paper-v1"):
    e = np.asarray(errors, float)
    per = {k: np.zeros_like(e) for k in METRICS}
    per["cauv_error_m"] = e
    if surfacing is not None:
        per["surfacing_seconds"] = np.asarray(surfacing, float)
    return EvalResult(policy=name, episodes=e.size, seed=seed, env_kwargs={"task": task},
                      per_episode=per, task=task)


# ------------------------------------------------------------------------ the formula
def test_paired_score_and_ci_on_hand_made_numbers():
    r = refs()  # F = 2, P = 1
    s = normalized_score([0.8, 1.5, 2.2], [SEED, SEED + 1, SEED + 2], r)
    assert s.pairing == "paired" and s.episodes == 3
    assert s.score == pytest.approx(50.0)  # 100 * (2 - 1.5) / (2 - 1)
    d = np.array([0.2, 0.5, 0.8])  # f_j - e_j
    assert s.ci95 == pytest.approx(100 * 1.96 * np.std(d, ddof=1) / math.sqrt(3))
    assert s.text() == "50.0 ± 33.9"


def test_the_references_score_0_and_100():
    r = refs()
    fixed = normalized_score(r.fixed_cauv_error_m, r.seeds, r)
    priv = normalized_score(r.privileged_cauv_error_m, r.seeds, r)
    assert fixed.score == 0.0 and fixed.ci95 == 0.0
    assert priv.score == pytest.approx(100.0)
    assert priv.ci95 == pytest.approx(100 * ci95(np.array([0.5, 1.0, 1.5])))


def test_other_seeds_give_an_unpaired_score():
    r = refs()
    e = [0.8, 1.5, 2.2]
    s = normalized_score(e, [SEED + 10, SEED + 11, SEED + 12], r)
    assert s.pairing == "unpaired" and s.score == pytest.approx(50.0)
    assert s.ci95 == pytest.approx(100 * math.hypot(ci95(np.array(e)),
                                                    ci95(np.array([1.0, 2.0, 3.0]))))
    # a subset of the references' seeds is not their seeds either
    assert normalized_score(e[:2], [SEED, SEED + 1], r).pairing == "unpaired"


@pytest.mark.parametrize("p", [(1.0, 2.0, 3.0), (1.5, 2.5, 3.5)])  # F == P, F < P
def test_no_span_gives_no_score_and_no_nan(p):
    s = normalized_score([0.8, 1.5, 2.2], [SEED, SEED + 1, SEED + 2], refs(p=p))
    assert s.score is None and s.ci95 is None and s.pairing.startswith("undefined")
    assert s.text() == "n/a"
    d = score_difference(result([1, 2, 3]), result([1, 2, 2]), refs(p=p))
    assert d.score is None
    json.dumps(score_fields(result([0.8, 1.5, 2.2]), refs(p=p)), allow_nan=False)


def test_one_episode_has_a_score_without_ci():
    s = normalized_score([1.5], [SEED], refs(f=(2.0,), p=(1.0,)))
    assert s.score == pytest.approx(50.0) and s.ci95 is None and s.pairing == "paired"
    fields = score_fields(result([1.5]), refs(f=(2.0,), p=(1.0,)))
    json.dumps(fields, allow_nan=False)
    assert fields["score_ci95"] is None and fields["score_references"]["e_fixed_m"] == 2.0


def test_bad_errors_are_refused():
    with pytest.raises(ValueError, match="same non-zero length"):
        normalized_score([1.0, 2.0], [SEED], refs())
    with pytest.raises(ValueError, match="finite"):
        normalized_score([1.0, math.nan, 2.0], [SEED, SEED + 1, SEED + 2], refs())


def test_score_difference_is_paired_in_points():
    r = refs()
    a, b = result([0.8, 1.5, 2.2]), result([1.0, 1.9, 2.4])
    d = score_difference(a, b, r)
    assert d.pairing == "paired"
    assert d.score == pytest.approx(100 * (1.7667 - 1.5) / 1.0, abs=0.01)
    assert d.ci95 == pytest.approx(100 * ci95(np.array([0.2, 0.4, 0.2])))
    assert score_difference(a, result([1.0, 1.9, 2.4], seed=5), r).pairing == "unpaired"


def test_best_fixed_keeps_to_the_budget():
    res = {"round_robin": result([3.0, 3.0], surfacing=[0, 0]),
           "fig8": result([1.0, 1.0], surfacing=[100, 130]),   # lowest, one episode over
           "periodic": result([2.0, 2.0], surfacing=[120, 125]),
           "greedy": result([0.5, 0.5], surfacing=[0, 0])}      # not a fixed schedule
    assert best_fixed(res, 125.0) == "periodic"
    assert best_fixed(res, 130.0) == "fig8"
    assert best_fixed({"greedy": res["greedy"]}, 125.0) is None
    assert best_fixed({"fig8": res["fig8"]}, 100.0) is None


def test_references_from_results():
    res = {"round_robin": result([3.0, 3.2], surfacing=[0, 0]),
           "periodic": result([2.0, 2.2], surfacing=[100, 100]),
           "privileged": result([1.0, 1.1], surfacing=[120, 120])}
    r = references_from_results("coopnav/Paper-v1", res, command="coopnav suite ...")
    assert r.best_fixed == "periodic" and r.seeds == (SEED, SEED + 1)
    assert r.e_fixed == pytest.approx(2.1) and r.e_priv == pytest.approx(1.05)
    assert r.fixed_schedules["round_robin"]["within_budget"] is True
    assert TaskReferences.from_json(json.loads(json.dumps(r.to_json()))) == r
    with pytest.raises(ValueError, match="privileged"):
        references_from_results("coopnav/Paper-v1", {"periodic": res["periodic"]})
    with pytest.raises(ValueError, match="same seeds"):
        references_from_results("coopnav/Paper-v1", {**res, "periodic": result([2, 2], seed=7)})
    over = {"fig8": result([1.0, 1.0], surfacing=[200, 200]), "privileged": res["privileged"]}
    with pytest.raises(ValueError, match="no fixed schedule kept to the budget"):
        references_from_results("coopnav/Paper-v1", over)


# ------------------------------------------------------------------- reference files
@pytest.mark.parametrize("task", [t.id for t in suite_tasks()])
def test_every_suite_task_ships_references(task, tmp_path):
    r = task_references(task)
    assert r is not None, f"no {references_path(task)}"
    n = r.episodes
    assert n > 0 and len(r.fixed_cauv_error_m) == len(r.privileged_cauv_error_m) == n
    assert r.e_priv == pytest.approx(float(np.mean(r.privileged_cauv_error_m)))
    assert r.e_fixed == pytest.approx(float(np.mean(r.fixed_cauv_error_m)))
    assert TaskReferences.from_json(json.loads(json.dumps(r.to_json()))) == r
    t = get_task(task)
    assert r.task == t.id and r.command.startswith(f"coopnav suite --tasks {t.id} ")
    assert r.best_fixed in r.fixed_schedules and r.fixed_schedules[r.best_fixed]["within_budget"]
    best = min((n for n, v in r.fixed_schedules.items() if v["within_budget"]),
               key=lambda n: r.fixed_schedules[n]["mean_cauv_error_m"])
    assert best == r.best_fixed
    assert r.fixed_schedules[r.best_fixed]["mean_cauv_error_m"] == pytest.approx(r.e_fixed)
    assert r.e_fixed > 0 and r.e_priv > 0 and r.coopnav_version and r.commit
    assert f"--episodes {r.episodes} --seed {r.seed} " in r.command
    # a file that lacks the privileged errors is named with the field
    doc = r.to_json()
    del doc["per_episode"]["privileged_cauv_error_m"]
    p = references_path(task, tmp_path)
    p.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=rf"{re.escape(str(p))}: no 'privileged_cauv_error_m'"):
        task_references(task, tmp_path)


def test_a_user_task_has_no_references(tmp_path):
    t = Task(name="NoRefs", version=3, description="x", scenario=get_task("Paper-v1").scenario)
    assert task_references(t) is None and references_path(t).name == "NoRefs-v3.json"
    s = score_fields(result([1.0], task=None))
    assert s["score"] is None and "no task" in s["score_pairing"]


@pytest.mark.parametrize("edit, msg", [
    (lambda d: d.pop("best_fixed"), "no 'best_fixed' field"),
    (lambda d: d["per_episode"]["seed"].reverse(), "consecutive"),
    (lambda d: d["per_episode"]["fixed_cauv_error_m"].pop(), "one per seed"),
    (lambda d: d["per_episode"]["privileged_cauv_error_m"].__setitem__(0, None), "finite"),
    (lambda d: d.__setitem__("task", "coopnav/Spread-v1"), "not 'coopnav/Paper-v1'"),
])
def test_a_malformed_reference_file_names_the_file_and_field(tmp_path, edit, msg):
    doc = refs().to_json()
    edit(doc)
    (tmp_path / "Paper-v1.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=msg) as e:
        task_references("coopnav/Paper-v1", tmp_path)
    assert "Paper-v1.json" in str(e.value)
    (tmp_path / "Paper-v1.json").write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        task_references("coopnav/Paper-v1", tmp_path)


def test_references_apply_to_the_tasks_own_env_only():
    assert references_apply("coopnav/Paper-v1", {"task": "coopnav/Paper-v1"})
    assert references_apply("coopnav/Paper-v1", {"task": "coopnav/Paper-v1",
                                                 "estimator": "alg2", "surfacing_budget": 125.0})
    assert not references_apply("coopnav/Paper-v1", {"task": "coopnav/Paper-v1",
                                                     "mission_time": 60.0})
    assert not references_apply("coopnav/Paper-v1", {"task": "coopnav/Spread-v1"})
    r = result([0.8, 1.5, 2.2])
    r.env_kwargs = {"task": "coopnav/Paper-v1", "mission_time": 60.0}
    assert "env differs" in score_fields(r, refs())["score_pairing"]


# ----------------------------------------------------------------- per-episode JSON
def test_eval_result_round_trips_through_its_json():
    r = result([0.8, 1.5, 2.2], name="mine")
    r.per_episode["reward"] = np.array([-1.0, -2.5, 3.25])
    doc = json.loads(json.dumps(r.summary()))
    assert [e["seed"] for e in doc["per_episode"]] == [SEED, SEED + 1, SEED + 2]
    assert set(doc["per_episode"][0]) == {"seed", *METRICS}
    back = EvalResult.from_json(doc)
    assert (back.policy, back.seed, back.episodes, back.task) == ("mine", SEED, 3, r.task)
    for k in METRICS:
        assert np.array_equal(back.per_episode[k], r.per_episode[k])
    # a suite file's policy entry: summary plus columns
    entry = {"summary": {k: v for k, v in doc.items() if k != "per_episode"},
             "per_episode": {"seed": r.seeds.tolist(),
                             **{k: v.tolist() for k, v in r.per_episode.items()}}}
    assert np.array_equal(EvalResult.from_json(entry).per_episode["reward"],
                          r.per_episode["reward"])


@pytest.mark.parametrize("edit, msg", [
    (lambda d: d.pop("per_episode"), "needs 'per_episode'"),
    (lambda d: d["per_episode"][1].pop("reward"), "no 'reward'"),
    (lambda d: d["per_episode"][1].__setitem__("seed", 5), "seeds must be"),
    (lambda d: d["per_episode"][0].__setitem__("cauv_error_m", None), "finite"),
    (lambda d: d.__setitem__("per_episode", []), "non-empty list"),
])
def test_a_bad_evaluation_json_is_refused(edit, msg):
    doc = json.loads(json.dumps(result([0.8, 1.5]).summary()))
    edit(doc)
    with pytest.raises(ValueError, match=msg):
        EvalResult.from_json(doc)


# ------------------------------------------------------------------------- commands
def test_evaluate_json_has_per_episode_and_a_paired_score(tmp_path, capsys):
    task = "coopnav/Spread-v1"
    r = task_references(task)
    assert r.e_fixed > r.e_priv
    out = tmp_path / "e.json"
    argv = ["evaluate", "--task", task, "--policy", r.best_fixed, "--episodes",
            str(r.episodes), "--seed", str(r.seed), "--json", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == json.loads(out.read_text())
    assert len(doc["per_episode"]) == r.episodes
    assert [e["seed"] for e in doc["per_episode"]] == list(r.seeds)
    # the best fixed schedule on the references' seeds: 0 points, exactly, paired
    assert [e["cauv_error_m"] for e in doc["per_episode"]] == list(r.fixed_cauv_error_m)
    assert doc["score"] == 0.0 and doc["score_ci95"] == 0.0 and doc["score_pairing"] == "paired"
    assert doc["score_references"]["best_fixed"] == r.best_fixed
    rebuilt = EvalResult.from_json(doc)
    assert rebuilt.seed == r.seed and rebuilt.mean("cauv_error_m") == doc["mean_cauv_error_m"]
    # fewer episodes than the references: unpaired; the table prints the score line
    assert main(["evaluate", "--task", task, "--policy", "round_robin", "--episodes", "2",
                 "--seed", str(r.seed), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "score " in text and "(unpaired; 0 = " in text and "100 = privileged" in text


def test_evaluate_without_task_or_on_another_env_has_no_score(capsys):
    assert main(["evaluate", "--policy", "round_robin", "--episodes", "2", "--json",
                 "--quiet", "--mission-time", "30"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "score" not in doc and len(doc["per_episode"]) == 2
    assert main(["evaluate", "--task", "coopnav/Paper-v1", "--policy", "round_robin",
                 "--episodes", "2", "--json", "--quiet", "--mission-time", "30"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["score"] is None and "env differs" in doc["score_pairing"]


def test_tasks_command_lists_the_references(capsys):
    assert main(["tasks", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    by_id = {t["id"]: t for t in doc["tasks"]}
    for t in suite_tasks():
        ref = by_id[t.id]["references"]
        assert ref == task_references(t).to_json()
        assert len(ref["per_episode"]["privileged_cauv_error_m"]) == ref["episodes"]
    assert main(["tasks"]) == 0
    table = capsys.readouterr().out
    paper = task_references("coopnav/Paper-v1")
    assert "e_fixed (m)" in table and f"{paper.e_fixed:.3f} ({paper.best_fixed})" in table
