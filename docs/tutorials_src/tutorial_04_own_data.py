"""
Use the estimators on your own recorded data
============================================

The estimators never see a simulator: they see blocks of measured controls
(:class:`~estimators.models.OdometryBlock`) and time-ordered events (a FAUV transmits, the
CAUV receives a range, a surfaced vehicle gets a GPS fix), driven by
:func:`estimators.drive_block`. Anything that can be cut into those (a log of your own
vehicles, another dataset) runs through every estimator. Here a two-vehicle log is made
up with numpy (in practice: read your files), then replayed through dead reckoning and
Alg2 and scored against the logged ground truth. The MRCLAM replay
(:doc:`/estimators/mrclam`) does exactly this for a public dataset.
"""

# %%
# A recording
# -----------
# 0.1 s steps, 300 s, two vehicles. ``u`` holds what the dead-reckoning sensors reported
# (body-frame velocity and turn rate, noisy), ``ranges`` one range from vehicle 1 to
# vehicle 0 every 5 s, ``truth`` the ground truth for scoring only.
import numpy as np

from estimators import drive_block, make_estimator
from estimators.events import RangeEvent, TxEvent
from estimators.models import OdometryBlock

rng = np.random.default_rng(0)
dt, K, N = 0.1, 3000, 2
q = (0.02, 0.02, 1e-4)                         # control noise variances per step
u_true = np.zeros((K, N, 3))
u_true[:, 0] = (1.0, 0.0, 0.0)                 # vehicle 0 goes straight at 1 m/s
u_true[:, 1] = (0.5, 0.0, 0.02)                # vehicle 1 circles
truth = np.zeros((K + 1, N, 3))
truth[0, 1] = (20.0, 0.0, np.pi / 2)
for k in range(K):
    x, y, th = truth[k].T
    vx, vy, w = u_true[k].T
    truth[k + 1] = np.stack([x + dt * (np.cos(th) * vx - np.sin(th) * vy),
                             y + dt * (np.sin(th) * vx + np.cos(th) * vy), th + dt * w], -1)
u = u_true + rng.normal(0.0, np.sqrt(q), u_true.shape)
range_steps = np.arange(50, K + 1, 50)
ranges = np.hypot(*(truth[range_steps, 0, :2] - truth[range_steps, 1, :2]).T)
ranges += rng.normal(0.0, np.sqrt(0.5), ranges.shape)

# %%
# Blocks and events
# -----------------
# One block per 5 s, ending with the exchange: vehicle 1 transmits (its estimator builds
# the message from what it knows) and vehicle 0 processes the range at the same sub-step
# (no propagation delay in this log: ``tx_lag = rx_lag = 0``).
T = 50


def blocks():
    for k0 in range(0, K, T):
        odo = OdometryBlock(u[None, k0:k0 + T], dt, q)
        t = (k0 + T) * dt
        one = np.ones(1, bool)
        events = [TxEvent(index=T, time=t, sender=np.array([1]), active=one),
                  RangeEvent(index=T, time=t, receiver=0, sender=np.array([1]), valid=one,
                             z=ranges[k0 // T : k0 // T + 1], r_var=0.5, rx_lag=np.zeros(1),
                             tx_lag=0.0, tx_index=T)]
        yield odo, events


# %%
# Replay through two estimators
# -----------------------------
# Both start from the true initial poses with a small covariance (a surface fix).
mean0 = truth[0][None].copy()
cov0 = np.broadcast_to(np.diag([0.1, 0.1, 1e-4]), (1, N, 3, 3)).copy()
for name in ("prediction", "alg2"):
    est = make_estimator(name, n_vehicles=N, dt=dt, q=q, range_var=0.5)
    est.reset(mean0, cov0)
    track = np.concatenate([drive_block(est, odo, ev)[0] for odo, ev in blocks()])
    err = np.hypot(*(track[:, 0, :2] - truth[1:, 0, :2]).T)
    mean, cov = est.beliefs()
    print(f"{name:10s} vehicle 0: mean error {err.mean():.2f} m, final {err[-1]:.2f} m, "
          f"final std {np.sqrt(cov[0, 0, 0, 0] + cov[0, 0, 1, 1]):.2f} m")
