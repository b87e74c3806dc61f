r"""CONA (Bahr, Leonard and Fallon, IJRR 2009) as the paper uses it, and "CONA, modified".

Section IV of the paper compares against CONA, "based on circles
intersection to estimate the CAUV position". coopnav implements exactly this
rule (``"cona"``):

1. The CAUV treats the FAUVs' transmitted positions as known (no
   covariance). Every valid range ``r_k`` to FAUV position ``c_k`` says the
   CAUV, at its reception instant, was on the circle ``(c_k, r_k)``.
2. Two successive valid ranges (usually to different FAUVs under round robin)
   are combined with the CAUV's dead-reckoned displacement between the two
   reception instants, :math:`\Delta = \hat p_2^{DR} - \hat p_1`: the CAUV at
   reception 2 lies on the circle ``(c_2, r_2)`` and on the first circle moved
   by :math:`\Delta`, ``(c_1 + Delta, r_1)``.
3. If the two circles meet, of the two intersections the one nearer the
   dead-reckoned position :math:`\hat p_2^{DR}` is kept (:func:`intersect_circles`).
4. **Circles that do not meet** (too far apart, or one inside the other): the
   fix is the midpoint of the two circles' nearest points, on the line of
   centres (the least-squares point on that line). **Concentric** circles
   (centres closer than 1 mm): no fix.
5. The CAUV's position is reset to the fix (its heading is not touched: CONA
   has no heading information); the current range becomes "range 1" of the
   next pair. The **first** valid range only starts a pair (no fix). A lost
   range leaves the stored one in place (a longer baseline next time). A GPS
   fix of the CAUV itself (not in the paper) forgets the stored range.

Reported covariance. CONA has no covariance model; coopnav reports the
linearized covariance of the fix it made, so that NEES can be computed: with
unit normals :math:`u_1 = (p - c_1 - \Delta)/r_1`, :math:`u_2 = (p - c_2)/r_2`
and :math:`U = [u_1, u_2]^T`, the two circle equations give
:math:`U\,\delta p = [\delta r_1 + u_1^T \delta\Delta,\ \delta r_2]`, so the fix
information is :math:`U^T W^{-1} U` with
:math:`W = \mathrm{diag}(R + u_1^T P_\Delta u_1, R)`, where :math:`P_\Delta` is
the dead-reckoning covariance of the displacement (heading uncertainty at
range 1 and the noise collected since). The FAUV positions count as exact, as
CONA assumes. This information is regularized with the dead-reckoning
position covariance (information form) so that the result stays finite for
tangent or non-meeting circles (where :math:`U` is singular); the
position-heading cross terms are zeroed and the heading variance is the dead
reckoning one. This is what CONA itself would claim, not an honest bound
(``coopnav consistency`` shows how far it is from one).

"CONA, modified" (``"cona_modified"``, the paper's 22.3 m variant: "estimate
not only the CAUV position but FAUV positions as well"): after the CAUV's fix,
the ranged FAUV ``s`` is corrected by the same rule with the roles swapped:
it treats the CAUV's fixed positions as known, combines this range with its
*previous* range (the CAUV fix then, the range then, and its own
dead-reckoned displacement between its two transmit instants), intersects
the two circles, keeps the point nearer its transmitted position, and the CAUV
sends it the new position (:data:`CONA_REPLY`, 7 bytes); the FAUV carries it
from its transmit time to now with its own odometry. Its first range only
starts its pair.

Messages: uplink :data:`CONA_UPLINK` (9 bytes: id, time, x, y), downlink (modified
only) :data:`CONA_REPLY`.
"""

from __future__ import annotations

import numpy as np

from .base import Estimator
from .ekf import symmetrize
from .events import GpsEvent, RangeEvent, TxEvent
from .messages import MessageLayout

__all__ = ["CONA", "CONAModified", "intersect_circles", "fix_covariance", "CONA_UPLINK",
           "CONA_REPLY"]

CONA_UPLINK = MessageLayout("cona_uplink", (("id", "id"), ("time", "time"), ("x", "pos"),
                                            ("y", "pos")))
CONA_REPLY = MessageLayout("cona_reply", (("id", "id"), ("x", "pos"), ("y", "pos")))

_CONCENTRIC = 1e-3


