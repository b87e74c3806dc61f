r"""Invariant EKF versions of Alg2 and the centralized EKF (Barrau and Bonnabel).

References: A. Barrau and S. Bonnabel, "The invariant extended Kalman filter as a stable
observer", IEEE TAC 62(4), 2017; "An EKF-SLAM algorithm with consistency properties",
arXiv:1510.06263, 2015.

Each pose is an element of SE(2), :math:`X = (R(\theta), p)`. The unicycle with body-frame
controls moves as :math:`\dot X = X\,\nu` (eq. 8), and the *right-invariant* error
:math:`\eta = X \hat X^{-1}` of a prediction with the same controls stays constant:
:math:`\frac{d}{dt}(X\hat X^{-1}) = X\nu\hat X^{-1} - X\hat X^{-1}\hat X\nu\hat X^{-1} = 0`.
In exponential coordinates, :math:`X = \exp(\xi)\,\hat X` with
:math:`\xi = (\rho, \varphi)`, first order:

.. math::  p = \hat p + \rho + \varphi\,J\hat p, \qquad \theta = \hat\theta + \varphi,
           \qquad \xi = T(\hat p)\,\delta, \quad
           T(\hat p) = \begin{bmatrix} I_2 & -J\hat p \\ 0 & 1 \end{bmatrix},

where :math:`\delta = (p - \hat p, \theta - \hat\theta)` is the standard EKF's error.

*Prediction.* The error's Jacobian is the identity and the noise enters through the
adjoint, :math:`P_\xi \leftarrow P_\xi + \mathrm{Ad}_{\hat X} Q\,\mathrm{Ad}_{\hat X}^T`. For
the unicycle this is *exactly* the standard prediction expressed in :math:`\xi`:
:math:`T(\hat p_k)\,\Phi(k, j)\,T(\hat p_j)^{-1} = I` because the window Jacobian is
:math:`\Phi = [[I_2, J(\hat p_k - \hat p_j)],[0, 1]]`, and
:math:`T(\hat p_k) S(j,k) T(\hat p_k)^T` is the accumulated adjoint noise. So the filters
below keep the covariance in the standard coordinates, :math:`P = T^{-1} P_\xi T^{-T}`,
predict exactly as their parents, and differ in the update only.

*Update* (:func:`invariant_update`). With :math:`\mathcal T = \mathrm{blkdiag}(T(\hat p_v))`
over the vehicles at the prior:

.. math::

    P_\xi = \mathcal T P \mathcal T^T, \qquad H_\xi = H \mathcal T^{-1}, \qquad
    K = P_\xi H_\xi^T (H_\xi P_\xi H_\xi^T + R)^{-1}, \qquad \hat\xi = K y,

    P_\xi^+ = (I - K H_\xi) P_\xi (I - K H_\xi)^T + K R K^T \quad \text{(Joseph)},

    \hat X_v^+ = \exp(\hat\xi_v)\,\hat X_v:\quad
    \hat\theta_v^+ = \hat\theta_v + \hat\varphi_v, \quad
    \hat p_v^+ = R(\hat\varphi_v)\,\hat p_v + V(\hat\varphi_v)\,\hat\rho_v, \quad
    V(\varphi) = \frac{\sin\varphi}{\varphi} I_2 + \frac{1 - \cos\varphi}{\varphi} J,

    P^+ = \mathcal T(\hat p^+)^{-1} P_\xi^+ \mathcal T(\hat p^+)^{-T}

(bias states, when there are any, are vectors: identity in :math:`\mathcal T`, additive
correction). The range Jacobian in :math:`\xi` is :math:`\partial h/\partial\rho_a = u^T`,
:math:`\partial h/\partial\varphi_a = u^T J \hat q_a` for the ranged point
:math:`\hat q_a` of vehicle a (its position or lever-armed point), the negatives for b.

*Consistency.* A common rigid motion G of the whole team, :math:`X_v \to G X_v`, gives the
same :math:`\xi` for every vehicle whatever the estimate: the unobservable directions in
:math:`\xi` are the constant :math:`N = [I_3; \dots; I_3]`. They stay in the null space of
every range Jacobian (:math:`u^T - u^T = 0`, :math:`u^T J(\hat q_a - \hat q_b) = 0`) and the
prediction keeps them (identity Jacobian), so no range adds information along the
team's global translation and rotation, without FEJ's frozen linearization points
(tested: the information along N is zero up to round-off).

*Reduction.* :math:`K_\xi = \mathcal T K`, so :math:`P_\xi^+ = \mathcal T P^+_{EKF}\mathcal T^T`
and the invariant update differs from the EKF's only through the curvature of the
exponential and the re-linearization of the covariance at the posterior, both of the
order of the correction squared: with small noise every filter here equals its parent,
and with two vehicles, exact messages and an instantaneous exchange ``alg2_inv`` equals
``cekf_inv`` as Alg2 equals the CEKF (tested).

Messages: none added; the invariant update is CAUV-side algebra (``alg2_inv``: 27 / 18
bytes as ``alg2``; ``alg2_bias_inv``: 31 / 27 as ``alg2_bias``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .alg2_slam_ekf import Alg2SlamEKF
from .bias_alg2 import Alg2Bias
from .bias_centralized import CentralizedBias
from .centralized_ekf import CentralizedEKF
from .ekf import joseph_update, symmetrize_run
from .variants import Variant

__all__ = ["invariant_update", "to_invariant", "from_invariant", "Alg2Invariant",
           "CentralizedInvariant", "Alg2BiasInvariant", "CentralizedBiasInvariant"]


@njit(cache=True)
def _transform_kernel(x, P, stride, sign, out):
    """out = T P T^T with T = blkdiag over vehicles of [[I, sign * (-J p)], [0, 1]] on each
    pose block (p from ``x``; identity on any other row). sign = +1: T, -1: T^{-1}."""
    B, n = x.shape
    N = n // stride
    for b in range(B):
        for r in range(n):
            for c in range(n):
                out[b, r, c] = P[b, r, c]
        # rows: (x, y) rows += sign * (-J p) * theta row; -J p = (p_y, -p_x)
        for v in range(N):
            o = stride * v
            tx, ty = sign * x[b, o + 1], -sign * x[b, o]
            for c in range(n):
                h = out[b, o + 2, c]
                out[b, o, c] += tx * h
                out[b, o + 1, c] += ty * h
        for v in range(N):
            o = stride * v
            tx, ty = sign * x[b, o + 1], -sign * x[b, o]
            for r in range(n):
                h = out[b, r, o + 2]
                out[b, r, o] += tx * h
                out[b, r, o + 1] += ty * h
        symmetrize_run(out[b])


def to_invariant(x: np.ndarray, P: np.ndarray, stride: int = 3) -> np.ndarray:
    r""":math:`P_\xi = \mathcal T P \mathcal T^T` for joint states ``x`` (B, n), ``P`` (B, n, n)
    whose vehicle v's pose is at rows ``stride * v`` .. ``+ 2``."""
    out = np.empty_like(P)
    _transform_kernel(np.ascontiguousarray(x), np.ascontiguousarray(P), int(stride), 1.0, out)
    return out


