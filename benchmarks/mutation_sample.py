"""A sampled mutation run with mutmut's mutation operators (``pip install mutmut==2.5.1``).

    python benchmarks/mutation_sample.py [--plan core|new|all] [--seed 0] [--scale 1]
                                         [--out mutants.jsonl]

Copies the tree to a temporary folder, warms a numba cache there once (running every
selected test, which also times each module's tests), then for each module of the plan
draws mutants at random (mutmut 2's ``list_mutations`` / ``mutate``), applies one at a
time and runs that module's tests (``pytest -x``) with a fresh copy of the warm cache:
numba keys its cache by the source file's stamp, so only the mutated module recompiles.
A failing or crashing run kills the mutant; a run that exceeds its timeout
(``--timeout-factor`` times the module's tests' unmutated time, at least
``--min-timeout`` s) counts as killed too, but is marked ``"timeout"`` so that a loaded
machine's slowness can be told apart. Prints one JSON line per mutant and
``SCORE killed/total``.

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
    "agents/heuristic.py": (3, ["tests/test_agents.py"]),
    "agents/schedules.py": (3, ["tests/test_agents.py"]),
}
#: the newer modules: the planner, the observation spec, the tasks, training and
#: distillation, model loading
_TRAIN_TESTS = ["tests/test_train_config.py", "tests/test_learned_schedulers.py",
                "--deselect", "tests/test_train_config.py::"
                "test_random_bad_train_inputs_give_one_line_and_leave_nothing"]
_MODEL_TESTS = ["tests/test_model_files.py", "tests/test_robustness_commands.py",
                "tests/test_learned_schedulers.py"]
PLAN_NEW = {
    "agents/planner.py": (10, ["tests/test_tasks.py", "tests/test_planner_surfacing_diagnostic.py",
                               "tests/test_batch_independence.py",
                               "tests/test_learned_schedulers.py"]),
    "agents/decisions.py": (4, ["tests/test_tasks.py", "tests/test_planner_surfacing_diagnostic.py",
                                "tests/test_learned_schedulers.py"]),
    "coopnav_env/observation.py": (10, ["tests/test_env_behaviour.py", "tests/test_tasks.py",
                                        "tests/test_robustness.py", "tests/test_agents.py"]),
    "coopnav_env/tasks/__init__.py": (7, ["tests/test_tasks.py", "tests/test_robustness.py"]),
    "coopnav_env/tasks/_common.py": (2, ["tests/test_tasks.py"]),
    "coopnav_env/tasks/spread.py": (1, ["tests/test_tasks.py"]),
    "coopnav_env/tasks/heterogeneous.py": (1, ["tests/test_tasks.py"]),
    "coopnav_env/tasks/large_team.py": (1, ["tests/test_tasks.py"]),
    "coopnav_env/tasks/long_cycle.py": (1, ["tests/test_tasks.py"]),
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
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiply the sample sizes")
    p.add_argument("--timeout-factor", type=float, default=4.0,
                   help="a mutant's timeout: this times its tests' unmutated time")
    p.add_argument("--min-timeout", type=float, default=120.0, help="seconds")
    p.add_argument("--out", default=None, help="also write the JSON lines here")
    args = p.parse_args()
    plan = PLANS[args.plan]
    work = Path(tempfile.mkdtemp(prefix="coopnav-mut-"))
    tree = work / "tree"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".git", "__pycache__", "results",
                                                              "runs", "mutants*"))
    warm = str(work / "numba-warm")
    baseline: dict[tuple[str, ...], float] = {}  # a module's tests -> unmutated seconds
    for tests in dict.fromkeys(tuple(t) for _, t in plan.values()):
        t0 = time.time()
        base = _pytest(tree, list(tests), warm, 3600)
        if base.returncode:
            sys.exit(f"the tests fail without mutants ({' '.join(tests)}):\n"
                     f"{base.stdout[-2000:]}")
        baseline[tests] = time.time() - t0
        print(json.dumps({"baseline": list(tests), "seconds": round(baseline[tests])}),
              flush=True)
    rng = random.Random(args.seed)
    out = open(args.out, "w") if args.out else None
    killed = total = 0
    for path, (k, tests) in plan.items():
        f = tree / path
        src = f.read_text()
        muts = list_mutations(Context(source=src, filename=path, dict_synonyms=[]))
        limit = max(args.min_timeout, args.timeout_factor * baseline[tuple(tests)])
        for mid in rng.sample(muts, min(len(muts), max(1, round(k * args.scale)))):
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
                r = _pytest(tree, tests, cache, limit)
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
