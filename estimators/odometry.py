r"""Closed-form dead-reckoning windows over a block of measured controls (the motion model:
:mod:`estimators.motion`).

:class:`OdometryBlock` integrates a block of measured controls once (the *raw
chain*, starting from the origin with heading 0) and keeps running sums, so that
any filter, from any pose at any sub-step ``j``, can be carried to sub-step
``k`` in one vectorized step with exactly the mean and covariance that ``k-j``
EKF predictions (eq. 2) would give:

.. math::

    P_k = \Phi(k,j) P_j \Phi(k,j)^T + S(j,k), \qquad
    S(j,k) = \sum_{i=j}^{k-1} \Phi(k,i+1) B_i Q B_i^T \Phi(k,i+1)^T .

``S(j,k)`` is the covariance of the dead-reckoning noise collected over the
window, i.e. exactly what Alg2's REKF accumulates after a reset (eq. 6).
A filter whose heading at ``j`` is :math:`\hat\theta_j` sees the raw chain
rotated by :math:`\alpha = \hat\theta_j - \Theta_j`; ``S`` rotates with it.
"""

from __future__ import annotations

import numpy as np

from . import window_kernels as wk
from .motion import as_batch, f64, first_outside, integrate

__all__ = ["OdometryBlock", "as_q", "ALL_VEHICLES"]

#: the ``vehicle`` argument of the window kernels meaning "every vehicle" (no index)
ALL_VEHICLES = np.zeros(0, np.int64)
#: (q_a, q_b, q_theta) dt^2 rows (1 or N, 3) and "any q_b != 0" of each (q, dt) seen
_QTERMS: dict = {}


def as_q(q, n_vehicles: int):
    """A filter's control-noise variances: a tuple of 3 floats (every vehicle), or a
    read-only (n_vehicles, 3) float array (vehicle v's diagonal of Q in row v).

    Raises ValueError for any other shape or for negative or non-finite entries.
    """
    if isinstance(q, np.ndarray) and q.ndim == 2 or (
            not isinstance(q, np.ndarray) and len(q) > 0
            and isinstance(q[0], (list, tuple, np.ndarray))):
        a = np.array(q, dtype=np.float64)
        if a.shape != (n_vehicles, 3):
            raise ValueError(f"q must be 3 variances or an array of shape ({n_vehicles}, 3) "
                             f"(one row per vehicle), got shape {a.shape}")
        if not (np.all(np.isfinite(a)) and np.all(a >= 0)):
            raise ValueError(f"q must be finite and non-negative, got {a.tolist()}")
        a.setflags(write=False)
        return a
    t = tuple(float(v) for v in q)
    if len(t) != 3:
        raise ValueError(f"q must be 3 variances or an array of shape ({n_vehicles}, 3) "
                         f"(one row per vehicle), got {len(t)} values")
    return t


def _pad(covs: tuple, filler: np.ndarray) -> tuple:
    """``covs`` with ``filler`` appended up to 2 arrays: the window kernels read only the first
    ``ncov``, and one tuple length is one numba specialization for the 0, 1 or 2 covariances
    a filter carries (each specialization is a compile on the first run)."""
    return covs if len(covs) >= 2 else covs + (filler,) * (2 - len(covs))


def _window_outputs(B: int, M: int, ncov: int) -> tuple:
    """Fresh outputs of a window over (B, M) filters: means, displacements, noise and
    ``ncov`` carried covariances."""
    return (np.empty((B, M, 3)), np.empty((B, M, 2)), np.empty((B, M, 3, 3)),
            tuple([np.empty((B, M, 3, 3)) for _ in range(ncov)]))