def from_invariant(x: np.ndarray, P_xi: np.ndarray, stride: int = 3) -> np.ndarray:
    r""":math:`P = \mathcal T^{-1} P_\xi \mathcal T^{-T}` (inverse of :func:`to_invariant`)."""
    out = np.empty_like(P_xi)
    _transform_kernel(np.ascontiguousarray(x), np.ascontiguousarray(P_xi), int(stride), -1.0,
                      out)
    return out


@njit(cache=True)
def _retract_kernel(x, xi, applied, stride, out):
    """out = exp(xi) x per vehicle pose (module docstring); other rows: x + xi."""
    B, n = x.shape
    N = n // stride
    for b in range(B):
        for i in range(n):
            out[b, i] = x[b, i]
        if not applied[b]:
            continue
        for v in range(N):
            o = stride * v
            rx, ry, ph = xi[b, o], xi[b, o + 1], xi[b, o + 2]
            c, s = np.cos(ph), np.sin(ph)
            if abs(ph) > 1e-8:
                a, bb = s / ph, (1.0 - c) / ph
            else:
                a, bb = 1.0 - ph * ph / 6.0, 0.5 * ph
            px, py = x[b, o], x[b, o + 1]
            out[b, o] = c * px - s * py + a * rx - bb * ry
            out[b, o + 1] = s * px + c * py + bb * rx + a * ry
            out[b, o + 2] = x[b, o + 2] + ph
            for i in range(3, stride):
                out[b, o + i] = x[b, o + i] + xi[b, o + i]


