"""Parameter sweeps cut into batched chunks, on local processes or on Ray.

A sweep is a TOML file::

    preset = "paper_table1"        # base scenario (any preset)
    runs = 100                     # Monte Carlo runs per grid point and seed
    chunk_runs = 50                # runs per task (one batched World each)
    seeds = [0]                    # independent experiments
    estimators = ["alg1", "alg2"]  # or a grid axis "estimator"

    [grid]                         # any scenario field, dotted for nested ones
    observation_time = [2.0, 5.0, 10.0]
    n_auvs = [3, 4]
    "acoustic.outlier_prob" = [0.0, 0.1]

    [scenario]                     # optional fixed overrides of the preset
    duration = 300.0
    "acoustic.outlier_max" = 20.0  # outliers are too long by U(0, 20) m

Every (grid point, seed, run range) is one task that runs all estimators on one
batched world (they share truth and noise). A task's result depends only on
its own description (runs draw from ``SeedSequence(seed, spawn_key=(run,))``),
so the local and the Ray backend give identical numbers and any chunking gives
the same per-run errors. Finished chunks are written atomically to
``OUT/chunks/``; an interrupted sweep resumes without recomputing them. The
merged table goes to ``OUT/sweep.csv`` and ``OUT/sweep.json``.

:func:`run_chunks` is that machinery on its own (chunk files, resume, local processes or
Ray) for any picklable chunk function: the task suite (``coopnav suite``) runs on it too.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from estimators.validation import integer

from .config import ScenarioConfig, load_toml, nest, preset, read_toml
from .io import atomic_write_json, atomic_write_text
from .metrics import ci95, summarize

__all__ = ["SweepSpec", "load_sweep", "plan_tasks", "run_task", "run_sweep", "run_chunks",
           "check_backend"]

_TOP_KEYS = {"preset", "config", "runs", "chunk_runs", "seeds", "estimators", "grid", "scenario"}


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep description (see the module docstring)."""

    base: dict[str, Any]  # {"preset": name} or {"config": path}
    scenario: dict[str, Any]
    grid: dict[str, list]
    estimators: tuple[str, ...]
    runs: int
    chunk_runs: int
    seeds: tuple[int, ...]


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and check a sweep file; every grid point is built (and validated) up front.

    Raises
    ------
    ValueError
        One line naming the file and the key (or the scenario field) that is wrong.
    """
    path = Path(path)
    data = read_toml(path, "sweep file")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ValueError(f"{path}: unknown sweep keys {sorted(unknown)}; allowed: "
                         f"{sorted(_TOP_KEYS)}")
    for key in ("grid", "scenario"):
        if not isinstance(data.get(key, {}), dict):
            raise ValueError(f"{path}: {key} must be a table ([{key}] with field = value "
                             f"lines), got {data[key]!r}")
    for key in ("preset", "config"):
        if key in data and not isinstance(data[key], str):
            raise ValueError(f"{path}: {key} must be a string (a preset name or a TOML "
                             f"path), got {data[key]!r}")
    grid = dict(data.get("grid", {}))
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise ValueError(f"{path}: grid.{k} must be a non-empty list, got {v!r}")
    est = grid.pop("estimator", None) or data.get("estimators")
    if not est or not isinstance(est, list) or not all(isinstance(e, str) for e in est):
        raise ValueError(f"{path}: estimators must be a non-empty list of names (top-level "
                         f"'estimators' or grid axis 'estimator'), got {est!r}")
    runs = data.get("runs", 100)
    chunk = data.get("chunk_runs", min(runs, 100) if isinstance(runs, int) else 100)
    for name, v in (("runs", runs), ("chunk_runs", chunk)):
        integer(f"{path}: {name}", v, 1)
    seeds = data.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = [seeds]
    if not isinstance(seeds, list) or not seeds or not all(
            isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise ValueError(f"{path}: seeds must be a non-negative integer or a non-empty list "
                         f"of them, got {seeds!r}")
    base = {"config": str(path.parent / data["config"])} if "config" in data else {
        "preset": data.get("preset", "paper_table1")}
    spec = SweepSpec(base=base, scenario=dict(data.get("scenario", {})), grid=grid,
                     estimators=tuple(est), runs=runs, chunk_runs=chunk, seeds=tuple(seeds))
    from estimators import available

    bad = [e for e in spec.estimators if e not in available()]
    if bad:
        raise ValueError(f"{path}: estimators {bad} are not registered; available: "
                         f"{available()}")
    try:
        for point in _points(spec):  # validate every grid point up front
            _scenario(spec, point)
    except ValueError as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    return spec


def _points(spec: SweepSpec) -> list[dict[str, Any]]:
    keys = list(spec.grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(spec.grid[k] for k in keys))]


def _scenario(spec: SweepSpec, point: dict[str, Any]):
    base = load_toml(spec.base["config"]) if "config" in spec.base else preset(
        spec.base["preset"])
    cfg = ScenarioConfig.from_dict(nest(spec.scenario), base=base)
    point = dict(point)
    obs = point.get("observation_time")
    # the guard time follows a short slot; a slot that is not a positive number is left to
    # the check of observation_time itself (it names the real field)
    if isinstance(obs, (int, float)) and not isinstance(obs, bool) and obs > 0 \
            and "acoustic.guard_time" not in point:
        guard = min(cfg.acoustic.guard_time, round(0.5 * float(obs) / cfg.dt) * cfg.dt)
        if guard == 0 and math.isfinite(cfg.acoustic.sound_speed):
            raise ValueError(f"grid observation_time={obs:g} leaves no guard time: with a "
                             f"finite acoustic.sound_speed the slot must be at least 2 dt = "
                             f"{2 * cfg.dt:g} s (the guard time, half the slot at most, is a "
                             f"multiple of dt > 0); or set acoustic.sound_speed = inf")
        point["acoustic.guard_time"] = guard
    return ScenarioConfig.from_dict(nest(point), base=cfg)


def plan_tasks(spec: SweepSpec) -> list[dict[str, Any]]:
    """Every chunk as a picklable task dict with a stable id."""
    tasks = []
    for point in _points(spec):
        for seed in spec.seeds:
            for start in range(0, spec.runs, spec.chunk_runs):
                n = min(spec.chunk_runs, spec.runs - start)
                task = {"base": spec.base, "scenario": spec.scenario, "point": point,
                        "seed": seed, "run_offset": start, "runs": n,
                        "estimators": list(spec.estimators)}
                key = json.dumps(task, sort_keys=True)
                task["id"] = hashlib.sha1(key.encode()).hexdigest()[:16]
                tasks.append(task)
    return tasks


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one chunk; returns per-run CAUV and mean-FAUV errors per estimator."""
    from .runner import run_monte_carlo

    spec = SweepSpec(base=task["base"], scenario=task["scenario"], grid={},
                     estimators=tuple(task["estimators"]), runs=task["runs"],
                     chunk_runs=task["runs"], seeds=(task["seed"],))
    cfg = _scenario(spec, task["point"])
    res = run_monte_carlo(cfg, task["estimators"], runs=task["runs"], seed=task["seed"],
                          run_offset=task["run_offset"], progress=False)
    return {"id": task["id"], "point": task["point"], "seed": task["seed"],
            "run_offset": task["run_offset"], "runs": task["runs"],
            "errors": {n: {"cauv": res.err[n][:, 0].tolist(),
                           "fauv": res.err[n][:, 1:].mean(axis=1).tolist(),
                           "nees_cauv": res.nees[n][:, 0].tolist()}
                       for n in task["estimators"]}}


