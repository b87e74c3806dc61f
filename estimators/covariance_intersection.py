r"""Covariance intersection (CI): the consistent decentralized reference (not in the paper).

After Carrillo-Arce, Nerurkar, Gordillo and Roumeliotis, "Decentralized
multi-robot cooperative localization using covariance intersection" (IROS
2013): every vehicle keeps only its own 3-state EKF; when two vehicles
interact, each fuses the other's estimate with covariance intersection,
which stays consistent whatever the (unknown) correlation between the two
estimates.

The exact fusion used here (range-only adaptation)
--------------------------------------------------
The range :math:`z = h(x_a, x_b) + r` links the CAUV ``a`` (prior
:math:`\hat x_a, P_a`, ranged through its lever arm to the reception instant)
and the CCFAUV ``b`` (the decoded message :math:`\hat x_b, P_b` at its
transmit time). With :math:`H_a, H_b` the Jacobians, vehicle ``a`` sees the
pseudo-measurement :math:`z` of its own state whose error is
:math:`H_b \tilde x_b + r`. The two *estimates* may be correlated in any
way; the range noise ``r`` is independent of both (split CI). For a weight
:math:`\omega \in (0, 1]` the update is one EKF (Joseph) update with

.. math::

    P^-_a = P_a / \omega, \qquad
    R_\mathrm{eff} = H_b P_b H_b^T / (1 - \omega) + R,

i.e. :math:`P^{-1} = \omega P_a^{-1} + H_a^T R_\mathrm{eff}^{-1} H_a` in
information form, consistent for any cross-covariance between
:math:`\tilde x_a` and :math:`\tilde x_b` (the CI theorem applied to the
correlated parts). :math:`\omega` minimises the trace of the posterior
*position* covariance (heading is in rad^2, not commensurate with m^2),

.. math::

    \operatorname{tr}_{xy} P(\omega) = \frac{\operatorname{tr}_{xy} P_a}{\omega}
      - \frac{\|(P_a H_a^T)_{xy}\|^2}{\omega^2 (H_a P_a H_a^T/\omega + R_\mathrm{eff})},

found by a 48-point grid on (0, 1] refined by golden-section search, all
vectorized over runs; :math:`\omega = 1` means "ignore the range"
(:math:`R_\mathrm{eff} \to \infty`). With ``split=False`` the range noise is
also scaled, :math:`R_\mathrm{eff} = (H_b P_b H_b^T + R)/(1 - \omega)`: the
classic CI of the prior with the whole pseudo-measurement (more conservative).

The CCFAUV ``b`` is updated symmetrically from the CAUV's *prior* (the CAUV
computes it and sends the result in the reply,
:data:`~estimators.base.POSE_COV_REPLY`), so neither update uses the other's
posterior. Gating uses the innovation variance
:math:`H_a P_a H_a^T + H_b P_b H_b^T + R` (correlation ignored).

Messages: uplink :data:`~estimators.base.POSE_COV_UPLINK` (20 bytes), downlink
:data:`~estimators.base.POSE_COV_REPLY` (18 bytes).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import POSE_COV_REPLY, POSE_COV_UPLINK, Estimator, message_pose
from .ekf import joseph_update, range_measurement
from .events import RangeEvent
from .models import wrap

__all__ = ["CovarianceIntersection", "ci_weight", "ci_update"]

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def _trace_xy(w: np.ndarray, T: np.ndarray, g: np.ndarray, m: np.ndarray, sb: np.ndarray,
              R: float, split: bool) -> np.ndarray:
    one_m = np.maximum(1.0 - w, 1e-12)
    r_eff = sb / one_m + R if split else (sb + R) / one_m
    return T / w - g / (w * w * (m / w + r_eff))


def ci_weight(P: np.ndarray, H: np.ndarray, sb: np.ndarray, R: float, split: bool = True,
              grid: int = 48, iters: int = 24) -> np.ndarray:
    """The CI weight omega (B,) minimising the posterior position trace.

    Parameters
    ----------
    P : (B, n, n) prior of the vehicle being updated (position in rows 0, 1).
    H : (B, n) its range Jacobian.
    sb : (B,) the other vehicle's projected variance ``H_b P_b H_b^T``.
    R : range noise variance.
    """
    PH = (P @ H[..., None])[..., 0]  # (B, n)
    T = P[:, 0, 0] + P[:, 1, 1]
    g = PH[:, 0] ** 2 + PH[:, 1] ** 2
    m = np.einsum("bi,bi->b", H, PH)
    ws = np.linspace(1.0 / grid, 1.0, grid)  # (G,)
    f = _trace_xy(ws[None, :], T[:, None], g[:, None], m[:, None], sb[:, None], R, split)
    i = np.argmin(f, axis=1)
    lo = ws[np.maximum(i - 1, 0)]
    hi = ws[np.minimum(i + 1, grid - 1)]
    best_w = ws[i]
    best_f = f[np.arange(len(i)), i]
    a, c = lo.copy(), hi.copy()
    x1 = c - _GOLDEN * (c - a)
    x2 = a + _GOLDEN * (c - a)
    f1 = _trace_xy(x1, T, g, m, sb, R, split)
    f2 = _trace_xy(x2, T, g, m, sb, R, split)
    for _ in range(iters):
        left = f1 < f2
        c = np.where(left, x2, c)
        a = np.where(left, a, x1)
        x2n = np.where(left, x1, a + _GOLDEN * (c - a))
        x1n = np.where(left, c - _GOLDEN * (c - a), x2)
        f2n = np.where(left, f1, _trace_xy(x2n, T, g, m, sb, R, split))
        f1n = np.where(left, _trace_xy(x1n, T, g, m, sb, R, split), f2)
        x1, x2, f1, f2 = x1n, x2n, f1n, f2n
    w = 0.5 * (a + c)
    fw = _trace_xy(w, T, g, m, sb, R, split)
    return np.where(fw <= best_f, w, best_w)


def ci_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, y: np.ndarray, sb: np.ndarray,
              R: float, mask: np.ndarray,
              split: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CI range update of one vehicle (see the module docstring). Returns (x, P, omega)."""
    w = ci_weight(P, H, sb, R, split)
    one_m = np.maximum(1.0 - w, 1e-12)
    r_eff = sb / one_m + R if split else (sb + R) / one_m
    x_new, P_new, _ = joseph_update(x, P / w[:, None, None], H[:, None, :], y[:, None],
                                    r_eff[:, None, None], mask=mask)
    P_new = np.where(mask[:, None, None], P_new, P)
    return x_new, P_new, w


