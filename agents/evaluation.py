"""Evaluate a policy over many seeded episodes in the vector env (batched, fast).

Per episode (one copy of :class:`coopnav_env.vector_env.CoopNavVectorEnv`):

* ``cauv_error_m``: the CAUV's eq. 7 error, the mean over the mission's
  sub-steps of ``||p - p_hat||`` (the mean of the per-slot ``cauv_error_m``;
  every slot has the same number of sub-steps),
* ``fauv_error_m``: the same averaged over the FAUVs,
* ``surfacing_seconds``: team vehicle-seconds away from depth (ascending, at
  the surface, diving),
* ``surfacings``: ascents started (a FAUV's "surfaced or in transit" flag at
  slot ends going from 0 to 1),
* ``reward``: the episode return (sum of the team rewards),
* ``cauv_std_m``: the CAUV's *belief* position std sqrt(P_xx + P_yy) at the
  slot ends, averaged over the slots (what the filter thinks of its error).

The summary gives the mean over episodes and the half-width of a normal 95 %
confidence interval (:func:`coopnav_env.metrics.ci95`).

**Seeds.** Episode ``j`` uses seed ``seed + j`` (its own generator: the
result of an episode does not depend on the batch). The evaluation default
``EVAL_SEED = 10**9`` lies above every training seed (:mod:`agents.seeds`), and
:func:`evaluate_policy` refuses a seed range that overlaps the policy's recorded
training seeds (:meth:`agents.base.Policy.training_seeds`).

The truth enters only these metrics (from the env's diagnostic infos); the
policy gets the truth-free belief view (:mod:`coopnav_env.views`), the privileged
reference alone the privileged view.

The result (:class:`EvalResult`, :data:`METRICS`) is :mod:`agents.results`, the registry
(:func:`make_policy`, :func:`register_policy`, :func:`policy_names`)
:mod:`agents.registry`, the tables (:func:`paired_change`, :func:`format_table`)
:mod:`agents.report`; all are re-exported here, where scripts have long imported them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from estimators.validation import integer, one_of

from .base import Policy
from .registry import MODEL_LOADERS, POLICY_FACTORIES, make_policy, policy_names, register_policy
from .report import format_table, paired_change
from .results import METRICS, EvalResult
from .seeds import EVAL_SEED, TRAIN_SEED_LIMIT, check_disjoint

__all__ = ["evaluate_policy", "EVAL_SEED", "TRAIN_SEED_LIMIT",
           # re-exported (agents.results, agents.registry, agents.report)
           "EvalResult", "METRICS",
           "make_policy", "register_policy", "policy_names", "POLICY_FACTORIES",
           "MODEL_LOADERS", "paired_change", "format_table"]


def evaluate_policy(policy: Policy, episodes: int = 100, seed: int = EVAL_SEED,
                    env_kwargs: dict[str, Any] | None = None, n_envs: int = 100,
                    progress: bool = False, name: str | None = None,
                    actions: str | None = None) -> EvalResult:
    """Run ``episodes`` episodes (seeds ``seed .. seed + episodes - 1``) in batches of
    ``n_envs`` copies of the vector env; return the per-episode metrics.

    ``policy.reset()`` is called once before the first batch (stateful policies then
    clear their per-copy state at every episode start). Every slot the policy decides
    from the vector env's :meth:`~coopnav_env.vector_env.CoopNavVectorEnv.belief_view`
    (the :meth:`~coopnav_env.vector_env.CoopNavVectorEnv.privileged_view` for a policy
    that declares ``privileged``); its decisions depend on the episodes' seeds and its
    own seed only, so per-episode results do not depend on ``n_envs`` or on where the
    seed range starts. ``decision_ms`` includes building the views.

    ``actions`` (learned policies only): ``"mode"`` (each action component's most likely
    value) or ``"sample"`` (seeded draws, as PPO acts in training) for this evaluation;
    None: the policy's own setting (what its ``model.json`` says it is meant for).

    Raises
    ------
    ValueError
        For a bad ``episodes``, ``n_envs``, ``seed`` or ``actions`` (or ``actions`` for a
        policy that is not learned), and when the seeds overlap the policy's recorded
        training seeds (:func:`agents.seeds.check_disjoint`).
    """
    import time

    from coopnav_env.runner import progress_bar
    from coopnav_env.vector_env import CoopNavVectorEnv

    integer("episodes", episodes, 1)
    integer("n_envs", n_envs, 1)
    integer("seed", seed, 0)
    if isinstance(policy, Policy):
        check_disjoint(policy.training_seeds(), int(seed), int(episodes))
    if actions is not None:
        if not hasattr(policy, "actions"):
            raise ValueError(f"actions applies to learned policies (a trained model), not "
                             f"{getattr(policy, 'name', type(policy).__name__)!r}")
        one_of("actions", actions, ("mode", "sample"))
        previous = policy.actions
        policy.actions = actions
        try:
            return evaluate_policy(policy, episodes, seed, env_kwargs, n_envs, progress, name)
        finally:
            policy.actions = previous
    kw = dict(env_kwargs or {})
    t0 = time.perf_counter()
    policy.reset()
    privileged = isinstance(policy, Policy) and policy.privileged
    policy_seconds = 0.0
    cols: dict[str, list[np.ndarray]] = {k: [] for k in METRICS}
    venv = bar = None
    for done in range(0, episodes, n_envs):
        B = min(n_envs, episodes - done)
        if venv is None or venv.num_envs != B:
            venv = CoopNavVectorEnv(num_envs=B, **kw)
            n, steps = venv.n_fauvs, venv.config.max_steps
            if bar is None:
                bar = progress_bar(episodes * steps, f"evaluate {name or policy.name}", progress)
        obs, _ = venv.reset(seed=[int(seed) + done + b for b in range(B)])
        cauv, team, ss, ret, ups, std = np.zeros((6, B))
        spec = venv.config.obs_spec
        away_prev = np.zeros((B, n), bool)
        for _ in range(steps):
            ta = time.perf_counter()
            a = policy.act(venv.privileged_view() if privileged else venv.belief_view())
            policy_seconds += time.perf_counter() - ta
            obs, rew, term, trunc, info = venv.step(a)
            last = info["final_info"] if "final_info" in info else info
            o = np.stack(info["final_obs"]) if "final_obs" in info else obs
            cauv += last["cauv_error_m"]
            team += last["team_error_m"]
            ss += last["surface_seconds"]
            ret += rew
            std += last["cauv_std_m"]
            away = spec.surfaced(o) | spec.in_transit(o)
            ups += (away & ~away_prev).sum(axis=1)
            away_prev = away
            bar.update(B)
        for k, v in zip(METRICS, (cauv / steps, (team * (n + 1) - cauv) / (steps * n), ss,
                                  ups, ret, std / steps)):
            cols[k].append(v)
    bar.close()
    task = venv.config.task
    return EvalResult(policy=name or policy.name, episodes=episodes, seed=int(seed),
                      env_kwargs=kw, per_episode={k: np.concatenate(v) for k, v in cols.items()},
                      seconds=time.perf_counter() - t0,
                      decision_ms=1e3 * policy_seconds / (episodes * steps),
                      task=None if task is None else task.id)
