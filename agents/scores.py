r"""Normalized task scores (D4RL's convention): 0 = the best fixed schedule, 100 = privileged.

For a task with references (:func:`coopnav_env.tasks.task_references`), a policy
whose episodes have mean CAUV eq. 7 error :math:`e` scores

.. math:: s = 100 \, \frac{F - e}{F - P}

with :math:`F` the mean error of the best fixed schedule within the budget (of
round robin, Fig. 8 and periodic surfacing at the budget: the lowest mean whose
every episode kept to the budget) and :math:`P` that of the privileged
reference, both on the suite's evaluation seeds. Scores compare across tasks
where metres do not (a 0.05 m gain is large on Paper-v1, small on
DeepSurfacing-v1); the metres stay beside them.

**Confidence interval.** When the policy ran the references' seeds, the score is
paired over the episodes (the env's noise is the same for every policy on a
seed): with :math:`f_j` the best fixed schedule's and :math:`e_j` the policy's
error on episode :math:`j`,

.. math:: s = 100 \, \frac{\overline{f - e}}{F - P}, \qquad
          \mathrm{CI}_{95} = 100 \, \frac{\mathrm{ci95}(f_j - e_j)}{F - P}

(the normalization :math:`F - P` is held constant). On other seeds the score is
unpaired: the same :math:`s` with
:math:`100\,\sqrt{\mathrm{ci95}(e)^2 + \mathrm{ci95}(f)^2}/(F - P)`, labelled
``"unpaired"``. When :math:`F - P \le 0` the score is undefined (None, with the
reason), never NaN or infinite.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopnav_env.metrics import ci95
from coopnav_env.tasks import FIXED_SCHEDULES, TaskReferences, get_task, task_references

from .results import EvalResult

__all__ = ["Score", "normalized_score", "score_of", "score_difference", "best_fixed",
           "references_from_results", "score_fields", "references_apply", "FIXED_SCHEDULES"]

#: surfacing seconds an episode may exceed the budget by (float round-off of the sums)
BUDGET_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Score:
    """A normalized score and how it was obtained.

    Attributes
    ----------
    score, ci95 : float or None
        The score (0: best fixed, 100: privileged) and the half-width of its 95 %
        CI, in points; None when undefined (see ``pairing``) or, for ``ci95``,
        with a single episode.
    pairing : str
        ``"paired"`` (over the references' episodes), ``"unpaired"`` (other
        seeds) or ``"undefined: ..."`` (why there is no score).
    episodes : int
        Episodes of the evaluated policy.
    """

    score: float | None
    ci95: float | None
    pairing: str
    episodes: int

    def text(self) -> str:
        """``"42.1 ± 10.3"`` (or ``"n/a"``)."""
        if self.score is None:
            return "n/a"
        return f"{self.score:.1f}" + ("" if self.ci95 is None else f" ± {self.ci95:.1f}")


def _points(f: np.ndarray, e: np.ndarray, span: float, episodes: int,
            means: tuple[float, float] | None = None) -> Score:
    """100 (f - e) / span: paired over the episodes, or unpaired from ``means`` (f, e)."""
    if means is None:
        d = np.asarray(f, float) - np.asarray(e, float)
        value, ci = 100.0 * math.fsum(d) / d.size / span, 100.0 * ci95(d) / span
    else:
        value = 100.0 * (means[0] - means[1]) / span
        ci = 100.0 * math.hypot(ci95(e), ci95(f)) / span
    return Score(value, float(ci) if math.isfinite(ci) else None,
                 "unpaired" if means else "paired", episodes)


def normalized_score(errors: Sequence[float] | np.ndarray, seeds: Sequence[int] | np.ndarray,
                     refs: TaskReferences) -> Score:
    """The score of per-episode CAUV errors ``errors`` (m) on ``seeds`` against ``refs``.

    Paired when ``seeds`` are exactly the references' seeds (same order), unpaired
    otherwise (module docstring).
    """
    e = np.asarray(errors, float)
    s = np.asarray(seeds, np.int64)
    if e.ndim != 1 or e.size == 0 or e.shape != s.shape:
        raise ValueError(f"errors and seeds must be 1-d of the same non-zero length, got "
                         f"{e.shape} and {s.shape}")
    if not np.all(np.isfinite(e)):
        raise ValueError("errors must be finite")
    f = np.asarray(refs.fixed_cauv_error_m, float)
    span = refs.e_fixed - refs.e_priv
    if not span > 0:
        return Score(None, None, f"undefined: e_fixed - e_priv = {span:.6g} m is not positive "
                                 f"(the privileged reference does not beat {refs.best_fixed})",
                     e.size)
    paired = e.size == f.size and np.array_equal(s, np.asarray(refs.seeds, np.int64))
    return _points(f, e, span, e.size, None if paired else (refs.e_fixed, math.fsum(e) / e.size))


def score_of(result: EvalResult, refs: TaskReferences) -> Score:
    """The score of an evaluation (its per-episode ``cauv_error_m``) against ``refs``."""
    return normalized_score(result.per_episode["cauv_error_m"], result.seeds, refs)


def score_difference(a: EvalResult, b: EvalResult, refs: TaskReferences) -> Score:
    """Score of ``a`` minus score of ``b`` in points, with its 95 % CI: paired over the
    episodes when both ran the same seeds (``100 * ci95(e_b - e_a) / (F - P)``), else
    unpaired."""
    span = refs.e_fixed - refs.e_priv
    if not span > 0:
        return Score(None, None, f"undefined: e_fixed - e_priv = {span:.6g} m is not positive",
                     a.episodes)
    ea, eb = a.per_episode["cauv_error_m"], b.per_episode["cauv_error_m"]
    paired = a.seed == b.seed and ea.shape == eb.shape
    return _points(eb, ea, span, a.episodes,
                   None if paired else (b.mean("cauv_error_m"), a.mean("cauv_error_m")))


def best_fixed(results: Mapping[str, EvalResult], budget: float) -> str | None:
    """The best fixed schedule within ``budget`` among ``results``: the one of
    :data:`FIXED_SCHEDULES` with the lowest mean CAUV error whose every episode kept to
    the budget (None when none did or none ran)."""
    within = [n for n in FIXED_SCHEDULES if n in results and
              float(np.max(results[n].per_episode["surfacing_seconds"])) <= budget
              + BUDGET_TOLERANCE]
    return min(within, key=lambda n: results[n].mean("cauv_error_m")) if within else None


def references_from_results(task: Any, results: Mapping[str, EvalResult], *,
                            policy_seed: int = 0, command: str = "",
                            coopnav_version: str = "", commit: str = "unknown"
                            ) -> TaskReferences:
    """The references of ``task`` from evaluations on the same seeds: the fixed
    schedules of :data:`FIXED_SCHEDULES` and ``privileged``.

    Raises
    ------
    ValueError
        ``privileged`` or every fixed schedule is missing, no fixed schedule kept to the
        budget, or the results ran different seeds.
    """
    t = get_task(task)
    if "privileged" not in results:
        raise ValueError(f"{t.id}: the references need the privileged reference's results")
    fixed = [n for n in FIXED_SCHEDULES if n in results]
    if not fixed:
        raise ValueError(f"{t.id}: the references need the fixed schedules "
                         f"{', '.join(FIXED_SCHEDULES)}")
    priv = results["privileged"]
    for n in fixed:
        r = results[n]
        if (r.seed, r.episodes) != (priv.seed, priv.episodes):
            raise ValueError(f"{t.id}: {n} ran seeds {r.seed}+{r.episodes}, privileged "
                             f"{priv.seed}+{priv.episodes}: the references need the same seeds")
    best = best_fixed(results, t.surfacing_budget)
    if best is None:
        raise ValueError(f"{t.id}: no fixed schedule kept to the budget "
                         f"{t.surfacing_budget:g} veh-s in every episode")
    worst = {n: float(np.max(results[n].per_episode["surfacing_seconds"])) for n in fixed}
    table = {n: {"mean_cauv_error_m": results[n].mean("cauv_error_m"),
                 "max_surfacing_seconds": worst[n],
                 "within_budget": worst[n] <= t.surfacing_budget + BUDGET_TOLERANCE}
             for n in fixed}
    return TaskReferences(
        task=t.id, seeds=tuple(int(s) for s in priv.seeds), best_fixed=best,
        fixed_cauv_error_m=tuple(float(x) for x in results[best].per_episode["cauv_error_m"]),
        privileged_cauv_error_m=tuple(float(x) for x in priv.per_episode["cauv_error_m"]),
        policy_seed=int(policy_seed), command=command, coopnav_version=coopnav_version,
        commit=commit, fixed_schedules=table)


def references_apply(task: Any, env_kwargs: Mapping[str, Any]) -> bool:
    """Whether the env of ``env_kwargs`` is the task's own (the references hold only
    there: a changed mission, budget or estimator is another problem)."""
    from coopnav_env.env import make_env_config

    t = get_task(task)
    try:
        return make_env_config(**dict(env_kwargs)) == make_env_config(task=t.id)
    except ValueError:
        return False


def score_fields(result: EvalResult, refs: TaskReferences | None = None) -> dict[str, Any]:
    """The score keys of an evaluation's JSON: ``score``, ``score_ci95``,
    ``score_pairing`` and ``score_references`` (e_fixed, e_priv, best fixed, seeds).

    ``refs`` default: the references that ship with the result's task. Without a task,
    without references or on an env other than the task's, the score is None and
    ``score_pairing`` says why.
    """
    def none(why: str) -> dict[str, Any]:
        return {"score": None, "score_ci95": None, "score_pairing": why,
                "score_references": None}

    task = refs.task if refs is not None else result.task
    if task is None:
        return none("undefined: no task (coopnav evaluate --task ID)")
    if result.env_kwargs and not references_apply(task, result.env_kwargs):
        return none(f"undefined: the env differs from {task}'s (the references hold for the "
                    f"task's own settings only)")
    if refs is None:
        refs = task_references(task)
        if refs is None:
            return none(f"undefined: no references ship for {task}")
    s = score_of(result, refs)
    return {"score": s.score, "score_ci95": s.ci95, "score_pairing": s.pairing,
            "score_references": {"task": refs.task, "e_fixed_m": refs.e_fixed,
                                 "e_priv_m": refs.e_priv, "best_fixed": refs.best_fixed,
                                 "seed": refs.seed, "episodes": refs.episodes,
                                 "commit": refs.commit}}
