r"""The two injected parts of an estimator: its window predictor and its range updater.

An estimator is an *architecture* (what runs where and what goes over the modem:
prediction only, Alg1, Alg2, the centralized EKF, CI, CONA) with three independent
choices (:mod:`estimators.variants` names the combinations):

* a **window predictor** (every estimator): how the beliefs are carried over a
  dead-reckoning window, eq. 2 applied k - j times. :class:`FirstOrderWindow` is the
  EKF's (:meth:`~estimators.models.OdometryBlock.window`);
  :class:`~estimators.second_order.SecondMomentWindow` carries the exact second moments;
* a **range updater** (the filters whose range update is one EKF update of a joint
  covariance: Alg1, Alg2's SEKF, the centralized EKF): the predicted range's
  correction and the range noise of that update. :class:`LinearRange` is the EKF's;
  :class:`~estimators.range_second_order.SecondOrderRange` the Gaussian second-order one;
* first-estimates Jacobians (Alg2, the centralized EKF): a flag of the architecture
  (``fej``), since it changes the Jacobians the architecture itself evaluates.

Both parts are stateless objects shared by every estimator; what a predictor keeps
between windows lives in the estimator's ``window_state`` (a dict of per-run arrays, so
that :meth:`~estimators.base.Estimator.load_runs` copies it like the rest of the state).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from .models import ALL_VEHICLES, OdometryBlock

if TYPE_CHECKING:
    from .events import RangeEvent

__all__ = ["Choice", "WindowedFilter", "WindowPredictor", "FirstOrderWindow", "RangeUpdater",
           "LinearRange"]


class WindowedFilter(Protocol):
    """What a window predictor reads and writes of the estimator it serves
    (:class:`estimators.base.Estimator` is one; the parts sit below it and never import it).

    Attributes
    ----------
    B, N : int
        Runs and vehicles.
    mean : (B, N, 3) the beliefs' means; ``cov`` (B, N, 3, 3) the vehicles' own covariances.
    q : the odometry noise; ``odo`` the block's :class:`~estimators.models.OdometryBlock`.
    track : the estimator's :class:`~estimators.base.Track` (windows and marks).
    window_covs : names of the covariance attributes a window carries.
    window_state : what the predictor keeps between windows (per-run arrays, or None).
    """

    B: int
    N: int
    mean: np.ndarray
    cov: np.ndarray
    q: np.ndarray
    odo: OdometryBlock
    track: Any
    window_covs: tuple[str, ...]
    window_state: Any


class Choice:
    """One value of a choice of :mod:`estimators.variants`.

    Attributes
    ----------
    name : str
        The value of the estimators' argument (``window``, ``ranges``) that selects it.
    token : str
        What it adds to an estimator's name (``""`` for the default).
    """

    name = ""
    token = ""


class WindowPredictor(Choice):
    """How an estimator carries its beliefs over prediction windows (the interface)."""

    def start(self, est: WindowedFilter) -> None:
        """At ``est.reset``: initialise ``est.window_state`` (default: None)."""
        est.window_state = None

    def carry(self, est: WindowedFilter, j, k, shared: tuple[int, int] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        r"""Carry ``est.mean`` and the covariances named in ``est.window_covs`` from
        sub-step ``j`` to ``k`` and record the window in ``est.track``.

        ``j`` and ``k`` are ints (one window for every run) or (B,) int64 arrays (run b
        from ``j[b]`` to ``k[b]``; ``k[b] = j[b]`` leaves run b exactly as it is);
        ``shared``: the window every moving run has, when the caller knows it.
        Returns the displacements ``d`` (B, N, 2) and the process noise ``S``
        (B, N, 3, 3) of the window, for the estimator's ``_propagate`` hook: every
        carried covariance is :math:`\Phi(d) P \Phi(d)^T + S`.
        """
        raise NotImplementedError

    def finish(self, est: WindowedFilter) -> None:
        """After the estimator's ``_propagate`` hook has seen the window (default: nothing)."""


class FirstOrderWindow(WindowPredictor):
    """The EKF's window: eq. 2 linearized at the estimates (closed form, one pass)."""

    name = "first_order"

    def carry(self, est: WindowedFilter, j, k, shared: tuple[int, int] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        start = est.mean
        names = est.window_covs
        # the estimator's own arrays: already (B, N, 3[, 3]) float64 (no validation pass)
        covs = tuple([getattr(est, n) for n in names])
        if isinstance(j, np.ndarray):
            # one pass over the batch: run b from j[b] to k[b] (an empty window: unchanged)
            mean, d, S, new = est.odo.window_runs_unchecked(start, j, k, est.q, covs, shared)
        else:
            mean, d, S, new = est.odo.window_unchecked(start, j, k, est.q, covs, ALL_VEHICLES)
        est.mean = mean
        for name, P in zip(names, new):
            setattr(est, name, P)
        est.track.add(j, k, start)  # ``start`` is no longer est.mean: never mutated again
        return d, S


class RangeUpdater(Choice):
    """The range terms of a joint EKF's range update (the interface)."""

    def terms(self, ev: RangeEvent, P: np.ndarray, s: np.ndarray, h: np.ndarray,
              Ha: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """The correction of the predicted range (B,) or None, and the range noise R
        ((1, 1) or (B, 1, 1)) of an update at the prior joint covariance ``P`` (B, 3M, 3M),
        CAUV in rows 0-2, the ranged vehicle's pose in rows ``3 s`` .. ``3 s + 2``;
        ``h`` (B,) the predicted range, ``Ha`` (B, 3) its CAUV Jacobian."""
        raise NotImplementedError


class LinearRange(RangeUpdater):
    """The EKF's range update: no correction, the range noise ``r_var``."""

    name = "linear"

    def terms(self, ev: RangeEvent, P: np.ndarray, s: np.ndarray, h: np.ndarray,
              Ha: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        return None, np.array([[ev.r_var]])