def invariant_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, y: np.ndarray, R: np.ndarray,
                     mask: np.ndarray, gate: float | None = None, stride: int = 3):
    r"""One masked, optionally gated, right-invariant EKF update of joint states (module
    docstring): ``x`` (B, n) with vehicle v's pose at rows ``stride * v`` .. ``+ 2`` (any
    further rows of each vehicle: vector states), ``P`` (B, n, n) in standard
    coordinates, ``H`` (B, m, n) the standard Jacobian at ``x``, innovation ``y`` (B, m),
    noise ``R``. Returns ``(x+, P+, UpdateResult)``; runs not applied are returned
    unchanged (bit for bit)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    B, n = x.shape
    P_xi = to_invariant(x, P, stride)
    # H_xi = H T^{-1}: theta column += H_p . J p  (T^{-1} = [[I, J p], [0, 1]])
    H = np.array(np.broadcast_to(H, (B,) + np.shape(H)[-2:]), dtype=np.float64)
    xv = x.reshape(B, -1, stride)
    Hv = H.reshape(B, H.shape[1], -1, stride)
    jpx, jpy = -xv[..., 1], xv[..., 0]  # J p
    Hv[..., 2] += Hv[..., 0] * jpx[:, None] + Hv[..., 1] * jpy[:, None]
    xi, P_xi_new, res = joseph_update(np.zeros_like(x), P_xi, H, y, R, mask=mask, gate=gate)
    x_new = np.empty_like(x)
    _retract_kernel(x, xi, res.applied, int(stride), x_new)
    P_new = from_invariant(x_new, P_xi_new, stride)
    P_new = np.where(res.applied[:, None, None], P_new, P)
    return x_new, P_new, res


class CentralizedInvariant(CentralizedEKF):
    """The centralized EKF with right-invariant range updates (module docstring)."""

    name = "cekf_inv"
    real_data = True
    #: the window predictor and the range updater compose (FEJ is what the invariant
    #: update replaces)
    choices = ("window", "ranges")

    def _joint_update(self, x, P, H, y, R, valid):
        return invariant_update(x, P, H, y, R, valid, self.gate, 3)


class Alg2Invariant(Alg2SlamEKF):
    """Algorithm 2 with right-invariant SEKF updates (module docstring); REKFs and messages
    as in Alg2."""

    name = "alg2_inv"
    real_data = True
    choices = ("window", "ranges")

    def _joint_update(self, x, P, H, y, R, valid):
        return invariant_update(x, P, H, y, R, valid, self.gate, 3)


class CentralizedBiasInvariant(CentralizedBias):
    """``cekf_bias`` with right-invariant updates of the poses (biases: vector states)."""

    name = "cekf_bias_inv"

    def _joint_update(self, x, P, H, y, R, valid):
        return invariant_update(x, P, H, y, R, valid, self.gate, 5)


class Alg2BiasInvariant(Alg2Bias):
    """``alg2_bias`` with right-invariant SEKF updates of the poses (biases: vector states)."""

    name = "alg2_bias_inv"

    def _joint_update(self, x, P, H, y, R, valid):
        return invariant_update(x, P, H, y, R, valid, self.gate, 5)


ESTIMATORS = {"cekf_inv": CentralizedInvariant, "alg2_inv": Alg2Invariant,
              "cekf_bias_inv": CentralizedBiasInvariant, "alg2_bias_inv": Alg2BiasInvariant,
              # with the second-moment window and the second-order range update
              # (estimators.variants): the invariant update in place of FEJ
              "alg2_inv_smw_sor": Variant("alg2_inv", window="second_moment",
                                          ranges="second_order"),
              "cekf_inv_smw_sor": Variant("cekf_inv", window="second_moment",
                                          ranges="second_order")}
