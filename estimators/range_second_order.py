r"""Second-order range update (the Gaussian second-order filter) for the joint EKFs.

The range :math:`h = \|q_0 - q_s\|` between the CAUV and FAUV ``s`` (ranged points
:math:`q = p - \ell`, lever arms from odometry) is curved on the scale of the
position uncertainty when a vehicle is far from known: its Hessian with respect
to the relative position :math:`r = q_0 - q_s` is

.. math::  \nabla^2 h = \frac{I_2 - u u^T}{h}, \qquad u = r / h,

so a first-order update ignores the mean offset
:math:`E[h] - h(\hat x) \approx \frac12 \mathrm{tr}(\nabla^2 h\, P_r)` and the extra spread
:math:`\frac12 \mathrm{tr}(\nabla^2 h\, P_r\, \nabla^2 h\, P_r)` of the predicted range,
where :math:`P_r = P_{00} + P_{ss} - P_{0s} - P_{s0}` is the covariance of the relative
position (position blocks of the joint or SEKF covariance). The second-order filter
(Athans, Wishner, Bertolini 1968; Gelb 1974, sec. 6.1) uses

.. math::  \hat z = h(\hat x) + \tfrac12 \mathrm{tr}(\nabla^2 h\, P_r), \qquad
           R_{eff} = R + \tfrac12 \mathrm{tr}(\nabla^2 h\, P_r\, \nabla^2 h\, P_r),

with the same Jacobian row H (Joseph update with :math:`R_{eff}`, which for the optimal
gain equals :math:`P - K S K^T` with :math:`S = H P H^T + R_{eff}`). Both terms vanish
as :math:`P_r / h \to 0` (far vehicles or small uncertainty) and the update is then the
first-order one. The heading enters the range only through the lever arms (at most the
guard time of motion) and its second-order terms are left out. Since H is unchanged, a
FEJ filter keeps gaining no information along the unobservable directions.

:class:`SecondOrderRange` is the range updater (``ranges="second_order"``) of the filters
whose range update is one EKF update of a joint covariance (:mod:`estimators.components`):
Alg2's SEKF (:class:`~estimators.alg2_slam_ekf.Alg2SlamEKF`), the centralized EKF and
Alg1's augmented [CAUV, CCFAUV] covariance.
"""

from __future__ import annotations

import numpy as np

from .components import RangeUpdater

__all__ = ["range_second_order_terms", "SecondOrderRange"]


def range_second_order_terms(P: np.ndarray, s: np.ndarray, h: np.ndarray, u: np.ndarray,
                             r_var: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Mean correction (B,) and :math:`R_{eff}` (B, 1, 1) of a range CAUV - FAUV ``s``.

    Parameters
    ----------
    P : (B, 3N, 3N)
        Prior joint covariance (pose of vehicle v in rows 3v .. 3v+2; the CAUV is 0).
    s : (B,) int
        The ranged FAUV.
    h : (B,)
        Predicted range :math:`h(\hat x)` (> 0).
    u : (B, 2)
        Unit vector from the FAUV's ranged point to the CAUV's.
    r_var : float
        Range noise variance R.
    """
    P = np.asarray(P, float)
    B = P.shape[0]
    b = np.arange(B)
    o = 3 * np.asarray(s, np.int64)
    idx = np.stack([np.zeros(B, np.int64), np.ones(B, np.int64), o, o + 1], axis=1)
    Ps = P[b[:, None, None], idx[:, :, None], idx[:, None, :]]  # (B, 4, 4) positions
    Pr = Ps[:, :2, :2] + Ps[:, 2:, 2:] - Ps[:, :2, 2:] - Ps[:, 2:, :2]
    hs = np.maximum(np.asarray(h, float), 1e-9)
    G = (np.eye(2)[None] - u[:, :, None] * u[:, None, :]) / hs[:, None, None]
    M = G @ Pr
    corr = 0.5 * np.trace(M, axis1=1, axis2=2)
    extra = 0.5 * np.einsum("bij,bji->b", M, M)
    return corr, (float(r_var) + extra)[:, None, None]


class SecondOrderRange(RangeUpdater):
    """The Gaussian second-order range update (module docstring)."""

    name = "second_order"
    token = "sor"

    def terms(self, ev, P: np.ndarray, s: np.ndarray, h: np.ndarray,
              Ha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return range_second_order_terms(P, s, h, np.ascontiguousarray(Ha[:, :2]), ev.r_var)
