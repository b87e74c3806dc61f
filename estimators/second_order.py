r"""Exact second-moment dead-reckoning window for the unicycle (heading errors of any size).

The first-order window (:meth:`estimators.models.OdometryBlock.window`) linearizes
:math:`R(\theta)` about the estimated heading. At the paper's turn-rate noise the
heading error reaches ~19 degrees, and the linearization misses the along-track
spread ("banana") and the shrinkage of the mean: even prediction-only is then
overconfident. This module propagates the first two moments *exactly* under the
filter's own Gaussian assumption, with the closed forms

.. math::  E[e^{i\varepsilon}] = e^{-\sigma^2/2}, \qquad
           E[e^{i(\varepsilon_a \pm \varepsilon_b)}] = e^{-\mathrm{Var}(\varepsilon_a \pm
           \varepsilon_b)/2}

of a Gaussian angle. Positions are complex numbers :math:`x + iy`.

Model. Over a window j -> k (n = k - j steps) with measured body velocities and
the raw odometry chain :math:`P_i, \Theta_i`, let :math:`\hat\theta_j` be the
filter's heading, :math:`\alpha = \hat\theta_j - \Theta_j` and
:math:`c_i = e^{i\alpha}(P_{i+1} - P_i)` (the estimated step i). The true step is
:math:`c_i e^{i\varepsilon_i} - dt\,e^{i(\phi_i + \varepsilon_i)}\nu_i` where
:math:`\varepsilon_i = \delta - w_i` is the heading error at step i: the prior
heading error :math:`\delta \sim N(0, P_{\theta\theta})` (jointly Gaussian with the
prior position error) minus the accumulated turn-rate noise
:math:`w_i`, :math:`\mathrm{Var}(w_i) = q_\theta dt^2 (i - j)`, and :math:`\nu_i` the
velocity noise (:math:`\phi_i = \alpha + \Theta_i`). With

.. math::  s_i = P_{\theta\theta} + q_\theta dt^2 (i - j), \qquad m_i = e^{-s_i/2}, \qquad
           a_i = c_i m_i,

* mean: :math:`\hat p_t = \hat p_j + \sum_{i<t} a_i` (every sub-step), heading as before;
  the window's displacement is :math:`\tilde d = \sum_i a_i` (shrunk by the heading
  uncertainty);
* Jacobian: by Stein's lemma the covariance of the window with anything jointly
  Gaussian with the prior is carried by :math:`\tilde\Phi = [[I, J\tilde d],[0, 1]]`
  (statistical linearization), so the 2-parameter structure of the paper survives
  with :math:`\tilde d` in place of d;
* displacement covariance, from :math:`E[e^{i(\varepsilon_i - \varepsilon_l)}] - m_i m_l =
  m_i m_l\,\mathrm{expm1}(s_{\min(i,l)})` and :math:`E[e^{i(\varepsilon_i + \varepsilon_l)}] -
  m_i m_l = m_i m_l\,\mathrm{expm1}(-s_{\min(i,l)})`:

  .. math::  A = \sum_{i,l} a_i \bar a_l\,\mathrm{expm1}(s_{\min(i,l)}) + 2 q_a n, \qquad
             C = \sum_{i,l} a_i a_l\,\mathrm{expm1}(-s_{\min(i,l)})
                 + 2 q_b \sum_i e^{2i\phi_i} e^{-2 s_i},

  :math:`\mathrm{Cov}(D) = \frac12 [[A + \Re C, \Im C], [\Im C, A - \Re C]]`
  (O(n) with running sums; :math:`q_{a,b} = (q_x \pm q_y) dt^2 / 2`);
* position-heading: :math:`E[(D - \tilde d)\varepsilon_k] = J \sum_i a_i s_i`.

The window is returned as :math:`(\tilde d, \tilde S)` with
:math:`P_k = \tilde\Phi P_j \tilde\Phi^T + \tilde S`:

.. math::  \tilde S_{pp} = \mathrm{Cov}(D) - P_{\theta\theta} (J\tilde d)(J\tilde d)^T, \quad
           \tilde S_{p\theta} = J \sum_i a_i q_\theta dt^2 (i - j), \quad
           \tilde S_{\theta\theta} = q_\theta dt^2 n,

which is positive semi-definite (the residual of the regression of D on the prior)
and tends to the first-order S(j, k) as the heading variances go to zero (tested).
:class:`SecondMomentWindow` is the window predictor (``window="second_moment"``) of any
estimator (:mod:`estimators.components`): every carried covariance gets
:math:`\tilde\Phi P \tilde\Phi^T + \tilde S`, the estimator's ``_propagate`` hook receives
:math:`(\tilde d, \tilde S)`, and the shrunk means at every sub-step are recorded for the
metrics.

Only the prediction windows are second order; lever arms and the reply window
from a FAUV's transmit instant to now (<= the guard time) stay first order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .components import WindowPredictor
from .models import OdometryBlock, apply_phi, f64

__all__ = ["second_order_window", "SecondMomentWindow"]


#: accumulator layout of :func:`_so_window_kernel` (per run and vehicle)
_ACC = 11  # d (2), A, C (2), G (2), H (2), X (2)


@njit(cache=True)
def _so_window_kernel(raw, mean, s0, n0, acc, js, ks, j0, qterms, out, dw, S, traj):
    """Continue the second-moment sums of every (run, vehicle) over sub-steps
    ``js[b]`` .. ``ks[b]`` - 1 of each run b (``ks[b] = js[b]``: run b stays where it is).

    ``s0`` (B, N): heading variance at the anchor, ``n0`` (B, N): steps since the
    anchor (updated), ``acc`` (B, N, 11): running sums since the anchor (updated).
    Writes the mean at k, the window's own displacement ``dw``, the means at
    sub-steps j+1 .. k (``traj[b, i - j0]`` for sub-step i + 1) and S-tilde from the
    anchor to k (``S``).
    ``qterms`` (1 or N, 3): the (q_a, q_b, q_theta) dt^2 rows of every vehicle or of each.
    """
    B, _, N, _ = raw.shape
    per_vehicle = qterms.shape[0] > 1
    for b in range(B):
        j, k = js[b], ks[b]
        for v in range(N):
            row = v if per_vehicle else 0
            qa, qb, qt = qterms[row, 0], qterms[row, 1], qterms[row, 2]
            alpha = mean[b, v, 2] - raw[b, j, v, 2]
            ca, sa = math.cos(alpha), math.sin(alpha)
            sv = s0[b, v]
            a0 = n0[b, v] - j  # steps since the anchor at sub-step i: i + a0
            dre, dim, are, cre, cim = acc[b, v, 0], acc[b, v, 1], acc[b, v, 2], acc[b, v, 3], \
                acc[b, v, 4]
            gre, gim, hre, him, xre, xim = acc[b, v, 5], acc[b, v, 6], acc[b, v, 7], \
                acc[b, v, 8], acc[b, v, 9], acc[b, v, 10]
            wre = 0.0
            wim = 0.0
            for i in range(j, k):
                px = raw[b, i + 1, v, 0] - raw[b, i, v, 0]
                py = raw[b, i + 1, v, 1] - raw[b, i, v, 1]
                w = qt * (i + a0)
                si = sv + w
                mi = math.exp(-0.5 * si)
                ar = mi * (ca * px - sa * py)
                ai = mi * (sa * px + ca * py)
                ep = math.expm1(si)
                em = math.expm1(-si)
                # A += |a|^2 expm1(s) + 2 Re(a G);  C += a^2 expm1(-s) + 2 a H
                are += (ar * ar + ai * ai) * ep + 2.0 * (ar * gre - ai * gim) + 2.0 * qa
                cre += (ar * ar - ai * ai) * em + 2.0 * (ar * hre - ai * him)
                cim += 2.0 * ar * ai * em + 2.0 * (ar * him + ai * hre)
                gre += ar * ep
                gim -= ai * ep
                hre += ar * em
                him += ai * em
                xre += ar * w
                xim += ai * w
                if qb != 0.0:
                    ph = 2.0 * (alpha + raw[b, i, v, 2])
                    f = 2.0 * qb * math.exp(-2.0 * si)
                    cre += f * math.cos(ph)
                    cim += f * math.sin(ph)
                dre += ar
                dim += ai
                wre += ar
                wim += ai
                traj[b, i - j0, v, 0] = mean[b, v, 0] + wre
                traj[b, i - j0, v, 1] = mean[b, v, 1] + wim
                traj[b, i - j0, v, 2] = mean[b, v, 2] + (raw[b, i + 1, v, 2] - raw[b, j, v, 2])
            n0[b, v] += k - j
            acc[b, v, 0] = dre
            acc[b, v, 1] = dim
            acc[b, v, 2] = are
            acc[b, v, 3] = cre
            acc[b, v, 4] = cim
            acc[b, v, 5] = gre
            acc[b, v, 6] = gim
            acc[b, v, 7] = hre
            acc[b, v, 8] = him
            acc[b, v, 9] = xre
            acc[b, v, 10] = xim
            dw[b, v, 0] = wre
            dw[b, v, 1] = wim
            out[b, v, 0] = mean[b, v, 0] + wre
            out[b, v, 1] = mean[b, v, 1] + wim
            out[b, v, 2] = mean[b, v, 2] + (raw[b, k, v, 2] - raw[b, j, v, 2])
            jx, jy = -dim, dre  # J d (from the anchor)
            S[b, v, 0, 0] = 0.5 * (are + cre) - sv * jx * jx
            S[b, v, 1, 1] = 0.5 * (are - cre) - sv * jy * jy
            S[b, v, 0, 1] = 0.5 * cim - sv * jx * jy
            S[b, v, 1, 0] = S[b, v, 0, 1]
            S[b, v, 0, 2] = -xim
            S[b, v, 2, 0] = -xim
            S[b, v, 1, 2] = xre
            S[b, v, 2, 1] = xre
            S[b, v, 2, 2] = qt * n0[b, v]


def second_order_window(odo: OdometryBlock, mean: np.ndarray, heading_var: np.ndarray,
                        j: int, k: int, q=None) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                         np.ndarray]:
    r"""Exact second-moment window j -> k for every vehicle (module docstring).

    Parameters
    ----------
    odo : OdometryBlock
    mean : (B, N, 3)
        Filter poses at sub-step j.
    heading_var : (B, N)
        The filters' heading variances :math:`P_{\theta\theta}` at j (>= 0).
    j, k : int
        Window, 0 <= j <= k <= T.
    q : (3,) sequence, optional
        Control-noise diagonal (default: the block's).

    Returns
    -------
    mean_k : (B, N, 3)
        :math:`\hat x_j + (\tilde d, \Theta_k - \Theta_j)`.
    d : (B, N, 2)
        :math:`\tilde d`, the displacement and the Jacobian's 2 parameters.
    S : (B, N, 3, 3)
        :math:`\tilde S`: :math:`P_k = \tilde\Phi P_j \tilde\Phi^T + \tilde S`.
    traj : (B, k - j, N, 3)
        Means at sub-steps j+1 .. k.
    """
    B, N = odo.B, odo.N
    odo.check_window(j, k)
    var_t = f64(heading_var)
    if var_t.shape != (B, N):
        raise ValueError(f"heading_var must have shape {(B, N)}, got {var_t.shape}")
    if not np.all(var_t >= 0.0):
        raise ValueError("heading_var must be >= 0 (a variance) everywhere")
    mean = odo.checked_mean(mean)
    state = _anchor_state(B, N)
    state["s0"][:] = var_t
    js = np.full(B, j, np.int64)
    return _continue(odo, state, mean, js, np.full(B, k, np.int64), j, k, q)


def _anchor_state(B: int, N: int) -> dict[str, np.ndarray]:
    """Per (run, vehicle): heading variance at the anchor ``s0``, steps since it ``n0`` and
    the running sums since it ``acc``; the covariance at the anchor ``anchor_cov``, the
    exact second moment at the last window's end ``exact``, and the belief that window
    produced (``snap_mean``, ``snap_cov``: a belief that differs from it has been updated)."""
    return {"s0": np.zeros((B, N)), "n0": np.zeros((B, N), np.int64),
            "acc": np.zeros((B, N, _ACC)), "anchor_cov": np.zeros((B, N, 3, 3)),
            "exact": np.zeros((B, N, 3, 3)), "snap_mean": np.full((B, N, 3), np.nan),
            "snap_cov": np.full((B, N, 3, 3), np.nan)}


def _continue(odo: OdometryBlock, state: dict, mean: np.ndarray, js: np.ndarray,
              ks: np.ndarray, j0: int, k1: int, q):
    """The second-moment sums continued over run b's sub-steps js[b] .. ks[b] - 1 (the
    union of the windows is j0 .. k1): the means at k, the windows' displacements,
    S-tilde from the anchors and the means at sub-steps j0 + 1 .. k1."""
    B, N = odo.B, odo.N
    qterms, _ = odo.q_terms(q)
    out = np.empty((B, N, 3))
    d = np.empty((B, N, 2))
    S = np.empty((B, N, 3, 3))
    traj = np.empty((B, k1 - j0, N, 3))
    _so_window_kernel(odo.raw, mean, state["s0"], state["n0"], state["acc"], js, ks, j0,
                      qterms, out, d, S, traj)
    return out, d, S, traj


class SecondMomentWindow(WindowPredictor):
    r"""Window predictor: exact second-moment windows (``window="second_moment"``).

    Each vehicle's moments are accumulated from its *anchor*, the last instant its
    belief was changed by anything other than a prediction window (an update, a
    reply, a GPS fix: detected by comparing the belief with the one the last
    window produced). From the anchor on, the moments are exact for the filter's
    Gaussian belief at the anchor, however many windows the events cut the time
    into (restarting the moments at every window would re-approximate the
    dead-reckoning error as Gaussian each time and lose its banana shape). With
    :math:`P_a` the covariance at the anchor and :math:`(\tilde d_{a,k}, \tilde
    S_{a,k})` the moments from it, the window j -> k returns its own displacement
    :math:`\tilde d_w` and the increment

    .. math::  S_w = P^{ex}_k - \tilde\Phi_w P^{ex}_j \tilde\Phi_w^T, \qquad
               P^{ex}_k = \tilde\Phi_{a,k} P_a \tilde\Phi_{a,k}^T + \tilde S_{a,k}

    (the exact moments at k and j from the anchor), so that every carried covariance
    (``window_covs``; the estimator's ``_propagate`` gets :math:`(\tilde d_w, S_w)` for
    joint covariances and REKF Jacobians) is
    :math:`\tilde\Phi_w P \tilde\Phi_w^T + S_w` and the vehicle's own covariance is
    the exact one :math:`P^{ex}_k` (when the estimator carries it with other Jacobians,
    e.g. FEJ, it gets the exact increment :math:`S_w` on top of them). Each vehicle uses
    its own filter's heading variance (``est.cov[..., 2, 2]``: the local filter, or the
    joint marginal for the centralized EKF). The means at every sub-step are recorded
    as marks of the track (they are no longer the odometry chain carried from the
    window start).

    Windows of their own in each run (a GPS fix in some runs) are carried run by run
    with the same operations as a window shared by the batch, so a run's numbers never
    depend on the other runs of its batch. The state lives in ``est.window_state``.
    """

    name = "second_moment"
    token = "smw"

    def carry(self, est, j, k, shared: tuple[int, int] | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        start = est.mean
        cov_j = est.cov
        B, N = est.B, est.N
        st = est.window_state
        if st is None:
            st = est.window_state = _anchor_state(B, N)
        # an updated belief (or the first window) starts a new anchor
        moved = np.any(start != st["snap_mean"], axis=2) \
            | np.any(cov_j != st["snap_cov"], axis=(2, 3))
        if moved.any():
            st["s0"][moved] = np.maximum(cov_j[..., 2, 2], 0.0)[moved]
            st["n0"][moved] = 0
            st["acc"][moved] = 0.0
            st["anchor_cov"][moved] = cov_j[moved]
            st["exact"][moved] = cov_j[moved]
        per_run = isinstance(j, np.ndarray)
        if per_run:
            js, ks = j, k
            j0, k1 = int(js.min()), int(ks.max())
        else:
            js, ks, j0, k1 = np.full(B, j, np.int64), np.full(B, k, np.int64), j, k
        mean, dw, S_a, traj = _continue(est.odo, st, start, js, ks, j0, k1, est.q)
        # the exact second moment at k from the anchor, and its increment over the window
        # (against the exact moment at j, which the estimator may carry with other Jacobians)
        P_exact = apply_phi(st["anchor_cov"], st["acc"][..., :2], S_a)
        S_w = P_exact - apply_phi(st["exact"], dw)
        S_w = 0.5 * (S_w + np.swapaxes(S_w, -1, -2))
        st["exact"] = P_exact
        for name in est.window_covs:
            setattr(est, name, apply_phi(getattr(est, name), dw, S_w))
        est.mean = mean
        est.track.add(j, k, start)
        for t in range(k1 - j0):  # sub-step j0 + 1 + t, in the runs whose window holds it
            est.track.mark(j0 + 1 + t, traj[:, t],
                           (js <= j0 + t) & (j0 + t < ks) if per_run else None)
        return dw, S_w

    def finish(self, est) -> None:
        st = est.window_state  # the belief the window produced (after ``_propagate``)
        st["snap_mean"] = est.mean.copy()
        st["snap_cov"] = est.cov.copy()