class CovarianceIntersection(Estimator):
    """Decentralized CI range fusion (CAUV and CCFAUV), consistent under unknown correlation.

    Parameters
    ----------
    split : bool
        Keep the range noise out of the intersection (default True); False
        scales it too (classic CI of the prior and the pseudo-measurement).
    **kwargs
        Those of :class:`~estimators.base.Estimator`.
    """

    name = "ci"
    uplink = POSE_COV_UPLINK
    downlink = POSE_COV_REPLY

    def __init__(self, *args: Any, split: bool = True, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.split = bool(split)

    def _reset_extra(self) -> None:
        self.omega_cauv = np.ones(self.B)
        self.omega_fauv = np.ones(self.B)

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        xb, Pb = message_pose(ev.message)
        xa = self.mean[:, 0].copy()
        Pa = self.cov[:, 0].copy()
        lever = self.cauv_lever(ev)
        h, Ha, Hb = range_measurement(xa[:, :2], xa[:, 2], lever, xb[:, :2], xb[:, 2], None)
        y = ev.z - h
        sa = np.einsum("bi,bij,bj->b", Ha, Pa, Ha)
        sb = np.einsum("bi,bij,bj->b", Hb, Pb, Hb)
        nis = y * y / (sa + sb + ev.r_var)
        ok = valid & np.isfinite(nis)
        if self.gate is not None:
            ok &= nis <= self.gate
        self.rejected += valid & ~ok
        self.updates += ok
        if not ok.any():
            return
        xa_new, Pa_new, wa = ci_update(xa, Pa, Ha, y, sb, ev.r_var, ok, self.split)
        xb_new, Pb_new, wb = ci_update(xb, Pb, Hb, y, sa, ev.r_var, ok, self.split)
        self.omega_cauv = np.where(ok, wa, self.omega_cauv)
        self.omega_fauv = np.where(ok, wb, self.omega_fauv)
        self.mean[:, 0] = xa_new
        self.cov[:, 0] = Pa_new
        own = self._tx["mean"]
        post = xb_new.copy()
        post[:, 2] = own[:, 2] + wrap(xb_new[:, 2] - xb[:, 2])
        self.reply_to_sender(ev, post, Pb_new, ok)


ESTIMATORS = {"ci": CovarianceIntersection}
