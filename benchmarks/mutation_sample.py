"""A sampled mutation run with mutmut's mutation operators (``pip install mutmut==2.5.1``).

    python benchmarks/mutation_sample.py [--plan core|new|all] [--only PREFIX ...]
                                         [--seed 0] [--scale 1] [--out mutants.jsonl]

Copies the tree to a temporary folder, warms a numba cache there once (running every
selected test once: they must pass unmutated), then for each module of the plan draws
mutants at random (mutmut 2's ``list_mutations`` / ``mutate``), applies one at a time and
runs that module's tests (``pytest -x``) with a fresh copy of the warm cache: numba keys
its cache by the source file's stamp, so only the mutated module recompiles. A failing
or crashing run kills the mutant; a run past ``--timeout`` seconds counts as killed too,
but is marked ``"timeout"`` (on a loaded machine, look at those again). Prints one JSON
line per mutant and ``SCORE killed/total``. ``--only`` keeps the modules whose path
starts with one of the prefixes (the draws of the others are still made, so a module's
mutants are the same with or without it): two processes over disjoint ``--only`` sets,
each in its own tree, split a sample over two cores. ``--replay FILE`` applies again only
the surviving mutants of an earlier run's JSON lines (the same file, line and index), with
the plan's tests as they are now: to check the tests written against them.

Plans: :data:`PLAN` (``core``: the estimators, the world, the env, the heuristics) and
:data:`PLAN_NEW` (``new``: the planner, the observation spec, the tasks, training and
distillation, model loading). A module's tests are pytest arguments: files, node ids,
``--deselect`` (slow property tests whose strength lies elsewhere).
A full mutmut run over these modules would take hours on 2 cores; the sample is
meant to find tests that let real bugs through.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: module -> (mutants drawn at --scale 1, its tests)
PLAN = {
    "estimators/alg2_slam_ekf.py": (8, ["tests/test_mutants.py", "tests/test_alg2_equals_cekf.py",
                                        "tests/test_estimators.py"]),
    "estimators/ekf.py": (6, ["tests/test_ekf_primitives.py", "tests/test_mutants.py",
                              "tests/test_estimators.py"]),
    "estimators/base.py": (6, ["tests/test_estimators.py", "tests/test_bad_input.py",
                               "tests/test_alg2_equals_cekf.py", "tests/test_world.py",
                               "tests/test_mutants.py"]),
    "estimators/validation.py": (8, ["tests/test_bad_input.py",
                                     "tests/test_bad_input_properties.py"]),
    "coopnav_kernels/__init__.py": (4, ["tests/test_threads.py"]),
    "estimators/cona.py": (4, ["tests/test_estimators.py", "tests/test_bad_input.py"]),
    "coopnav_env/world.py": (6, ["tests/test_world.py", "tests/test_mutants.py"]),
    "coopnav_env/env.py": (6, ["tests/test_env_api.py", "tests/test_env_behaviour.py",
                               "tests/test_mutants.py"]),
    "agents/greedy.py": (3, ["tests/test_agents.py"]),
    "agents/schedules.py": (3, ["tests/test_agents.py"]),
}
#: the newer modules: the planner, the observation spec, the tasks, training and
#: distillation, model loading (each with the tests that exercise it, fast ones first)
_PLANNER_TESTS = ["tests/test_planner_surfacing_diagnostic.py", "tests/test_robustness_mutants.py",
                  "tests/test_tasks.py",
                  "tests/test_learned_schedulers.py::test_advice_candidates_are_the_planners_"
                  "choice_set",
                  "tests/test_learned_schedulers.py::test_planner_start_values_agree_with_its_"
                  "choice",
                  "tests/test_learned_schedulers.py::test_surfacing_is_taught_only_where_the_"
                  "planner_weighs_it"]
_OBS_TESTS = ["tests/test_robustness.py::test_observation_spec_names_the_known_features_agents"
              "_and_vehicles", "tests/test_robustness_mutants.py", "tests/test_tasks.py",
              "tests/test_env_behaviour.py"]
_TASK_TESTS = ["tests/test_tasks.py", "tests/test_robustness.py::test_registered_ids_refuse_a_"
               "task_that_contradicts_them", "tests/test_robustness_mutants.py",
               "tests/test_model_files.py"]  # the shipped models' layout: the tasks' scales
_TRAIN_TESTS = ["tests/test_train_config.py", "tests/test_robustness_mutants.py",
                "tests/test_learned_schedulers.py",
                "--deselect", "tests/test_train_config.py::"
                "test_random_bad_train_inputs_give_one_line_and_leave_nothing"]
_MODEL_TESTS = ["tests/test_model_files.py", "tests/test_robustness_commands.py",
                "tests/test_robustness_mutants.py",
                "tests/test_learned_schedulers.py::test_shipped_models_load_and_record_their_"
                "training"]
PLAN_NEW = {
    "agents/planner.py": (10, _PLANNER_TESTS),
    "agents/decisions.py": (4, _PLANNER_TESTS),
    "coopnav_env/observation.py": (10, _OBS_TESTS),
    "coopnav_env/tasks/__init__.py": (7, _TASK_TESTS),
    "coopnav_env/tasks/_common.py": (2, _TASK_TESTS),
    "coopnav_env/tasks/spread.py": (1, _TASK_TESTS),
    "coopnav_env/tasks/heterogeneous.py": (1, _TASK_TESTS),
    "coopnav_env/tasks/large_team.py": (1, _TASK_TESTS),
    "coopnav_env/tasks/long_cycle.py": (1, _TASK_TESTS),
    "agents/learned/schema.py": (5, _TRAIN_TESTS),
    "agents/learned/config.py": (5, _TRAIN_TESTS),
    "agents/learned/config_files.py": (2, _TRAIN_TESTS),
    "agents/learned/plan.py": (2, _TRAIN_TESTS),
    "agents/learned/distill.py": (4, _TRAIN_TESTS),
    "agents/learned/ppo.py": (2, _TRAIN_TESTS),
    "agents/learned/teacher.py": (2, _TRAIN_TESTS),
    "agents/learned/artifacts.py": (6, _MODEL_TESTS),
    "agents/learned/policy.py": (3, _MODEL_TESTS),
}
PLANS = {"core": PLAN, "new": PLAN_NEW, "all": {**PLAN, **PLAN_NEW}}


def _pytest(tree: Path, tests: list[str], cache: str, timeout: float):
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": cache,
           "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0"}
    return subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                           "-W", "ignore", *tests], cwd=tree, env=env, capture_output=True,
                          text=True, timeout=timeout)


def main() -> None:
    from mutmut import Context, list_mutations, mutate

    p = argparse.ArgumentParser()
    p.add_argument("--plan", choices=tuple(PLANS), default="core")
    p.add_argument("--only", nargs="+", default=None, metavar="PREFIX",
                   help="mutate only the plan's modules whose path starts with one of these")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiply the sample sizes")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds per mutant")
    p.add_argument("--out", default=None, help="also write the JSON lines here")
    p.add_argument("--replay", default=None, metavar="FILE",
                   help="re-run only the surviving mutants of these JSON lines")
    p.add_argument("--tests", nargs="+", default=None, metavar="PYTEST_ARG",
                   help="run these tests for every module instead of the plan's (with "
                        "--replay: whether the tests written against the survivors kill them)")
    args = p.parse_args()
    plan = PLANS[args.plan]
    if args.tests:
        plan = {m: (k, list(args.tests)) for m, (k, _) in plan.items()}
    replay = None
    if args.replay:
        rows = [json.loads(ln) for ln in open(args.replay) if ln.startswith('{"file"')]
        replay = {(r["file"], r["line"], r["index"]) for r in rows if not r["killed"]}
        args.only = sorted({f for f, _, _ in replay}) or ["-"]
    mine = [m for m in plan if args.only is None or m.startswith(tuple(args.only))]
    if not mine:
        sys.exit(f"--only {' '.join(args.only)}: no module of the plan matches")
    work = Path(tempfile.mkdtemp(prefix="coopnav-mut-"))
    tree = work / "tree"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".git", "__pycache__", "results",
                                                              "runs", "mutants*"))
    warm = str(work / "numba-warm")
    every: list[str] = []
    skip: list[str] = []
    for m in mine:  # the union of the modules' tests, in the plan's order
        tests = plan[m][1]
        for i, t in enumerate(tests):
            if i and tests[i - 1] == "--deselect":
                skip += [] if t in skip else ["--deselect", t]
            elif t != "--deselect" and t not in every:
                every.append(t)
    every += skip
    t0 = time.time()
    base = _pytest(tree, every, warm, 4 * 3600)
    if base.returncode:
        sys.exit(f"the tests fail without mutants:\n{base.stdout[-2000:]}")
    print(json.dumps({"baseline": every, "seconds": round(time.time() - t0)}), flush=True)
    rng = random.Random(args.seed)
    out = open(args.out, "w") if args.out else None
    killed = total = 0
    for path, (k, tests) in plan.items():
        f = tree / path
        src = f.read_text()
        muts = list_mutations(Context(source=src, filename=path, dict_synonyms=[]))
        drawn = rng.sample(muts, min(len(muts), max(1, round(k * args.scale))))
        if replay is not None:
            drawn = [m for m in muts if (path, m.line_number, m.index) in replay]
        if path not in mine:
            continue
        for mid in drawn:
            new, _ = mutate(Context(source=src, filename=path, dict_synonyms=[],
                                    mutation_id=mid))
            diff = [ln for ln in difflib.unified_diff(src.splitlines(), new.splitlines(),
                                                      lineterm="", n=0)
                    if ln[:1] in "+-" and ln[:3] not in ("+++", "---")]
            f.write_text(new)
            cache = str(work / "numba-mutant")
            shutil.rmtree(cache, ignore_errors=True)
            shutil.copytree(warm, cache)
            t0 = time.time()
            try:
                r = _pytest(tree, tests, cache, args.timeout)
                dead = r.returncode != 0
                why = next((ln for ln in r.stdout.splitlines() if ln.startswith("FAILED")),
                           f"rc={r.returncode}")
            except subprocess.TimeoutExpired:
                dead, why = True, "timeout"
            f.write_text(src)
            killed += dead
            total += 1
            row = json.dumps({"file": path, "line": mid.line_number, "index": mid.index,
                              "diff": diff, "killed": dead, "by": why[:160],
                              "seconds": round(time.time() - t0)})
            print(row, flush=True)
            if out:
                out.write(row + "\n")
                out.flush()
    print(f"SCORE {killed}/{total}", flush=True)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