def _merge(spec: SweepSpec, chunks: list[dict]) -> list[dict[str, Any]]:
    rows = []
    for point in _points(spec):
        for seed in spec.seeds:
            mine = sorted((c for c in chunks if c["point"] == point and c["seed"] == seed),
                          key=lambda c: c["run_offset"])
            for est in spec.estimators:
                cauv = np.concatenate([c["errors"][est]["cauv"] for c in mine])
                fauv = np.concatenate([c["errors"][est]["fauv"] for c in mine])
                s = summarize(cauv)
                rows.append({**point, "seed": seed, "estimator": est, "runs": len(cauv),
                             "cauv_mean_error_m": s["mean_error_m"],
                             "cauv_variance": s["variance"], "cauv_ci95_m": ci95(cauv),
                             "fauv_mean_error_m": float(fauv.mean())})
    return rows


def _worker_init() -> None:  # keep each worker single-threaded (2 cores, many processes)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from coopnav_kernels import set_threads

    set_threads(1)  # the processes already use the cores (results do not depend on it)


def check_backend(backend: str) -> None:
    """ValueError unless ``backend`` is ``"local"`` or an installed ``"ray"`` (call it before
    anything is written)."""
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    if backend == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise ValueError("backend 'ray' needs the distributed extra: "
                             "pip install 'coopnav[distributed]'")


