"""What a policy decides from: the truth-free :class:`BeliefView` of a batch of env copies.

Every policy acts on a view (:meth:`agents.base.Policy.act`); the env core builds it
(:meth:`coopnav_env.core.Core.belief_view`,
:meth:`coopnav_env.vector_env.CoopNavVectorEnv.belief_view`,
:meth:`coopnav_env.env.CoopNavParallelEnv.belief_view`). A view holds
*values* only, copied when it is built, never a live object:

=====================  ====================================================================
``config``             the env's public settings (:class:`~coopnav_env.env_config.EnvConfig`)
``obs``                (B, D) float32 observations (:mod:`coopnav_env.observation`)
``slot``               (B,) the slot each copy is about to play (0: first of its episode)
``episode_key``        (B, 2) uint64, each copy's opaque episode key
                       (:func:`coopnav_env.rng.episode_keys`): policies key their own
                       random draws with it; it cannot recreate the episode's streams
``state``              a :class:`CoreSnapshot`: beliefs (``mean``, ``cov``), the contact
                       table, the schedule, budget and depth state, and ``filters``, the
                       estimator's per-run state as a value
                       (:meth:`estimators.base.Estimator.save_runs`) for planners that
                       branch imagined futures
=====================  ====================================================================

Nothing in a :class:`BeliefView` leads to the truth: no World, no true pose, gyro bias or
current, no random stream of the episode, no live core or estimator (a test walks every
attribute path). The privileged reference alone receives a :class:`PrivilegedView`,
which adds the true state *now* (``true_pose``, ``true_bias``, ``true_current``) and says
so in its name; no view ever holds the episode's future noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = ["BeliefView", "PrivilegedView", "CoreSnapshot"]


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is not None:
        a.setflags(write=False)
    return a


@dataclass(eq=False)
class CoreSnapshot:
    """What every copy's next slot depends on, *without the truth* (values only).

    Built by :meth:`coopnav_env.core.Core.snapshot`: beliefs ``mean`` (B, N, 3) and
    ``cov`` (B, N, 3, 3), the contact table (``table_std``, ``last_range``,
    ``report_pos``, ``report_shape``, ``t_range``), times of the last fixes, surfacing
    flags, the budget used, each vehicle's depth state (``depth``) and ``filters``, a
    :meth:`~estimators.base.Estimator.save_runs` value; ``runs`` (None: copy b is run b)
    are the runs of ``filters`` the copies continue.
    """

    steps: int
    mean: np.ndarray
    cov: np.ndarray
    t_fix: np.ndarray
    t_range: np.ndarray
    table_std: np.ndarray
    last_range: np.ndarray
    report_pos: np.ndarray
    report_shape: np.ndarray
    surfaced: np.ndarray
    transit: np.ndarray
    budget_used: np.ndarray
    depth: dict
    filters: Any = None
    runs: np.ndarray | None = None

    #: the per-copy arrays (leading dimension B) besides ``depth``
    ARRAYS: ClassVar[tuple[str, ...]] = (
        "mean", "cov", "t_fix", "t_range", "table_std", "last_range", "report_pos",
        "report_shape", "surfaced", "transit", "budget_used")

    @property
    def batch(self) -> int:
        return self.mean.shape[0]

    def take(self, idx: np.ndarray) -> CoreSnapshot:
        """The snapshot of copies ``idx`` (repeats allowed), in that order."""
        runs = np.arange(self.batch) if self.runs is None else self.runs
        return CoreSnapshot(steps=self.steps, **{k: getattr(self, k)[idx] for k in self.ARRAYS},
                            depth={k: v[idx] for k, v in self.depth.items()},
                            filters=self.filters, runs=runs[idx])


@dataclass(frozen=True, eq=False)
class BeliefView:
    """The truth-free view of B env copies a policy decides from (module docstring)."""

    config: Any
    obs: np.ndarray
    slot: np.ndarray
    episode_key: np.ndarray
    state: CoreSnapshot = field(repr=False)

    #: whether the view holds the true state (only :class:`PrivilegedView` does)
    privileged: ClassVar[bool] = False

    def __post_init__(self) -> None:
        for a in (self.obs, self.slot, self.episode_key):
            _frozen(a)

    @property
    def batch(self) -> int:
        """The number of copies B."""
        return self.obs.shape[0]

    @property
    def mean(self) -> np.ndarray:
        """(B, N, 3) every vehicle's belief mean (x, y, heading)."""
        return self.state.mean

    @property
    def cov(self) -> np.ndarray:
        """(B, N, 3, 3) every vehicle's belief covariance."""
        return self.state.cov


@dataclass(frozen=True, eq=False)
class PrivilegedView(BeliefView):
    """A :class:`BeliefView` plus the episode's **true** state now: ``true_pose``
    (B, N, 3), ``true_bias`` (B, N) gyro biases and ``true_current`` (B, 2) (None
    without a current). For the privileged reference only; never the future noise."""

    true_pose: np.ndarray | None = field(default=None, repr=False)
    true_bias: np.ndarray | None = field(default=None, repr=False)
    true_current: np.ndarray | None = field(default=None, repr=False)

    privileged: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        for a in (self.true_pose, self.true_bias, self.true_current):
            _frozen(a)
