"""A sampled mutation run with mutmut's mutation operators (``pip install mutmut==2.5.1``).

    python benchmarks/mutation_sample.py [--seed 0] [--scale 1] [--out mutants.jsonl]

Copies the tree to a temporary folder, warms a numba cache there once, then for
each module of :data:`PLAN` draws mutants at random (mutmut 2's ``list_mutations``
/ ``mutate``), applies one at a time and runs that module's tests (``pytest -x``)
with a fresh copy of the warm cache: numba keys its cache by the source file's
stamp, so only the mutated module recompiles. A failing, crashing or hanging run
kills the mutant. Prints one JSON line per mutant and ``SCORE killed/total``.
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


def _pytest(tree: Path, tests: list[str], cache: str, timeout: float):
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": cache}
    return subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                           "-W", "ignore", *tests], cwd=tree, env=env, capture_output=True,
                          text=True, timeout=timeout)


def main() -> None:
    from mutmut import Context, list_mutations, mutate

    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiply the sample sizes")
    p.add_argument("--out", default=None, help="also write the JSON lines here")
    args = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="coopnav-mut-"))
    tree = work / "tree"
    shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(".git", "__pycache__", "results",
                                                              "runs", "mutants*"))
    warm = str(work / "numba-warm")
    every = sorted({t for _, tests in PLAN.values() for t in tests})
    base = _pytest(tree, every, warm, 3600)
    if base.returncode:
        sys.exit(f"the tests fail without mutants:\n{base.stdout[-2000:]}")
    rng = random.Random(args.seed)
    out = open(args.out, "w") if args.out else None
    killed = total = 0
    for path, (k, tests) in PLAN.items():
        f = tree / path
        src = f.read_text()
        muts = list_mutations(Context(source=src, filename=path, dict_synonyms=[]))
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
                r = _pytest(tree, tests, cache, 600)
                dead = r.returncode != 0
                why = next((ln for ln in r.stdout.splitlines() if ln.startswith("FAILED")),
                           f"rc={r.returncode}")
            except subprocess.TimeoutExpired:
                dead, why = True, "timeout"
            f.write_text(src)
            killed += dead
            total += 1
            row = json.dumps({"file": path, "line": mid.line_number, "diff": diff,
                              "killed": dead, "by": why[:160],
                              "seconds": round(time.time() - t0)})
            print(row, flush=True)
            if out:
                out.write(row + "\n")
    print(f"SCORE {killed}/{total}", flush=True)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
