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
result of an episode does not depend on the batch). Training
(:mod:`agents.learned`) only uses seeds in ``[0, TRAIN_SEED_LIMIT)`` =
``[0, 10**9)``; the evaluation default ``EVAL_SEED = 10**9`` keeps the two
disjoint, and evaluating a trained model on a range that overlaps its
recorded training seeds raises ``ValueError``.

The truth enters only these metrics (from the env's diagnostic infos); the
policy gets the observations.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coopnav_env.metrics import ci95
from estimators.registry import Registry
from estimators.validation import integer

from .base import Policy

__all__ = ["EvalResult", "evaluate_policy", "make_policy", "register_policy", "policy_names",
           "POLICY_FACTORIES", "MODEL_LOADERS", "EVAL_SEED",
           "TRAIN_SEED_LIMIT", "METRICS"]

#: first evaluation seed by default; training seeds stay below TRAIN_SEED_LIMIT
EVAL_SEED = 10**9
TRAIN_SEED_LIMIT = 10**9
#: the per-episode metrics, in table order
METRICS = ("cauv_error_m", "fauv_error_m", "surfacing_seconds", "surfacings", "reward",
           "cauv_std_m")


def task_of(env: Any) -> Any:
    """The task of ``env`` (an env, EnvConfig or dict of env arguments); None for v0."""
    from collections.abc import Mapping

    from coopnav_env.env import make_env_config

    if isinstance(env, Mapping):
        env = make_env_config(**env)
    cfg = getattr(env, "config", env)
    if not hasattr(cfg, "task"):
        cfg = getattr(getattr(env, "unwrapped", None), "config", None)
    return getattr(cfg, "task", None)


def _periodic(env: Any, seed: int | None, **kwargs: Any) -> Policy:
    from .schedules import PeriodicSurfacing

    if "every" in kwargs:
        return PeriodicSurfacing(env, **kwargs)
    rate = kwargs.pop("surfacing_seconds_per_hour", 750.0)
    if isinstance(rate, str):  # a budget spread evenly over the mission
        from .base import spec_of
        from .budget import MARKERS, Budget

        budget = Budget.parse(rate, "surfacing_seconds_per_hour", tuple(MARKERS)).resolve(env)
        if not math.isfinite(budget):
            raise ValueError(f"periodic at {rate!r} needs a finite surfacing budget")
        s = spec_of(env)
        rate = budget * 3600.0 / (s.max_steps * s.observation_time)
    return PeriodicSurfacing.from_budget(env, rate, **kwargs)


def _greedy(env: Any, seed: int | None, **kwargs: Any) -> Policy:
    from .base import spec_of

    if spec_of(env).layout.has("cauv.fauv_1.rel_x"):  # geometry in the observations
        from .planner import GeometricGreedy

        return GeometricGreedy(env, **kwargs)
    from .heuristic import InformationGreedy

    return InformationGreedy(env, **kwargs)


def _lookahead(privileged: bool) -> Callable[..., Policy]:
    def make(env: Any, seed: int | None, **kwargs: Any) -> Policy:
        from .planner import LookaheadPlanner, PrivilegedReference

        cls = PrivilegedReference if privileged else LookaheadPlanner
        return cls(env, seed=0 if seed is None else int(seed) % 2**32, **kwargs)
    return make


def _schedule(cls_name: str, seeded: bool = False) -> Callable[..., Policy]:
    def make(env: Any, seed: int | None, **kwargs: Any) -> Policy:
        from . import schedules

        cls = getattr(schedules, cls_name)
        return cls(env, seed=seed, **kwargs) if seeded else cls(env, **kwargs)
    return make


def _check(name: str, factory: Any) -> None:
    if name.endswith(".zip"):
        raise ValueError(f"policy name must be a non-empty string not ending in .zip, got "
                         f"{name!r}")


#: policy name -> factory(env, seed, **kwargs) (``register_policy`` adds to it)
POLICY_FACTORIES = Registry("policy", check=_check)
for _name, _factory in {
        "round_robin": _schedule("RoundRobin"), "fig7": _schedule("Fig7Schedule"),
        "fig8": _schedule("Fig8Schedule", seeded=True), "periodic": _periodic,
        "greedy": _greedy, "planner": _lookahead(False), "privileged": _lookahead(True)}.items():
    POLICY_FACTORIES.register(_name, _factory)
#: file suffix -> loader(path, env=...) of trained models (:mod:`agents.learned` registers
#: ``.zip`` and the shipped models' names ``pretrained``, ``pretrained-decentralized``)
MODEL_LOADERS: dict[str, Callable[..., Policy]] = {}


def register_policy(name: str, factory: Callable[..., Policy], replace: bool = False) -> None:
    """Make ``factory(env, seed, **kwargs) -> Policy`` available as ``make_policy(name, ..)``
    and ``coopnav evaluate --policy name`` (a policy class taking ``(env, **kwargs)``
    works too: the seed is then not passed)."""
    if isinstance(factory, type):
        cls = factory
        factory = lambda env, seed, **kw: cls(env, **kw)  # noqa: E731
    POLICY_FACTORIES.register(name, factory, replace)


def policy_names() -> tuple[str, ...]:
    """Every registered policy name (built-in ones first)."""
    return tuple(POLICY_FACTORIES.names())


def make_policy(name: str, env: Any, seed: int | None = 0, **kwargs: Any) -> Policy:
    """A registered policy by name (:func:`policy_names`), or a trained model from a
    ``.zip`` path.

    ``env``: the env, its EnvConfig or a dict of env arguments. ``kwargs`` go to
    the policy's constructor (e.g. ``threshold_m`` for ``greedy``).
    """
    for suffix, load in MODEL_LOADERS.items():
        if isinstance(name, str) and name.endswith(suffix):
            return load(name, env=env)
    return POLICY_FACTORIES.get(name, " or a path to a model .zip")(env, seed, **kwargs)


@dataclass
class EvalResult:
    """Per-episode metrics (arrays of length ``episodes``) and their summary."""

    policy: str
    episodes: int
    seed: int
    env_kwargs: dict[str, Any]
    per_episode: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: float = 0.0
    #: the policy's compute time per decision (one copy, one slot; batched calls shared)
    decision_ms: float = 0.0
    #: the task id (None: the v0 env of ``env_kwargs``)
    task: str | None = None

    @property
    def seeds(self) -> np.ndarray:
        """The episodes' seeds, ``seed .. seed + episodes - 1`` (int64)."""
        return self.seed + np.arange(self.episodes, dtype=np.int64)

    def mean(self, key: str) -> float:
        return float(np.mean(self.per_episode[key]))

    def ci(self, key: str) -> float:
        return ci95(self.per_episode[key])

    def episode_rows(self) -> list[dict[str, Any]]:
        """One dict per episode: its ``seed`` and every per-episode metric (the
        ``per_episode`` list of ``coopnav evaluate --json``)."""
        keys = [k for k in METRICS if k in self.per_episode] + sorted(
            k for k in self.per_episode if k not in METRICS)
        cols = {k: np.asarray(self.per_episode[k]).tolist() for k in keys}
        return [{"seed": int(s), **{k: cols[k][j] for k in keys}}
                for j, s in enumerate(self.seeds)]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> EvalResult:
        """Rebuild a result from its JSON: a ``coopnav evaluate --json`` / ``--out`` dict
        (``per_episode`` a list of per-episode dicts) or a policy entry of a suite file
        (``{"summary": {...}, "per_episode": {metric: [...]}}``).

        Raises
        ------
        ValueError
            The document has no per-episode results, they miss a metric of
            :data:`METRICS` or a value, or their seeds are not consecutive.
        """
        if not isinstance(doc, dict) or "per_episode" not in doc:
            raise ValueError("an evaluation JSON needs 'per_episode' (coopnav evaluate --json "
                             "writes it)")
        head = doc.get("summary", doc)
        rows = doc["per_episode"]
        if isinstance(rows, list):
            if not rows or not all(isinstance(r, dict) for r in rows):
                raise ValueError("per_episode must be a non-empty list of per-episode dicts")
            keys = [k for k in rows[0] if k != "seed"]
            try:
                cols = {k: [r[k] for r in rows] for k in keys}
            except KeyError as e:
                raise ValueError(f"per_episode: an episode has no {e.args[0]!r}") from None
            seeds = [r.get("seed") for r in rows]
        elif isinstance(rows, dict):
            cols = {k: v for k, v in rows.items() if k != "seed"}
            seeds = rows.get("seed")
        else:
            raise ValueError(f"per_episode must be a list of dicts or a dict of lists, got "
                             f"{type(rows).__name__}")
        missing = [k for k in METRICS[:5] if k not in cols]
        if missing:
            raise ValueError(f"per_episode has no {', '.join(missing)}")
        per = {}
        for k, v in cols.items():
            a = np.asarray([np.nan if x is None else x for x in v], float)
            if a.ndim != 1 or not np.all(np.isfinite(a)):
                raise ValueError(f"per_episode {k}: expected one finite number per episode")
            per[k] = a
        n = {len(v) for v in per.values()}
        if len(n) != 1:
            raise ValueError(f"per_episode: metrics of different lengths {sorted(n)}")
        episodes = n.pop()
        first = head.get("seed", seeds[0] if seeds else None)
        if seeds is not None and first is not None and \
                [int(x) for x in seeds] != list(range(int(first), int(first) + episodes)):
            raise ValueError(f"per_episode seeds must be {first} .. {int(first) + episodes - 1} "
                             f"in order (one episode per seed)")
        if first is None:
            raise ValueError("an evaluation JSON needs the first episode 'seed'")
        res = cls(policy=str(head.get("policy", doc.get("policy", "?"))), episodes=episodes,
                  seed=int(first), env_kwargs=dict(head.get("env") or {}), per_episode=per,
                  seconds=float(head.get("wall_seconds") or 0.0),
                  decision_ms=float(head.get("decision_ms") or 0.0), task=head.get("task"))
        return res

    def summary(self) -> dict[str, Any]:
        """The ``coopnav evaluate --json`` dict (required keys first, then CIs and extras,
        then ``per_episode``: :meth:`episode_rows`)."""
        out: dict[str, Any] = {
            "policy": self.policy, "episodes": self.episodes,
            "mean_cauv_error_m": self.mean("cauv_error_m"),
            "mean_fauv_error_m": self.mean("fauv_error_m"),
            "surfacing_seconds": self.mean("surfacing_seconds"),
            "reward": self.mean("reward"),
            "ci95_cauv_error_m": self.ci("cauv_error_m"),
            "ci95_fauv_error_m": self.ci("fauv_error_m"),
            "ci95_surfacing_seconds": self.ci("surfacing_seconds"),
            "ci95_reward": self.ci("reward"),
            "mean_cauv_std_m": self.mean("cauv_std_m"),
            "surfacings": self.mean("surfacings"),
            "ci95_surfacings": self.ci("surfacings"),
            "max_surfacing_seconds": float(np.max(self.per_episode["surfacing_seconds"])),
            "seed": self.seed, "seeds": [self.seed, self.seed + self.episodes - 1],
            "env": self.env_kwargs, "wall_seconds": self.seconds,
            "task": self.task, "decision_ms": self.decision_ms,
            "per_episode": self.episode_rows(),
        }
        return out


def evaluate_policy(policy: Policy, episodes: int = 100, seed: int = EVAL_SEED,
                    env_kwargs: dict[str, Any] | None = None, n_envs: int = 100,
                    progress: bool = False, name: str | None = None) -> EvalResult:
    """Run ``episodes`` episodes (seeds ``seed .. seed + episodes - 1``) in batches of
    ``n_envs`` copies of the vector env; return the per-episode metrics.

    ``policy.reset(seed)`` is called once before the first batch (stateful
    policies then clear their per-copy state at every episode start).
    """
    import time

    from coopnav_env.runner import progress_bar
    from coopnav_env.vector_env import CoopNavVectorEnv

    integer("episodes", episodes, 1)
    integer("n_envs", n_envs, 1)
    integer("seed", seed, 0)
    kw = dict(env_kwargs or {})
    t0 = time.perf_counter()
    policy.reset(seed)
    policy_seconds = 0.0
    decisions = 0
    cols: dict[str, list[np.ndarray]] = {k: [] for k in METRICS}
    venv = None
    bar = None
    done = 0
    while done < episodes:
        B = min(n_envs, episodes - done)
        if venv is None or venv.num_envs != B:
            venv = CoopNavVectorEnv(num_envs=B, **kw)
            lay_n = venv.n_fauvs
            steps = venv.config.max_steps
            if bar is None:
                bar = progress_bar(episodes * steps, f"evaluate {name or policy.name}", progress)
        obs, _ = venv.reset(seed=[int(seed) + done + b for b in range(B)])
        cauv = np.zeros(B)
        team = np.zeros(B)
        ss = np.zeros(B)
        ret = np.zeros(B)
        ups = np.zeros(B)
        std = np.zeros(B)
        spec = venv.config.obs_spec
        away_prev = np.zeros((B, lay_n), bool)
        core = venv.core
        for _ in range(steps):
            ta = time.perf_counter()
            a = policy.act_core(core) if getattr(policy, "uses_core", False) else \
                policy.act(obs)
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
        N = lay_n + 1
        decisions += B * steps
        cols["cauv_error_m"].append(cauv / steps)
        cols["fauv_error_m"].append((team * N - cauv) / (steps * lay_n))
        cols["surfacing_seconds"].append(ss)
        cols["surfacings"].append(ups)
        cols["reward"].append(ret)
        cols["cauv_std_m"].append(std / steps)
        done += B
    if bar is not None:
        bar.close()
    res = EvalResult(policy=name or policy.name, episodes=episodes, seed=int(seed),
                     env_kwargs=kw, per_episode={k: np.concatenate(v) for k, v in cols.items()})
    res.seconds = time.perf_counter() - t0
    res.decision_ms = 1e3 * policy_seconds / max(decisions, 1)
    res.task = venv.config.task.id if venv.config.task is not None else None
    return res


def paired_change(result: EvalResult, base: EvalResult, key: str = "cauv_error_m"
                  ) -> tuple[float, float]:
    """Relative change of ``key`` vs ``base`` and its 95 % CI half-width, both in %.

    Paired over episodes when both ran the same seeds (the env's noise is the
    same for every policy on a seed, so the paired difference is much less
    noisy), unpaired otherwise.
    """
    a, b = result.per_episode[key], base.per_episode[key]
    m = float(np.mean(b))
    if result.seed == base.seed and a.shape == b.shape:
        d = a - b
        return 100.0 * float(np.mean(d)) / m, 100.0 * ci95(d) / m
    return 100.0 * (float(np.mean(a)) / m - 1.0), 100.0 * math.hypot(ci95(a), ci95(b)) / m


def format_table(results: list[EvalResult], baseline: str | None = "fig8") -> str:
    """A Markdown table of mean +- 95 % CI per policy (and the CAUV change vs ``baseline``,
    paired over the seeds, with its 95 % CI)."""
    base = next((r for r in results if r.policy == baseline), None)
    compare = base is not None  # no baseline among the results: no comparison column
    head = ("| policy | CAUV error (m) | FAUV error (m) | surfacing (veh-s) | surfacings | "
            "reward |" + (f" CAUV vs {baseline} |" if compare else ""))
    lines = [head, "|" + "---|" * (7 if compare else 6)]
    for r in results:
        cells = [r.policy]
        for k in METRICS[:5]:
            fmt = "{:.3f} ± {:.3f}" if k.endswith("_m") else "{:.1f} ± {:.1f}"
            ci = r.ci(k)
            cells.append(fmt.format(r.mean(k), 0.0 if math.isnan(ci) else ci))
        if compare and base is not r:
            d, h = paired_change(r, base)
            cells.append(f"{d:+.1f} ± {0.0 if math.isnan(h) else h:.1f} %")
        elif compare:
            cells.append("")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
