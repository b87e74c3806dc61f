"""The task suite: every reference policy on every task, in resumable chunks, on local
processes or on Ray, with normalized scores.

The suite runs the reference ladder (round robin, Fig. 8, periodic surfacing at the
budget, greedy, the look-ahead planner, the privileged reference; optionally policies
of your own) on every task of :func:`coopnav_env.tasks.suite_tasks` over the same
seeded evaluation episodes (seeds ``10**9 ..``, never used in training).

**Chunks.** The work is cut into (task, policy, episode range) chunks, run by
:func:`coopnav_env.sweep.run_chunks` (the machinery of ``coopnav sweep``): finished
chunks are written atomically to ``OUT/chunks/`` and an interrupted run resumes
without recomputing them. A chunk builds its policy with the suite's *policy seed*
(never an episode seed) and evaluates it with :func:`agents.evaluation.evaluate_policy`
on its episode range, so an episode's result depends on its seed and the policy seed
alone wherever the policy is batch-independent; the backends and any chunking then
give identical per-episode results.

**Outputs** (from the merged chunks): ``OUT/<Name>-v<version>.json`` per task (each
policy's summary, score and per-episode metrics; :meth:`EvalResult.from_json` reads a
policy's entry), ``OUT/suite.md`` (the tables), and on request the task reference files
(:func:`write_references`), the docs page's tables (``<!-- suite-tables -->``), the
README's headline table (``<!-- suite-headline -->``) and one picture per task (the
tables and their writers are :mod:`agents.suite_tables`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import math
import shlex
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coopnav_env import __version__
from coopnav_env.io import atomic_write_json
from coopnav_env.tasks import (
    FIXED_SCHEDULES,
    TaskReferences,
    get_task,
    references_path,
    task_references,
)
from estimators.validation import integer

from .evaluation import evaluate_policy
from .registry import make_policy
from .results import EvalResult
from .scores import references_from_results, score_fields
from .suite_tables import headline_table

__all__ = ["SuiteSpec", "REFERENCE_POLICIES", "REFERENCE_INPUTS", "plan_chunks", "run_chunk",
           "run_suite", "suite_references", "write_references", "reference_command",
           "code_commit", "headline_markdown"]

#: the reference ladder, in table order
REFERENCE_POLICIES = ("round_robin", "fig8", "periodic", "greedy", "planner", "privileged")
#: the policies the reference files need
REFERENCE_INPUTS = FIXED_SCHEDULES + ("privileged",)


@dataclass(frozen=True)
class SuiteSpec:
    """What a suite run computes (validated on construction).

    Parameters
    ----------
    tasks : tuple of str
        Task ids.
    policies : tuple of str
        Registered policy names or model ``.zip`` paths (made absolute).
    episodes, seed : int
        Episodes per (task, policy), seeds ``seed .. seed + episodes - 1``.
    policy_seed : int
        Every policy's own seed.
    chunk_episodes : int
        Episodes per chunk (the unit of work, of parallelism and of resume).
    n_envs : int
        Copies simulated at once within a chunk (at most ``chunk_episodes``).
    mission_time : float, optional
        Shortens every task's episodes (seconds; a smoke test). The references and
        scores then do not apply.
    imports : tuple of str
        Modules every chunk imports first (where your ``register_policy`` calls are,
        so that worker processes and Ray workers know your policies).
    """

    tasks: tuple[str, ...]
    policies: tuple[str, ...] = REFERENCE_POLICIES
    episodes: int = 100
    seed: int = 10**9
    policy_seed: int = 0
    chunk_episodes: int = 25
    n_envs: int = 100
    mission_time: float | None = None
    imports: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        integer("episodes", self.episodes, 1)
        integer("seed", self.seed, 0)
        integer("policy_seed", self.policy_seed, 0)
        integer("chunk_episodes", self.chunk_episodes, 1)
        integer("n_envs", self.n_envs, 1)
        if not self.tasks:
            raise ValueError("tasks must name at least one task (coopnav tasks lists them)")
        if not self.policies:
            raise ValueError("policies must name at least one policy")
        dup = sorted({p for p in self.policies if self.policies.count(p) > 1})
        if dup:
            raise ValueError(f"policies: {', '.join(dup)} given twice")
        if self.mission_time is not None and not (
                isinstance(self.mission_time, (int, float)) and self.mission_time > 0
                and math.isfinite(self.mission_time)):
            raise ValueError(f"mission_time must be a positive number of seconds, got "
                             f"{self.mission_time!r}")

    def env(self, task: str) -> dict[str, Any]:
        """The env arguments of ``task`` in this suite."""
        kw: dict[str, Any] = {"task": get_task(task).id}
        if self.mission_time is not None:
            kw["mission_time"] = float(self.mission_time)
        return kw


def policy_kwargs(name: str) -> dict[str, Any]:
    """Constructor arguments of a suite policy (``periodic`` spreads the task's budget)."""
    return {"surfacing_seconds_per_hour": "budget"} if name == "periodic" else {}


def _label(name: str) -> str:
    """A policy's name in the tables and files (a model path by its folder and file)."""
    if name.endswith(".zip"):
        p = Path(name)
        return f"{p.parent.name}/{p.name}" if p.parent.name else p.name
    return name


def plan_chunks(spec: SuiteSpec) -> list[dict[str, Any]]:
    """Every (task, policy, episode range) chunk as a picklable dict with a stable id,
    the costliest first (the search policies, then the longer missions)."""
    chunks = []
    for task in spec.tasks:
        for name in spec.policies:
            for start in range(0, spec.episodes, spec.chunk_episodes):
                n = min(spec.chunk_episodes, spec.episodes - start)
                c = {"task": get_task(task).id, "env": spec.env(task), "policy": name,
                     "kwargs": policy_kwargs(name), "policy_seed": spec.policy_seed,
                     "seed": spec.seed + start, "episodes": n, "n_envs": min(spec.n_envs, n),
                     "imports": list(spec.imports)}
                c["id"] = hashlib.sha1(json.dumps(c, sort_keys=True).encode()).hexdigest()[:16]
                chunks.append(c)

    def cost(c):
        t = get_task(c["task"])
        return (c["policy"] in ("planner", "privileged"), t.mission_time / t.observation_time)
    return sorted(chunks, key=cost, reverse=True)


@functools.lru_cache(maxsize=1)
def code_commit() -> str:
    """The git commit of this checkout (``+dirty`` with uncommitted changes to tracked
    files), or ``"unknown"`` outside a git checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], check=True,
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], check=True, capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def run_chunk(chunk: dict[str, Any]) -> dict[str, Any]:
    """Run one chunk (a worker's job): its policy, made with the suite's policy seed,
    over its episodes; returns the per-episode metrics."""
    for module in chunk.get("imports", ()):
        importlib.import_module(module)
    pol = make_policy(chunk["policy"], chunk["env"], seed=chunk["policy_seed"],
                      **chunk["kwargs"])
    r = evaluate_policy(pol, episodes=chunk["episodes"], seed=chunk["seed"],
                        env_kwargs=chunk["env"], n_envs=chunk["n_envs"], progress=False,
                        name=_label(chunk["policy"]))
    return {"id": chunk["id"], "task": chunk["task"], "policy": chunk["policy"],
            "seed": chunk["seed"], "episodes": chunk["episodes"],
            "per_episode": {k: v.tolist() for k, v in r.per_episode.items()},
            "decision_ms": r.decision_ms, "wall_seconds": r.seconds, "commit": code_commit()}


def _merge(spec: SuiteSpec, chunks: Sequence[dict[str, Any]]) -> dict[str, dict[str, EvalResult]]:
    out: dict[str, dict[str, EvalResult]] = {}
    for task in spec.tasks:
        tid = get_task(task).id
        out[tid] = {}
        for name in spec.policies:
            mine = sorted((c for c in chunks if c["task"] == tid and c["policy"] == name),
                          key=lambda c: c["seed"])
            per = {k: np.concatenate([np.asarray(c["per_episode"][k], float) for c in mine])
                   for k in mine[0]["per_episode"]}
            n = np.array([c["episodes"] for c in mine], float)
            r = EvalResult(policy=_label(name), episodes=int(n.sum()), seed=spec.seed,
                           env_kwargs=spec.env(tid), per_episode=per, task=tid,
                           seconds=float(sum(c["wall_seconds"] for c in mine)),
                           decision_ms=float(np.dot(n, [c["decision_ms"] for c in mine])
                                             / n.sum()))
            out[tid][r.policy] = r
    return out


def validate_spec(spec: SuiteSpec) -> None:
    """Build every (task, policy) once, before any work: unknown names, missing models, a
    model on seeds it was trained on or on another task's env fail here."""
    for module in spec.imports:
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise ValueError(f"--import {module}: cannot import it ({e})") from None
    from .commands.evaluate import check_training_seeds, policy_model_meta

    for task in spec.tasks:
        tid = get_task(task).id
        for name in spec.policies:
            meta = policy_model_meta(name, tid)
            if meta is not None:
                check_training_seeds(meta, spec.seed, spec.episodes)
                trained = (meta.get("env_arguments") or {}).get("task")
                if name.endswith(".zip") and trained != tid:
                    hint = f"; pass --tasks {trained}" if trained else ""
                    raise ValueError(f"policy {name}: a model trained on "
                                     f"{trained or 'the v0 env'} cannot run on {tid}{hint}")
            make_policy(name, spec.env(task), seed=spec.policy_seed, **policy_kwargs(name))


def run_suite(spec: SuiteSpec, out: str | Path, backend: str = "local",
              workers: int | None = None, progress: bool = True, redo: bool = False
              ) -> dict[str, dict[str, EvalResult]]:
    """Run (or resume) the suite; returns ``{task id: {policy: EvalResult}}`` and writes
    ``OUT/<Name>-v<version>.json`` per task.

    ``redo``: recompute the chunks of this spec even where ``OUT/chunks`` has them
    (after a change of the code; chunk ids name what a chunk computes, not the code).
    """
    from coopnav_env.sweep import check_backend, run_chunks

    check_backend(backend)
    validate_spec(spec)
    code_commit()  # the commit the run starts from (cached: what the files will record)
    out = Path(out)
    chunks = plan_chunks(spec)
    if redo:
        for c in chunks:
            (out / "chunks" / f"{c['id']}.json").unlink(missing_ok=True)
    done = run_chunks(chunks, run_chunk, out / "chunks", backend, workers, progress,
                      desc="suite")
    merged = [done[c["id"]] for c in chunks]
    commits = sorted({c.get("commit", "unknown") for c in merged})
    results = _merge(spec, merged)
    for tid, res in results.items():
        refs = suite_references(tid, res, spec)
        t = get_task(tid)
        doc = {"task": tid, "episodes": spec.episodes, "seed": spec.seed,
               "policy_seed": spec.policy_seed, "env": spec.env(tid), "commits": commits,
               "references": None if refs is None else refs.to_json(), "policies": {}}
        for name, r in res.items():
            summary = r.summary()
            del summary["per_episode"]
            summary.update(score_fields(r, refs) if refs is not None else {})
            doc["policies"][name] = {"summary": summary, "per_episode": {
                "seed": r.seeds.tolist(), **{k: v.tolist() for k, v in r.per_episode.items()}}}
        atomic_write_json(out / f"{t.name}-v{t.version}.json", doc)
    return results


def reference_command(spec: SuiteSpec, task: str) -> str:
    """The command that makes ``task``'s reference file alone, as this suite made it."""
    return shlex.join(["coopnav", "suite", "--tasks", get_task(task).id, "--policies",
                       *REFERENCE_INPUTS, "--episodes", str(spec.episodes), "--seed",
                       str(spec.seed), "--policy-seed", str(spec.policy_seed),
                       "--chunk-episodes", str(spec.chunk_episodes), "--n-envs",
                       str(spec.n_envs), "--write-references"])


def suite_references(task: str, results: Mapping[str, EvalResult], spec: SuiteSpec
                     ) -> TaskReferences | None:
    """The references the tables score against: this run's own (when it ran the fixed
    schedules and the privileged reference on the task's own env), else the ones that
    ship with the task (when the env is the task's), else None."""
    if spec.mission_time is not None:
        return None
    if "privileged" in results and any(n in results for n in FIXED_SCHEDULES):
        try:
            return _own_references(task, results, spec)
        except ValueError:  # no fixed schedule within the budget
            return None
    return task_references(task)


def _own_references(task: str, results: Mapping[str, EvalResult], spec: SuiteSpec
                    ) -> TaskReferences:
    return references_from_results(task, results, policy_seed=spec.policy_seed,
                                   command=reference_command(spec, task),
                                   coopnav_version=__version__, commit=code_commit())


def write_references(spec: SuiteSpec, results: Mapping[str, Mapping[str, EvalResult]],
                     folder: str | Path | None = None) -> list[Path]:
    """Write each task's reference file (``FOLDER/<Name>-v<version>.json``; default: the
    package's ``coopnav_env/tasks/references``) from this run's results."""
    paths = []
    for tid, res in results.items():
        path = references_path(tid, folder)
        atomic_write_json(path, _own_references(tid, res, spec).to_json())
        paths.append(path)
    return paths


def headline_markdown(results: Mapping[str, Mapping[str, EvalResult]],
                      refs: Mapping[str, TaskReferences | None], spec: SuiteSpec) -> str:
    """The headline table and a sentence saying how it was made."""
    return (headline_table(results, refs) + "\n\n"
            f"Mean CAUV error (m) over {spec.episodes} episodes from seed {spec.seed}, the same "
            f"seeds for every policy; score 0 = the best fixed schedule within the budget, "
            f"100 = the privileged reference, with paired 95 % CIs. Made by `coopnav suite` "
            f"(commit {code_commit()[:12]}); the full tables are in docs/results/suite.md.")
