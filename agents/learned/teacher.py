"""The scripted policies training leans on: the teacher, its parameter search, the reference.

* :func:`teacher_policy`: the warm start's and the distillation's teacher (the greedy
  heuristic or the look-ahead planner, both deciding from beliefs, never the truth);
* :func:`search_teacher`: a grid search of the greedy heuristic's parameters on the
  run's first training episodes (the best becomes the teacher and the advice);
* :func:`reference_policy`: the schedule of the difference reward.

The greedy heuristics themselves are :mod:`agents.greedy`.
"""

from __future__ import annotations

import itertools
from typing import Any

from coopnav_env import runner

from ..base import Policy
from ..evaluation import evaluate_policy
from ..registry import make_policy
from .config import check_field, check_teacher_search

__all__ = ["teacher_policy", "reference_policy", "search_teacher"]


def teacher_policy(name: str, config: Any, greedy_kwargs: dict[str, Any] | None = None
                   ) -> Policy:
    """The warm-start teacher ``name``: ``greedy`` (GeometricGreedy on v1, else the v0
    information-greedy heuristic, with ``greedy_kwargs``) or ``planner``
    (:class:`agents.planner.LookaheadPlanner`, the belief-space rollout planner: it reads the
    env's beliefs, never the truth; the student learns to imitate it from the observations,
    at a fraction of its cost)."""
    check_field("distill_teacher", name)  # greedy or planner, the warm start's teachers too
    return make_policy(name, config, **((greedy_kwargs or {}) if name == "greedy" else {}))


def reference_policy(name: str, config: Any) -> Policy:
    """The reference schedule ``name`` of the difference reward in the env ``config``.

    ``periodic`` is round-robin surfacing every 20 slots on a v0 env (as before
    tasks existed) and at the budget's rate on a task; ``greedy`` is the
    env's greedy heuristic (:class:`agents.planner.GeometricGreedy` on v1
    observations).
    """
    from ..schedules import PeriodicSurfacing

    check_field("reference", name)
    if name == "periodic":
        if getattr(config, "task", None) is None:
            return PeriodicSurfacing(config, every=20)
        return make_policy("periodic", config, surfacing_seconds_per_hour="budget")
    return make_policy(name, config)


def search_teacher(config: Any, grid: dict[str, list], seed: int, episodes: int,
                   base: dict[str, Any] | None = None, progress: bool = False,
                   top: int = 0, refine: int = 0) -> dict[str, Any]:
    """Grid search of the greedy heuristic's parameters on training episodes.

    Every combination of ``grid`` (GeometricGreedy keyword arguments, on top of
    ``base``) plays the same ``episodes`` episodes (seeds ``seed ..``, inside the run's
    training range); with ``top`` and ``refine`` the ``top`` best then play ``refine``
    more episodes (the next seeds) and are ranked on all of them (a paired difference
    of 5 % between two schedules needs hundreds of episodes to resolve). The lowest mean
    CAUV error wins (the budget shield keeps every candidate within the budget). Returns
    ``{"best": kwargs, "seeds": [first, end), "results": [...]}``; a finalist's result
    also holds its ``refined_cauv_error_m`` (the mean over all its episodes).

    Raises
    ------
    ValueError
        For a grid that is not a dict of non-empty lists, or without a task.
    """
    check_teacher_search(config, grid, base or {})
    kw = {"task": config.task.id}
    names = sorted(grid)
    results = []
    combos = list(itertools.product(*(grid[k] for k in names)))
    bar = runner.progress_bar(len(combos), "teacher search", progress)
    for values in combos:
        cand = {**(base or {}), **dict(zip(names, values))}
        r = evaluate_policy(make_policy("greedy", kw, **cand), episodes=episodes, seed=seed,
                            env_kwargs=kw, n_envs=min(episodes, 100))
        results.append({"kwargs": cand, "cauv_error_m": r.mean("cauv_error_m"),
                        "surfacing_seconds": r.mean("surfacing_seconds")})
        bar.update(1)
    bar.close()
    end = seed + episodes
    if top > 0 and refine > 0:
        finalists = sorted(results, key=lambda x: x["cauv_error_m"])[:top]
        for f in finalists:
            r = evaluate_policy(make_policy("greedy", kw, **f["kwargs"]), episodes=refine,
                                seed=end, env_kwargs=kw, n_envs=min(refine, 100))
            f["refined_cauv_error_m"] = (f["cauv_error_m"] * episodes
                                         + r.mean("cauv_error_m") * refine) / (episodes + refine)
        best = min(finalists, key=lambda x: x["refined_cauv_error_m"])
        end += refine
    else:
        best = min(results, key=lambda x: x["cauv_error_m"])
    return {"best": best["kwargs"], "seeds": [seed, end], "results": results}
