"""The message exchange's compiled bookkeeping, shared by every estimator.

What :class:`~estimators.base.Estimator` does at a transmission (:func:`on_tx_kernel`) and
when it answers the sender (:func:`reply_runs_kernel`, :func:`reply_roundtrip` through the
downlink's byte encoding, :func:`put_vehicle_kernel` for the sender's restarted filter):
one compiled call each, for every run of the batch.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .messages import MessageLayout, roundtrip_kernel
from .models import wrap1

__all__ = ["REPLY_NAMES", "on_tx_kernel", "put_vehicle_kernel", "reply_kernel",
           "reply_roundtrip", "reply_runs_kernel"]


@njit(cache=True)
def put_vehicle_kernel(ok, s, mean_src, cov_src, mean, cov):
    """mean[b, s[b]] = mean_src[b] and cov[b, s[b]] = cov_src[b] where ok[b] (in place)."""
    for b in range(ok.shape[0]):
        if ok[b]:
            v = s[b]
            for i in range(3):
                mean[b, v, i] = mean_src[b, i]
                for j in range(3):
                    cov[b, v, i, j] = cov_src[b, i, j]


@njit(cache=True)
def on_tx_kernel(s, active, size, mean, cov, fix_since_tx, bytes_sent, mean_tx, cov_tx):
    """At a transmission, in every run: the sender's pose and covariance into ``mean_tx``,
    ``cov_tx``, its fix-since-transmission flag cleared, ``size`` bytes counted where
    ``active`` (in place)."""
    for b in range(s.shape[0]):
        v = s[b]
        for i in range(3):
            mean_tx[b, i] = mean[b, v, i]
            for j in range(3):
                cov_tx[b, i, j] = cov[b, v, i, j]
        fix_since_tx[b, v] = False
        if active[b]:
            bytes_sent[b] += size


@njit(cache=True)
def reply_runs_kernel(ok, s, fix_since_tx, size, bytes_sent, got):
    """The runs a reply reaches (``got``: ``ok`` and no GPS fix of the sender since its
    transmission), ``size`` bytes counted in each (in place); returns how many."""
    n = 0
    for b in range(ok.shape[0]):
        got[b] = ok[b] and not fix_since_tx[b, s[b]]
        if got[b]:
            bytes_sent[b] += size
            n += 1
    return n


#: what :func:`reply_kernel` can put in a downlink column (``MessageLayout.sources``)
REPLY_NAMES = ("id", "time", "flags", "x", "y", "theta")


@njit(cache=True)
def reply_kernel(s, time, mean_tx, cov_tx, src, kinds, offs, cov_off, half_pos, half, values,
                  data, vals, P, sd, need):
    """The CAUV's reply in every run through its byte encoding, in place: the columns
    ``values`` (column c: entry ``src[c]`` of :data:`REPLY_NAMES`, from the sender ``s``,
    ``time``, no flags and the pose ``mean_tx``, heading wrapped) and ``cov_tx`` through
    :func:`~estimators.messages.roundtrip_kernel`, then the received x and y into
    ``mean_tx`` and the received heading re-attached to its own with a wrapped difference.
    Returns the round trip's value (-1: a value cannot be encoded)."""
    B = s.shape[0]
    for b in range(B):
        for c in range(src.shape[0]):
            k = src[c]
            if k == 0:
                values[c, b] = s[b]
            elif k == 1:
                values[c, b] = time
            elif k == 2:
                values[c, b] = 0.0
            elif k == 5:
                values[c, b] = wrap1(mean_tx[b, 2])
            else:
                values[c, b] = mean_tx[b, k - 3]
    pending = roundtrip_kernel(values, kinds, offs, cov_off, half_pos, half, cov_tx, data, vals,
                               P, sd, need)
    if pending < 0:
        return pending
    for c in range(src.shape[0]):
        k = src[c]
        for b in range(B):
            if k == 3 or k == 4:
                mean_tx[b, k - 3] = vals[c, b]
            elif k == 5:
                mean_tx[b, 2] += wrap1(vals[c, b] - mean_tx[b, 2])
    return pending


def reply_roundtrip(layout: MessageLayout, owner: str, s: np.ndarray, time: float,
                    mean_tx: np.ndarray, cov_tx: np.ndarray) -> np.ndarray:
    """A reply to the senders ``s`` (B,) through ``layout``'s byte encoding
    (:func:`reply_kernel`; ``mean_tx`` (B, 3) in place): returns the received covariance
    (``cov_tx`` if the layout carries none). ``owner`` names the estimator in the error a
    layout with a field the kernel cannot fill raises."""
    src = layout.sources(REPLY_NAMES, f"{owner}'s reply")
    values = np.empty((len(src), len(s)))
    data, vals, P, sd, need = bufs = layout.roundtrip_buffers(len(s))
    pending = reply_kernel(np.ascontiguousarray(s, np.int64), float(time), mean_tx, cov_tx,
                           src, *layout.kernel_plan, values, *bufs)
    if pending < 0:  # the encoding names the field
        layout.encode(layout.from_columns(values, {"cov": cov_tx}))
    layout.finish_cov(pending, P, sd, need)
    return P if layout.kernel_plan[2] >= 0 else cov_tx