def intersect_circles(c1: np.ndarray, r1: np.ndarray, c2: np.ndarray, r2: np.ndarray,
                      near: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersection of circles (c1, r1) and (c2, r2) nearer ``near`` (batched).

    Parameters
    ----------
    c1, c2, near : (B, 2); r1, r2 : (B,)

    Returns
    -------
    p : (B, 2)
        The intersection nearer ``near``; for circles that do not meet, the
        midpoint of their nearest points on the line of centres; for
        concentric circles, ``near`` itself.
    met : (B,) bool
        The circles intersect (or touch).
    fixed : (B,) bool
        A fix was made (False only for concentric circles).
    """
    v = c2 - c1
    D = np.sqrt(np.sum(v * v, axis=-1))
    fixed = D > _CONCENTRIC
    Ds = np.where(fixed, D, 1.0)
    u = v / Ds[:, None]
    a = (Ds * Ds + r1 * r1 - r2 * r2) / (2 * Ds)
    h2 = r1 * r1 - a * a
    met = fixed & (h2 >= 0) & (D <= r1 + r2) & (D >= np.abs(r1 - r2))
    hh = np.sqrt(np.maximum(h2, 0.0))
    perp = np.stack([-u[:, 1], u[:, 0]], -1)
    base = c1 + a[:, None] * u
    pa = base + hh[:, None] * perp
    pb = base - hh[:, None] * perp
    da = np.sum((pa - near) ** 2, -1)
    db = np.sum((pb - near) ** 2, -1)
    p_meet = np.where((da <= db)[:, None], pa, pb)
    # not meeting: nearest pair of points on the line of centres, parameter t along u
    t1 = np.stack([r1, -r1, r1, -r1], -1)
    t2 = np.stack([Ds - r2, Ds - r2, Ds + r2, Ds + r2], -1)
    k = np.argmin(np.abs(t1 - t2), axis=-1)
    idx = np.arange(len(k))
    t = 0.5 * (t1[idx, k] + t2[idx, k])
    p_gap = c1 + t[:, None] * u
    p = np.where(met[:, None], p_meet, p_gap)
    p = np.where(fixed[:, None], p, near)
    return p, met, fixed


def fix_covariance(p: np.ndarray, c1: np.ndarray, r1: np.ndarray, c2: np.ndarray,
                   r2: np.ndarray, P_delta: np.ndarray, R: float,
                   P_prior: np.ndarray) -> np.ndarray:
    """Linearized covariance (B, 2, 2) of a circle-intersection fix (see module docstring).

    ``c1`` is the first circle's centre already moved by the displacement,
    ``P_delta`` (B, 2, 2) the displacement's covariance, ``P_prior`` (B, 2, 2)
    the dead-reckoning position covariance used as a regularizer.
    """
    def unit(w, r):
        n = np.sqrt(np.sum(w * w, -1))
        return w / np.where(n > 1e-9, n, 1.0)[:, None]

    u1 = unit(p - c1, r1)
    u2 = unit(p - c2, r2)
    w1 = R + np.einsum("bi,bij,bj->b", u1, P_delta, u1)
    w2 = np.full_like(w1, R)
    info = (u1[:, :, None] * u1[:, None, :]) / w1[:, None, None] \
        + (u2[:, :, None] * u2[:, None, :]) / w2[:, None, None]
    prior = symmetrize(P_prior) + 1e-9 * np.eye(2)
    info = info + np.linalg.inv(prior)
    return symmetrize(np.linalg.inv(info))


class CONA(Estimator):
    """Circle-intersection resets of the CAUV position (Bahr et al. 2009), see module doc."""

    name = "cona"
    uplink = CONA_UPLINK
    downlink = None
    #: acc_P: dead-reckoning covariance since the last reset, carried like ``cov``
    window_covs = ("cov", "acc_P")
    #: also correct the ranged FAUV ("CONA, modified")
    modify_fauv = False

    def _reset_extra(self) -> None:
        B, N = self.B, self.N
        # range 1 of the CAUV's current pair: FAUV position, range, CAUV position at reception
        self.have1 = np.zeros(B, bool)
        self.c1 = np.zeros((B, 2))
        self.r1 = np.zeros(B)
        self.p1 = np.zeros((B, 2))
        # dead-reckoning covariance since the last reset (per vehicle), for P_delta
        self.acc_P = np.zeros((B, N, 3, 3))
        self.acc_P[..., 2, 2] = self.cov[..., 2, 2]
        self.fixes = np.zeros(B, np.int64)
        self.no_meet = np.zeros(B, np.int64)
        # modified: per FAUV, its previous range (CAUV fix, range, own position at tx)
        self.f_have = np.zeros((B, N), bool)
        self.f_c = np.zeros((B, N, 2))
        self.f_r = np.zeros((B, N))
        self.f_p = np.zeros((B, N, 2))
        self._acc_tx: np.ndarray | None = None

    def make_message(self, tx: TxEvent) -> dict[str, np.ndarray]:
        b = np.arange(self.B)
        m = self.mean[b, tx.sender]
        return {"id": tx.sender, "time": np.full(self.B, tx.time), "x": m[:, 0], "y": m[:, 1]}

    def on_tx(self, tx: TxEvent) -> None:
        super().on_tx(tx)
        self._acc_tx = self.acc_P[np.arange(self.B), tx.sender].copy()

    def update_range(self, ev: RangeEvent, valid: np.ndarray) -> None:
        msg = ev.message
        B = self.B
        c2 = np.stack([msg["x"], msg["y"]], -1)
        r2 = np.asarray(ev.z, float)
        lever = self.cauv_lever(ev)
        p_dr = self.mean[:, 0, :2] - lever  # dead-reckoned CAUV position at reception
        pair = valid & self.have1
        delta = p_dr - self.p1
        c1m = self.c1 + delta
        p, met, fixed = intersect_circles(c1m, self.r1, c2, r2, p_dr)
        do = pair & fixed
        self.fixes += do
        self.no_meet += do & ~met
        self.updates += do
        if do.any():
            P_delta = self.acc_P[:, 0, :2, :2]
            Pfix = fix_covariance(p, c1m, self.r1, c2, r2, P_delta, ev.r_var,
                                  self.cov[:, 0, :2, :2])
            new_mean = self.mean[:, 0].copy()
            new_mean[:, :2] = p + lever
            new_cov = self.cov[:, 0].copy()
            new_cov[:, :2, :2] = Pfix
            new_cov[:, :2, 2] = 0.0
            new_cov[:, 2, :2] = 0.0
            self.mean[:, 0] = np.where(do[:, None], new_mean, self.mean[:, 0])
            self.cov[:, 0] = np.where(do[:, None, None], new_cov, self.cov[:, 0])
        # the current range becomes range 1 of the next pair
        p_now = self.mean[:, 0, :2] - lever
        self.c1 = np.where(valid[:, None], c2, self.c1)
        self.r1 = np.where(valid, r2, self.r1)
        self.p1 = np.where(valid[:, None], p_now, self.p1)
        self.have1 |= valid
        reset = np.zeros((B, 3, 3))
        reset[:, 2, 2] = self.cov[:, 0, 2, 2]
        self.acc_P[:, 0] = np.where(valid[:, None, None], reset, self.acc_P[:, 0])
        if self.modify_fauv:
            self._modify_fauv(ev, valid, c2, r2, p_now)

    def _modify_fauv(self, ev: RangeEvent, valid: np.ndarray, c2: np.ndarray, r2: np.ndarray,
                     cauv_at_rx: np.ndarray) -> None:
        """CONA, modified: the ranged FAUV intersects its own two successive circles."""
        B = self.B
        b = np.arange(B)
        s = ev.sender
        own = self._tx["mean"]  # FAUV's own pose at transmission (c2 is its x, y)
        own_cov = self._tx["cov"]
        have = self.f_have[b, s]
        pair = valid & have
        delta = c2 - self.f_p[b, s]  # its dead-reckoned displacement between transmissions
        c1m = self.f_c[b, s] + delta
        p, met, fixed = intersect_circles(c1m, self.f_r[b, s], cauv_at_rx, r2, c2)
        do = pair & fixed
        self.no_meet += do & ~met
        mean_tx = own.copy()
        cov_tx = own_cov.copy()
        if do.any():
            Pfix = fix_covariance(p, c1m, self.f_r[b, s], cauv_at_rx, r2,
                                  self._acc_tx[:, :2, :2], ev.r_var, own_cov[:, :2, :2])
            mean_tx[:, :2] = p
            cov_tx[:, :2, :2] = Pfix
            cov_tx[:, :2, 2] = 0.0
            cov_tx[:, 2, :2] = 0.0
            rep = self.reply_to_sender(ev, mean_tx, cov_tx, do)
            p_tx = np.where(rep["ok"][:, None], rep["mean_tx"][:, :2], c2)
        else:
            p_tx = c2
        # this range becomes the FAUV's previous one
        self.f_c[b[valid], s[valid]] = cauv_at_rx[valid]
        self.f_r[b[valid], s[valid]] = r2[valid]
        self.f_p[b[valid], s[valid]] = p_tx[valid]
        self.f_have[b[valid], s[valid]] = True
        # its displacement-noise accumulator restarts at the transmit instant (CONA does
        # not change headings, so the window from its transmitted pose is the same
        # with or without the correction)
        # (the sender's window from its transmitted pose, as reply_to_sender carries it)
        reset = np.zeros((B, 3, 3))
        reset[:, 2, 2] = own_cov[:, 2, 2]
        _, _, _, (reset,) = self.odo.window(own, ev.tx_index, self.k, self.q, covs=(reset,),
                                            vehicle=s)
        self.acc_P[b[valid], s[valid]] = reset[valid]

    def on_gps(self, ev: GpsEvent) -> None:
        super().on_gps(ev)
        self.have1 &= ~ev.mask[:, 0]
        self.f_have &= ~ev.mask


class CONAModified(CONA):
    """CONA that also corrects the ranged FAUV's position (the paper's 22.3 m variant)."""

    name = "cona_modified"
    downlink = CONA_REPLY
    modify_fauv = True


ESTIMATORS = {"cona": CONA, "cona_modified": CONAModified}
