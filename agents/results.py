"""The result of an evaluation: per-episode metrics, their summary and their JSON.

:class:`EvalResult` holds one policy's per-episode metrics (:data:`METRICS`, one value per
episode seed) as :func:`agents.evaluation.evaluate_policy` measures them; its
:meth:`~EvalResult.summary` is the ``coopnav evaluate --json`` document and
:meth:`~EvalResult.from_json` reads it (or a suite file's policy entry) back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coopnav_env.metrics import ci95

__all__ = ["EvalResult", "METRICS"]

#: the per-episode metrics, in table order
METRICS = ("cauv_error_m", "fauv_error_m", "surfacing_seconds", "surfacings", "reward",
           "cauv_std_m")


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
        if first is None:
            raise ValueError("an evaluation JSON needs the first episode 'seed'")
        if seeds is not None and \
                [int(x) for x in seeds] != list(range(int(first), int(first) + episodes)):
            raise ValueError(f"per_episode seeds must be {first} .. {int(first) + episodes - 1} "
                             f"in order (one episode per seed)")
        return cls(policy=str(head.get("policy", doc.get("policy", "?"))), episodes=episodes,
                  seed=int(first), env_kwargs=dict(head.get("env") or {}), per_episode=per,
                  seconds=float(head.get("wall_seconds") or 0.0),
                  decision_ms=float(head.get("decision_ms") or 0.0), task=head.get("task"))

    def summary(self) -> dict[str, Any]:
        """The ``coopnav evaluate --json`` dict (required keys first, then CIs and extras,
        then ``per_episode``: :meth:`episode_rows`)."""
        return {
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