def run_chunks(tasks: list[dict[str, Any]], run: Callable[[dict[str, Any]], dict[str, Any]],
               chunk_dir: str | Path, backend: str = "local", workers: int | None = None,
               progress: bool = True, desc: str = "sweep") -> dict[str, dict[str, Any]]:
    """Run (or resume) independent chunks on local processes or on Ray.

    Parameters
    ----------
    tasks : list of dict
        Picklable chunk descriptions, each with a stable ``"id"`` (a hash of the
        description: the same chunk always gets the same id).
    run : callable
        ``run(task) -> result``, a module-level function (pickled by reference); the
        result is a JSON-able dict with the task's ``"id"``. A result must depend on
        its task alone, so that the backends and any chunking agree.
    chunk_dir : str or Path
        Finished chunks are written here atomically as ``ID.json`` as soon as they
        come back; those already there are loaded, not recomputed (resume).
    backend : ``"local"`` or ``"ray"``
        Local: ``workers`` processes (1: in this process); Ray: the running cluster
        or a local one with ``workers`` CPUs.
    workers : int, optional
        Worker processes / Ray CPUs (default: every core).
    progress : bool
        A bar over the chunks on stderr.
    desc : str
        The bar's label.

    Returns
    -------
    dict
        Chunk id -> result, for every task.
    """
    check_backend(backend)
    chunk_dir = Path(chunk_dir)
    chunk_dir.mkdir(parents=True, exist_ok=True)
    done = {}
    for t in tasks:
        f = chunk_dir / f"{t['id']}.json"
        if f.exists():
            try:
                done[t["id"]] = json.loads(f.read_text())
            except json.JSONDecodeError:  # never written half (atomic), but be safe
                f.unlink()
    todo = [t for t in tasks if t["id"] not in done]
    from .runner import progress_bar

    bar = progress_bar(len(tasks), f"{desc} ({backend})", progress)
    bar.update(len(done))

    def keep(result):
        atomic_write_json(chunk_dir / f"{result['id']}.json", result)
        done[result["id"]] = result
        bar.update(1)

    try:
        if todo and backend == "local":
            workers = workers or os.cpu_count() or 1
            if workers == 1:
                for t in todo:
                    keep(run(t))
            else:
                with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init) as ex:
                    futs = [ex.submit(run, t) for t in todo]
                    for f in as_completed(futs):
                        keep(f.result())
        elif todo:
            try:
                import ray
            except ImportError as e:
                raise ValueError("backend 'ray' needs the distributed extra: "
                                 "pip install 'coopnav[distributed]'") from e
            if not ray.is_initialized():
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                         ignore_reinit_error=True)
            remote = ray.remote(run)
            pending = [remote.remote(t) for t in todo]
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                keep(ray.get(ready[0]))
    finally:
        bar.close()
    return done


def run_sweep(spec: SweepSpec, out: str | Path, backend: str = "local",
              workers: int | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """Run (or resume) a sweep; returns the merged rows (also written to ``out``)."""
    check_backend(backend)  # before anything is written
    out = Path(out)
    tasks = plan_tasks(spec)
    done = run_chunks(tasks, run_task, out / "chunks", backend, workers, progress)
    rows = _merge(spec, [done[t["id"]] for t in tasks])
    atomic_write_json(out / "sweep.json", {"spec": {
        "base": spec.base, "scenario": spec.scenario, "grid": spec.grid,
        "estimators": list(spec.estimators), "runs": spec.runs, "chunk_runs": spec.chunk_runs,
        "seeds": list(spec.seeds)}, "rows": rows})
    cols = list(rows[0]) if rows else []
    lines = [",".join(cols)] + [",".join(str(r[c]) for c in cols) for r in rows]
    atomic_write_text(out / "sweep.csv", "\n".join(lines) + "\n")
    return rows
