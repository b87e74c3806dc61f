r"""Alg1: the augmented-state EKF of Section III (Algorithm 1).

Every vehicle runs its own 3-state EKF (eq. 2, prediction) between
observations. When a range from the currently communicating FAUV (CCFAUV)
``s`` reaches the CAUV, the CAUV builds the augmented state and covariance of
Algorithm 1, steps i-ii,

.. math::

    \hat x_p = \begin{bmatrix} \hat x_{CAUV} \\ \hat x_{CCFAUV} \end{bmatrix}, \qquad
    P_p = \begin{bmatrix} P_{CAUV} & 0 \\ 0 & P_{CCFAUV} \end{bmatrix},

with the cross terms set to **zero even if the pair met before** (the paper's
"false assumption [that] will lead to a repetitive use of the same evidence
and an overconfidence"), and applies one EKF range update to both (step iii,
Joseph form, optionally chi-square gated, eq. 2 with
:math:`h = \|p_{CAUV} - p_{CCFAUV}\|`). Each vehicle then returns to its own
3-state filter: the CAUV keeps its part, and the CCFAUV's part goes back to
it in the reply (:data:`~estimators.base.POSE_COV_REPLY`), which the FAUV
carries from its transmit time to now with its own odometry.

Timing (propagation delay): ``x_CCFAUV`` is the pose the FAUV transmitted
(its belief at the transmit sub-step ``ev.tx_index``); the CAUV part is its
belief at the processing sub-step, ranged through the lever arm
:meth:`~estimators.base.Estimator.cauv_lever` back to the reception instant.

Messages: uplink :data:`~estimators.base.POSE_COV_UPLINK` (20 bytes: id,
time, x, y, theta, cov3), downlink :data:`~estimators.base.POSE_COV_REPLY`
(18 bytes). Both fit the 32-byte frame.

Expected behaviour (and what ``coopnav consistency`` measures): because the
cross-covariances are dropped, Alg1 re-uses evidence and is overconfident
(average NEES above the chi-square bounds).
"""

from __future__ import annotations

import numpy as np

from .base import POSE_COV_REPLY, POSE_COV_UPLINK, Estimator, message_pose
from .ekf import joseph_update, range_measurement, symmetrize
from .events import RangeEvent
from .models import wrap

__all__ = ["Alg1AugmentedEKF", "message_pose"]


class Alg1AugmentedEKF(Estimator):
    """Algorithm 1: [CAUV, CCFAUV] EKF range update with block-diagonal prior.

    Parameters are those of :class:`~estimators.base.Estimator`; ``ranges`` chooses the
    range update of the augmented pair (``"second_order"``: from its block-diagonal
    relative-position covariance, :mod:`estimators.range_second_order`).
    """

    name = "alg1"
    uplink = POSE_COV_UPLINK
    downlink = POSE_COV_REPLY
    choices = ("window", "ranges")

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        """Algorithm 1, steps 2a i-iii, for every run with a valid range."""
        msg = ev.message
        B = self.B
        f_pose, f_cov = message_pose(msg)
        lever = self.cauv_lever(ev)
        # i-ii) augmented state and block-diagonal covariance (cross terms zero)
        x = np.concatenate([self.mean[:, 0], f_pose], axis=1)  # (B, 6)
        P = np.zeros((B, 6, 6))
        P[:, :3, :3] = self.cov[:, 0]
        P[:, 3:, 3:] = f_cov
        # iii) EKF range update of both (Joseph form)
        h, Ha, Hb = range_measurement(x[:, :2], x[:, 2], lever, x[:, 3:5], x[:, 5], None)
        H = np.concatenate([Ha, Hb], axis=1)[:, None, :]
        corr, R = self.ranges.terms(ev, P, np.ones(B, np.int64), h, Ha)  # CCFAUV: entry 1
        y = (ev.z - h if corr is None else ev.z - h - corr)[:, None]
        x_new, P_new, res = joseph_update(x, P, H, y, R, mask=valid, gate=self.gate)
        ok = res.applied
        self.rejected += valid & ~ok
        self.updates += ok
        # back to the standard mode: each vehicle its own 3-state filter
        self.mean[:, 0] = np.where(ok[:, None], x_new[:, :3], self.mean[:, 0])
        self.cov[:, 0] = np.where(ok[:, None, None], symmetrize(P_new[:, :3, :3]),
                                  self.cov[:, 0])
        own = self._tx["mean"]  # the sender's own (unwrapped) pose at transmission
        post = x_new[:, 3:].copy()
        post[:, 2] = own[:, 2] + wrap(x_new[:, 5] - f_pose[:, 2])
        self.reply_to_sender(ev, post, P_new[:, 3:, 3:], ok)


ESTIMATORS = {"alg1": Alg1AugmentedEKF}
