"""The scripted policies training leans on: the teacher, its parameter search, the reference.

* :func:`teacher_policy`: the warm start's and the distillation's teacher (the greedy
  heuristic or the look-ahead planner, both deciding from beliefs, never the truth);
* :func:`search_teacher`: a grid search of the greedy heuristic's parameters on the
  run's first training episodes (the best becomes the teacher and the advice);
* :func:`reference_policy`: the schedule of the difference reward;
* :func:`check_greedy_kwargs`, :func:`check_teacher_search`: the greedy's parameters and
  a search grid checked against the heuristic's own signature and checks, before any
  output exists.

The greedy heuristics themselves are :mod:`agents.planner` (GeometricGreedy, v1
observations) and :mod:`agents.heuristic` (InformationGreedy, v0).
"""

from __future__ import annotations

import inspect
import itertools
from typing import Any

from ..base import Policy
from ..evaluation import evaluate_policy, make_policy
from .config import REFERENCES, TEACHERS

__all__ = ["teacher_policy", "reference_policy", "search_teacher", "check_greedy_kwargs",
           "check_teacher_search"]


def teacher_policy(name: str, config: Any, **kwargs: Any) -> Policy:
    """The warm-start teacher ``name``: ``greedy`` (GeometricGreedy on v1, else the v0
    information-greedy heuristic) or ``planner`` (:class:`agents.planner.LookaheadPlanner`,
    the belief-space rollout planner: it reads the env's beliefs, never the truth; the
    student learns to imitate it from the observations, at a fraction of its cost)."""
    if name not in TEACHERS:
        raise ValueError(f"warm_start must be None or one of {', '.join(TEACHERS)}, got "
                         f"{name!r}")
    return make_policy(name, config, **kwargs)


def reference_policy(name: str, config: Any) -> Policy:
    """The reference schedule ``name`` of the difference reward in the env ``config``.

    ``periodic`` is round-robin surfacing every 20 slots on a v0 env (as before
    tasks existed) and at the budget's rate on a task; ``greedy`` is the
    env's greedy heuristic (:class:`agents.planner.GeometricGreedy` on v1
    observations).
    """
    from ..schedules import PeriodicSurfacing

    if name not in REFERENCES:
        raise ValueError(f"reference must be None or one of {', '.join(REFERENCES)}, got "
                         f"{name!r}")
    if name == "periodic":
        if getattr(config, "task", None) is None:
            return PeriodicSurfacing(config, every=20)
        return make_policy("periodic", config, surfacing_seconds_per_hour="budget")
    return make_policy(name, config)


def _greedy_parameters(env: Any) -> tuple[str, list[str]]:
    """The env's greedy heuristic's class name and keyword parameters."""
    cls = type(make_policy("greedy", env))
    sig = inspect.signature(cls.__init__)
    names = [p.name for p in list(sig.parameters.values())[2:]
             if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return cls.__name__, names


def check_greedy_kwargs(env: Any, kwargs: dict[str, Any], label: str = "teacher_kwargs"
                        ) -> None:
    """``ValueError`` (one line naming ``label``) unless ``kwargs`` are parameters the env's
    greedy heuristic takes, with values it accepts."""
    cls, names = _greedy_parameters(env)
    unknown = sorted(set(kwargs) - set(names))
    if unknown:
        raise ValueError(f"{label}: unknown {cls} parameter{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(unknown)}; allowed: {', '.join(names)}")
    try:
        make_policy("greedy", env, **kwargs)
    except ValueError as e:
        raise ValueError(f"{label}: {e}") from None


def check_teacher_search(env: Any, grid: dict[str, list], base: dict[str, Any],
                         label: str = "teacher_search") -> None:
    """``ValueError`` (one line naming ``label``) unless ``grid`` maps greedy parameters to
    non-empty lists of values the heuristic accepts (on top of ``base``), on a task."""
    if getattr(env, "task", None) is None:
        raise ValueError(f"{label} needs a task (GeometricGreedy runs on v1 observations)")
    if not isinstance(grid, dict) or not grid or not all(
            isinstance(v, list) and v for v in grid.values()):
        raise ValueError(f"{label} must be a table of non-empty lists of GeometricGreedy "
                         f"parameters, got {grid!r}")
    check_greedy_kwargs(env, {k: v[0] for k, v in grid.items()}, label)
    for key, values in grid.items():
        for v in values:
            check_greedy_kwargs(env, {**base, key: v}, f"{label} {key}")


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
    from coopnav_env.runner import progress_bar

    check_teacher_search(config, grid, base or {})
    kw = {"task": config.task.id}
    names = sorted(grid)
    results = []
    combos = list(itertools.product(*(grid[k] for k in names)))
    bar = progress_bar(len(combos), "teacher search", progress)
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
