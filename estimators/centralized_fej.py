r"""First-estimates Jacobians (FEJ): no spurious information along the unobservable directions.

With ranges only, the team's global translation and rotation are unobservable
(Section V). At the joint estimate :math:`\hat X` the unobservable directions are

.. math::  N(\hat X) = \begin{bmatrix} I_2 & J\hat p_0 \\ 0 & 1 \\ \vdots & \vdots \\
           I_2 & J\hat p_{N-1} \\ 0 & 1 \end{bmatrix} \quad (3N \times 3),

(translation along x, y; rotation about the origin). The standard EKF evaluates
the window Jacobian :math:`\Phi_i = [[I_2, J d_i],[0, 1]]` with
:math:`d_i = \hat p_{i,k|j} - \hat p_{i,j|j}`, the displacement from the
*posterior* at j, while the last range Jacobian used the *prior*
:math:`\hat p_{i,j|j-1}`. Then :math:`\Phi N(\hat X_{j|j-1}) \ne N(\hat X_{k|j})` and the
product of the Jacobians the filter used no longer has :math:`N` in its null
space: each range adds information along the global rotation (Huang, Trawny,
Mourikis, Roumeliotis 2011).

The first-estimates-Jacobian (FEJ) EKF evaluates every Jacobian at the first
estimate of each state: the window Jacobian uses

.. math::  d_i^{FEJ} = \hat p_{i,k|j} - \hat p_{i,j|j-1}
           = d_i + (\hat p_{i,j|j} - \hat p_{i,j|j-1}),

so that :math:`\Phi^{FEJ} N(\hat X_{j|j-1}) = N(\hat X_{k|j})`, and the range Jacobian
is evaluated at the priors :math:`\hat p_{i,k|j}` (the first estimates; innovation
from the current estimate, as before). Since the range Jacobian satisfies
:math:`H(\hat X) N(\hat X) = 0` at any point where both are evaluated (the range is
invariant to a rigid motion of the team, lever arms included), the propagated
null space stays in the null space of every range Jacobian: the information the
filter gains along the global translation and rotation is zero up to round-off
(``track_nullspace`` measures it; tested). Only the covariance changes; no
byte is added (the centralized EKF sends none anyway).

FEJ is the ``fej`` flag of the centralized EKF (``cekf_fej``:
:class:`~estimators.centralized_ekf.CentralizedEKF`) and of Alg2's SEKF (``alg2_fej``:
:class:`~estimators.alg2_slam_ekf.Alg2SlamEKF`, where the same idea applies to the entries
the SEKF moves); ``fej=False`` is the standard filter (``track_nullspace`` still measures
the information it gains along N). This module holds the null space and its propagation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["team_nullspace", "propagate_nullspace"]


def team_nullspace(mean: np.ndarray) -> np.ndarray:
    r"""Unobservable directions :math:`N(\hat X)` (B, 3N, 3) of poses ``mean`` (B, N, 3).

    Columns: translation along x, along y, rotation about the origin
    (:math:`\partial(p_i, \theta_i)/\partial\varphi = (J p_i, 1)`).
    """
    mean = np.asarray(mean, float)
    B, N, _ = mean.shape
    out = np.zeros((B, N, 3, 3))
    out[:, :, 0, 0] = 1.0
    out[:, :, 1, 1] = 1.0
    out[:, :, 0, 2] = -mean[..., 1]
    out[:, :, 1, 2] = mean[..., 0]
    out[:, :, 2, 2] = 1.0
    return out.reshape(B, 3 * N, 3)


def propagate_nullspace(null: np.ndarray, d: np.ndarray, move: np.ndarray | None = None
                        ) -> np.ndarray:
    r""":math:`\Phi\,N` for :math:`\Phi = \mathrm{blkdiag}([[I_2, J d_i],[0, 1]])`.

    ``null`` (B, 3N, m), ``d`` (B, N, 2), ``move`` (B, N) bool (others: identity).
    """
    B, n3, m = null.shape
    N = n3 // 3
    r = null.reshape(B, N, 3, m).copy()
    jd = np.stack([-d[..., 1], d[..., 0]], axis=-1)  # (B, N, 2)
    if move is not None:
        jd = jd * move[..., None]
    r[:, :, :2, :] += jd[..., None] * r[:, :, 2:3, :]
    return r.reshape(B, n3, m)