class OdometryBlock:
    """Measured controls of one block, integrated once for every filter.

    Parameters
    ----------
    u : array (B, T, N, 3)
        Measured controls at sub-steps 0 .. T-1 (what the dead-reckoning sensor
        reports; never the truth).
    dt : float
        Time step.
    q : (3,) sequence or (N, 3) array, optional
        Default diagonal of the control-noise covariance Q (one for every vehicle, or
        vehicle v's in row v); each filter may pass its own to :meth:`noise`.
    raw : array (B, T+1, N, 3), optional
        The chain ``integrate(0, u, dt)`` when the caller already computed it
        (the World integrates the measured controls while it draws them).

    Attributes
    ----------
    raw : (B, T+1, N, 3)
        The raw chain: poses integrated from the origin with heading 0;
        ``pos`` (B, T+1, N, 2) and ``theta`` (B, T+1, N) are views of it.
    """

    def __init__(self, u: np.ndarray, dt: float, q=(0.0, 0.0, 0.0),
                 raw: np.ndarray | None = None) -> None:
        self.u = u
        self.dt = float(dt)
        self.B, self.T, self.N = u.shape[:3]
        self.q = q if type(q) is tuple and all(type(v) is float for v in q) else \
            as_q(q, self.N)
        if raw is None:
            raw = integrate(np.zeros((self.B, self.N, 3)), u, dt)
        elif raw.shape != (self.B, self.T + 1, self.N, 3) or raw.dtype != np.float64 \
                or not raw.flags.c_contiguous:
            raise ValueError(f"raw must be a C-contiguous float64 array of shape "
                             f"{(self.B, self.T + 1, self.N, 3)}, got {raw.dtype} {raw.shape}")
        self.raw = raw
        self.theta = raw[..., 2]  # (B, T+1, N)
        self.pos = raw[..., :2]  # (B, T+1, N, 2)
        self._wsums: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._asums: dict[tuple[int, int], np.ndarray] = {}

    def _window_sums(self, j: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Sums over i = j..k-1 of P_{i+1} (B, N, 2) and of P_{i+1} P_{i+1}^T as (xx, xy, yy).

        Computed on demand for the windows filters actually ask for (the same few
        per block for every estimator) and cached; cheaper than running sums.
        """
        key = (j, k)
        hit = self._wsums.get(key)
        if hit is None:
            c1 = np.empty((self.B, self.N, 2))
            c2 = np.empty((self.B, self.N, 3))
            wk.window_sums_kernel(self.raw, j, k, c1, c2)
            hit = self._wsums[key] = (c1, c2)
        return hit

    def _aniso_sums(self, j: int, k: int) -> np.ndarray:
        """Sums over i = j..k-1 of cos/sin(2 Theta_i) (B, N, 2): only needed when q_vx != q_vy."""
        key = (j, k)
        hit = self._asums.get(key)
        if hit is None:
            hit = self._asums[key] = np.empty((self.B, self.N, 2))
            wk.aniso_kernel(self.raw, j, k, hit)
        return hit

    def check_window(self, j: int, k: int) -> None:
        """``ValueError`` unless 0 <= j <= k <= T (a window of this block)."""
        if not 0 <= j <= k <= self.T:
            raise ValueError(f"window must satisfy 0 <= j <= k <= T={self.T}, got j={j}, k={k}")

    def checked_mean(self, mean: np.ndarray) -> np.ndarray:
        """``mean`` as float64 poses (B, N, 3) of this block's runs and vehicles, else
        ``ValueError`` naming the shapes."""
        mean = f64(mean)
        if mean.shape != (self.B, self.N, 3):
            raise ValueError(f"mean must have shape {(self.B, self.N, 3)}, got {mean.shape}")
        return mean

    # ------------------------------------------------------------------
    def advance_mean(self, mean: np.ndarray, j: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        r"""Carry poses ``mean`` (B, N, 3) at sub-step j to sub-step k.

        With :math:`\alpha = \hat\theta_j - \Theta_j` the rotation between the
        filter's frame and the raw chain, :math:`d = R(\alpha)(P_k - P_j)` and
        :math:`\hat x_k = \hat x_j + (d, \Theta_k - \Theta_j)`.
        Returns the new poses and the world-frame displacement d = p_k - p_j
        (B, N, 2), the two parameters of the window's Jacobian Phi(k, j).
        """
        self.check_window(j, k)
        mean = self.checked_mean(mean)
        out = np.empty_like(mean)
        d = np.empty((self.B, self.N, 2))
        wk.advance_kernel(self.raw, mean, ALL_VEHICLES, j, k, out, d)
        return out, d

    def window(self, mean: np.ndarray, j: int, k: int, q=None,
               covs: tuple[np.ndarray, ...] = (),
               vehicle: np.ndarray | None = None) -> tuple:
        r"""One dead-reckoning window (eq. 2 applied k - j times) for every filter.

        Returns ``(mean_k, d, S, covs_k)``: :meth:`advance_mean`, :meth:`noise`
        (for the headings of ``mean`` at j) and, for each covariance
        P (B, N, 3, 3) in ``covs``, :math:`\Phi(k,j) P \Phi(k,j)^T + S(j,k)`
        (:func:`~estimators.motion.apply_phi`), computed in one pass. With ``vehicle`` (B,)
        only that vehicle of each run: ``mean`` (B, 3), ``covs`` (B, 3, 3) and results
        without the vehicle axis.
        """
        if not 0 <= j <= k <= self.T:
            self.check_window(j, k)
        B = self.B
        M = self.N if vehicle is None else 1
        mean = f64(mean).reshape(B, M, 3)
        covs = tuple([f64(P).reshape(B, M, 3, 3) for P in covs])
        veh = ALL_VEHICLES if vehicle is None else self.vehicles(vehicle)
        out, d, S, new = self.window_unchecked(mean, j, k, q, covs, veh)
        if vehicle is not None:
            return out[:, 0], d[:, 0], S[:, 0], tuple([P[:, 0] for P in new])
        return out, d, S, new

    def window_unchecked(self, mean: np.ndarray, j: int, k: int, q, covs: tuple,
                         veh: np.ndarray) -> tuple:
        """:meth:`window` on validated inputs: mean (B, M, 3), covs (B, M, 3, 3) float64,
        ``veh`` (B,) vehicle indices for M = 1 or empty for M = N; 0 <= j <= k <= T."""
        B, M = mean.shape[0], mean.shape[1]
        qterms, aniso = self.q_terms(q)
        out, d, S, new = _window_outputs(B, M, len(covs))
        c1, c2 = self._window_sums(j, k)
        an = self._aniso_sums(j, k) if aniso else c1
        wk.window_kernel(self.raw, c1, c2, an, mean, veh, j, k, qterms, len(covs),
                         _pad(covs, S), out, d, S, _pad(new, S))
        return out, d, S, new

    def window_runs(self, mean: np.ndarray, js: np.ndarray, ks: np.ndarray, q=None,
                    covs: tuple[np.ndarray, ...] = ()) -> tuple:
        r""":meth:`window` for every vehicle, with a window of its own in each run: run b
        goes from sub-step ``js[b]`` to ``ks[b]`` (``ks[b] = js[b]``: its state is copied
        unchanged, d = 0, S = 0). Run b's results are bit-identical to those of
        ``window(mean, js[b], ks[b])``. Returns ``(mean_k, d, S, covs_k)``."""
        B = self.B
        js = as_batch(js, (B,), np.int64, "js")
        ks = as_batch(ks, (B,), np.int64, "ks")
        if np.any(js < 0) or np.any(ks < js) or np.any(ks > self.T):
            raise ValueError(f"windows must satisfy 0 <= js <= ks <= T={self.T}")
        mean = f64(mean).reshape(B, self.N, 3)
        covs = tuple([f64(P).reshape(B, self.N, 3, 3) for P in covs])
        return self.window_runs_unchecked(mean, js, ks, q, covs)

    def window_runs_unchecked(self, mean: np.ndarray, js: np.ndarray, ks: np.ndarray, q,
                              covs: tuple, shared: tuple[int, int] | None = None) -> tuple:
        """:meth:`window_runs` on validated inputs (int64 js, ks (B,)); ``shared``: the
        window (j, k) every moving run has, when the caller knows it."""
        B, M = mean.shape[0], mean.shape[1]
        qterms, aniso = self.q_terms(q)
        out, d, S, new = _window_outputs(B, M, len(covs))
        j0, k0 = shared if shared is not None else wk.shared_window(js, ks)
        if j0 >= 0:
            # the runs that move share one window (the usual case): its cached sums
            c1, c2 = self._window_sums(j0, k0)
            an = self._aniso_sums(j0, k0) if aniso else c1
        else:
            c1 = np.empty((B, self.N, 2))
            c2 = np.empty((B, self.N, 3))
            wk.window_sums_runs_kernel(self.raw, js, ks, c1, c2)
            if aniso:
                an = np.empty((B, self.N, 2))
                wk.aniso_runs_kernel(self.raw, js, ks, an)
            else:
                an = c1
        wk.window_runs_kernel(self.raw, c1, c2, an, mean, js, ks, qterms, len(covs),
                              _pad(covs, S), out, d, S, _pad(new, S))
        return out, d, S, new

    def q_terms(self, q) -> tuple[np.ndarray, bool]:
        """(q_a, q_b, q_theta) dt^2 of the control-noise diagonal ``q`` (default the block's)
        as rows (1, 3) for one Q of every vehicle or (N, 3) per vehicle, and whether any
        q_b = (q_x - q_y) / 2 is non-zero (the anisotropic sums are then needed)."""
        q = self.q if q is None else q
        if isinstance(q, tuple):
            key = (q, self.dt)
        else:
            q = np.asarray(q, dtype=np.float64)
            if q.shape == (3,):
                q = tuple(float(v) for v in q)
                key = (q, self.dt)
            elif q.shape == (self.N, 3):
                key = (q.tobytes(), self.N, self.dt)
            else:
                raise ValueError(f"q must be 3 variances or an array of shape ({self.N}, 3), "
                                 f"got shape {q.shape}")
        hit = _QTERMS.get(key)
        if hit is None:
            rows = [q] if isinstance(q, tuple) else [tuple(float(v) for v in r) for r in q]
            dt2 = self.dt * self.dt
            terms = np.empty((len(rows), 3))
            for i, (qx, qy, qt) in enumerate(rows):
                terms[i] = 0.5 * (qx + qy) * dt2, 0.5 * (qx - qy) * dt2, qt * dt2
            terms.setflags(write=False)
            hit = (terms, bool(np.any(terms[:, 1] != 0.0)))
            if len(_QTERMS) < 256:
                _QTERMS[key] = hit
        return hit

    def mean_traj(self, mean: np.ndarray, j: int, k: int) -> np.ndarray:
        """Poses at sub-steps j+1 .. k from ``mean`` at j: array (B, k-j, N, 3).

        The same operations as :meth:`advance_mean` (``mean + d``): bit-identical at k.
        """
        self.check_window(j, k)
        mean = self.checked_mean(mean)
        out = np.empty((self.B, k - j, self.N, 3))
        wk.mean_traj_kernel(self.raw, mean, j, k, out)
        return out

    def noise(self, heading: np.ndarray, j: int, k: int, q=None,
              vehicle: np.ndarray | None = None) -> np.ndarray:
        r"""S(j, k) (B, N, 3, 3) in the frame of a filter whose heading at j is ``heading``.

        With n = k - j, :math:`\alpha` as in :meth:`advance_mean`,
        :math:`X = \sum_{i=j}^{k-1} (P_k - P_{i+1})(P_k - P_{i+1})^T` (from the
        window sums :math:`\sum P_{i+1}`, :math:`\sum P_{i+1}P_{i+1}^T`) and
        :math:`Y = R(\alpha) X R(\alpha)^T`, for :math:`Q = diag(q_x, q_y, q_\theta)`:

        .. math::

            S_{pp} = dt^2 q_\theta\, J Y J^T + dt^2 \sum_{i=j}^{k-1} \left(q_a I_2 + q_b
                     \begin{bmatrix}\cos 2\phi_i & \sin 2\phi_i\\ \sin 2\phi_i & -\cos 2\phi_i
                     \end{bmatrix}\right),

            S_{p\theta} = dt^2 q_\theta\, J R(\alpha) (n P_k - \textstyle\sum P_{i+1}), \qquad
            S_{\theta\theta} = dt^2 q_\theta\, n,

        with :math:`q_a = (q_x+q_y)/2`, :math:`q_b = (q_x-q_y)/2` and the filter's
        heading :math:`\phi_i = \alpha + \Theta_i` at step i.

        ``q`` is the filter's assumed control-noise diagonal (default: the block's): 3
        variances for every vehicle, or an (N, 3) array, vehicle v's in row v.
        With ``vehicle`` (B,) only that vehicle of each run: ``heading`` (B,) and the
        result (B, 3, 3).
        """
        self.check_window(j, k)
        qterms, aniso = self.q_terms(q)
        B, N = self.B, self.N
        if vehicle is None:
            head = f64(heading)
            veh = ALL_VEHICLES
            if head.shape != (B, N):
                raise ValueError(f"heading must have shape {(B, N)}, got {head.shape}")
        else:
            head = f64(heading).reshape(B, 1)
            veh = self.vehicles(vehicle)
        S = np.zeros((B, head.shape[1], 3, 3))
        if k > j:
            c1, c2 = self._window_sums(j, k)
            an = self._aniso_sums(j, k) if aniso else c1
            wk.noise_kernel(self.raw, c1, c2, an, head, veh, j, k, qterms, S)
        return S if vehicle is None else S[:, 0]

    def vehicles(self, vehicle) -> np.ndarray:
        """``vehicle`` (an index, or (B,) indices) as checked (B,) int64 vehicle indices."""
        v = as_batch(vehicle, (self.B,), np.int64, "vehicle")
        if first_outside(v, 0, self.N - 1) >= 0:
            raise ValueError(f"vehicle indices must be in [0, {self.N - 1}], got {v}")
        return v

    def displacement_since(self, frac_index: np.ndarray, k: int, heading_k: np.ndarray,
                           vehicle: np.ndarray | int) -> np.ndarray:
        """World-frame displacement of ``vehicle`` from fractional sub-step to ``k``.

        ``frac_index`` (B,) may lie between sub-steps (linear interpolation of
        the raw chain). The result (B, 2) is expressed in the frame of a filter
        whose heading at ``k`` is ``heading_k`` (B,): it is the lever arm that
        carries a pose at ``k`` back to the earlier time.
        """
        self.check_window(0, k)
        B = self.B
        out = np.empty((B, 2))
        wk.displacement_kernel(self.raw, as_batch(frac_index, (B,), name="frac_index"), k,
                               as_batch(heading_k, (B,), name="heading_k"),
                               self.vehicles(vehicle), out)
        return out
