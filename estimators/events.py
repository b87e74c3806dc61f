"""What estimators receive: odometry blocks and events. Never ground truth.

A simulation (or a dataset replay) is cut into *blocks* of ``T`` time steps.
Each block delivers one :class:`~estimators.models.OdometryBlock` (measured
controls of every vehicle) and a time-ordered list of events at sub-step
indices ``0 .. T``:

* :class:`TxEvent`    the scheduled FAUV transmits its message (the estimator
                      builds it from what that FAUV knows),
* :class:`RangeEvent` the CAUV has received that message and measured the
                      one-way travel time; processed at the event's sub-step,
* :class:`GpsEvent`   pose fixes of surfaced vehicles.

All arrays have a leading batch axis ``B`` (independent runs).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TxEvent", "RangeEvent", "GpsEvent", "Event"]


@dataclass
class TxEvent:
    """The FAUV ``sender[b]`` transmits at sub-step ``index`` in the runs where ``active``."""

    index: int
    time: float
    sender: np.ndarray  # (B,) int vehicle index
    active: np.ndarray  # (B,) bool


@dataclass
class RangeEvent:
    """A one-way-travel-time range from ``sender`` to the CAUV, processed at ``index``.

    ``z`` is the measured range (m), valid where ``valid``. The transmission
    happened ``tx_lag`` seconds and the reception ``rx_lag[b]`` seconds before
    the processing time (propagation delay and guard time): the ranged points
    are the sender at transmission and the CAUV at reception. ``message`` is
    the decoded payload that travelled with the range (filled in by the
    driver, from the estimator's own uplink layout).
    """

    index: int
    time: float
    receiver: int
    sender: np.ndarray  # (B,) int
    valid: np.ndarray  # (B,) bool
    z: np.ndarray  # (B,)
    r_var: float
    rx_lag: np.ndarray  # (B,) s
    tx_lag: float  # s
    tx_index: int
    message: dict[str, np.ndarray] | None = field(default=None)


@dataclass
class GpsEvent:
    """Pose fixes ``z`` (B, N, 3) of the vehicles where ``mask`` (B, N), noise ``R`` (3, 3)."""

    index: int
    time: float
    mask: np.ndarray
    z: np.ndarray
    R: np.ndarray

    def fauv_fixes(self) -> GpsEvent | None:
        """This event without the CAUV's fixes (vehicle 0), or None when no FAUV has one:
        the part a joint filter hands to its FAUVs' local filters."""
        if not self.mask[:, 1:].any():
            return None
        mask = self.mask.copy()
        mask[:, 0] = False
        return GpsEvent(self.index, self.time, mask, self.z, self.R)


Event = TxEvent | RangeEvent | GpsEvent
