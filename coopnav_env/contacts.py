"""The contact table and the action masks, kept by :class:`~coopnav_env.core.Core`.

After every slot the CAUV knows, about each FAUV, what its last delivered exchange told it:
the time of that exchange, the range measured, and (estimators that send messages) the
FAUV's position std it reported, with its reported position and covariance shape when the
observation spec encodes them. The same slot fixes which actions the next one allows.
:class:`~coopnav_env.observation.ObservationSpec` only encodes this state into features.

Every input is an estimator output or schedule state, never the truth.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["record_slot", "apply_masks", "NO_EXCHANGES"]

#: (delivered, target, z) of a slot without a delivered exchange (or a reset)
NO_EXCHANGES = (np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0))


@njit(cache=True, nogil=True)
def record_slot(cov, mean, t, delivered, target, z, has_messages, reports, transit, budget_ok,
                pos_std, t_range, last_range, table_std, report_pos, report_shape, cauv_mask,
                fauv_mask):
    """One slot's bookkeeping in every copy b (arrays over the B copies, written in place).

    * ``pos_std`` (B, N) <- every vehicle's position std ``sqrt(P_xx + P_yy)`` from ``cov``;
    * where ``delivered[b]`` (length 0: no exchange in any copy), the exchange with FAUV
      ``s = target[b]`` at time ``t``: ``t_range`` of the CAUV and of FAUV s, ``last_range``
      <- ``z[b]``, and with ``has_messages`` the FAUV's report: ``table_std`` <- its
      position std, and with ``reports`` its position ``mean[b, s, :2]`` and shape
      (std along east and north, correlation) in ``report_pos`` / ``report_shape``;
    * the masks of the next slot: the CAUV may range FAUV i unless it is in transit
      (``transit``), a FAUV may surface while ``budget_ok``; silence and staying at depth
      are always allowed.
    """
    B, N = pos_std.shape
    n = N - 1
    for b in range(B):
        for v in range(N):
            pos_std[b, v] = math.sqrt(max(cov[b, v, 0, 0] + cov[b, v, 1, 1], 0.0))
        if delivered.shape[0] > 0 and delivered[b]:
            s = target[b]
            t_range[b, 0] = t
            t_range[b, s] = t
            last_range[b, s - 1] = z[b]
            if has_messages:
                table_std[b, s - 1] = pos_std[b, s]
                if reports:
                    report_pos[b, s - 1, 0] = mean[b, s, 0]
                    report_pos[b, s - 1, 1] = mean[b, s, 1]
                    sx = math.sqrt(max(cov[b, s, 0, 0], 0.0))
                    sy = math.sqrt(max(cov[b, s, 1, 1], 0.0))
                    report_shape[b, s - 1, 0] = sx
                    report_shape[b, s - 1, 1] = sy
                    report_shape[b, s - 1, 2] = cov[b, s, 0, 1] / max(sx * sy, 1e-300) \
                        if sx * sy > 0 else 0.0
        cauv_mask[b, 0] = 1
        for i in range(n):
            cauv_mask[b, i + 1] = 0 if transit[b, i + 1] else 1
            fauv_mask[b, i, 0] = 1
            fauv_mask[b, i, 1] = 1 if budget_ok[b] else 0


@njit(cache=True, nogil=True)
def apply_masks(cauv_mask, fauv_mask, target, surface, tgt, full, invalid_cauv, invalid_fauv):
    """The commands a slot plays under the masks (in place, arrays over the B copies).

    ``target`` (B,) and ``surface`` (B, n): the requested range target (0 = silence) and
    surfacing commands; a masked target becomes silence and a masked surfacing command
    "stay at depth" (``tgt`` (B,), ``full`` (B, n + 1), the CAUV's column False), flagged
    in ``invalid_cauv`` (B,) and ``invalid_fauv`` (B, n).
    """
    B, n = surface.shape
    for b in range(B):
        ok = cauv_mask[b, target[b]] == 1
        tgt[b] = target[b] if ok else 0
        invalid_cauv[b] = not ok
        full[b, 0] = False
        for i in range(n):
            allowed = fauv_mask[b, i, 1] == 1
            full[b, i + 1] = surface[b, i] and allowed
            invalid_fauv[b, i] = surface[b, i] and not allowed
