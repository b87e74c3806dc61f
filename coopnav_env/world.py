"""The batched world: B independent runs x N vehicles, one acoustic slot at a time.

:class:`World` owns the truth. Each call to :meth:`World.step_slot` simulates
one TDMA slot (``observation_time`` seconds, ``slot_steps`` time steps) for
every run at once and returns a :class:`Block`: the true poses (for metrics
only), the dead-reckoning measurements, and the time-ordered events the
estimators may see (transmission, range arrival, GPS fixes).

Timeline of one slot ``[t0, t0 + T dt]`` (sub-steps 0 .. T)::

    0 ................. T-G ......... T-G+tau/dt ..... T
    slot start          FAUV sends    CAUV receives    CAUV processes
    (surface commands,  (TxEvent)     (one-way travel  (RangeEvent)
     range target)                     time tau)
    GPS fixes of surfaced vehicles at every multiple of gps.period in (0, T].

G = guard_time / dt. A reply later than the guard time is lost ("late"). Only
complete slots host an exchange; a trailing partial slot is dead reckoning only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit

from coopnav_kernels import batch_kernel, get_threads
from estimators.events import GpsEvent, RangeEvent, TxEvent
from estimators.models import first_outside, integrate

from .block import Block, RangeStats, measured_controls
from .config import ScenarioConfig
from .memory import available_memory, check_memory, check_scenario_memory, run_bytes
from .missions import Mission, make_mission
from .rng import DrawBuffer, RunStreams, as_seed_sequences
from .schedules import EventSchedule, event_hold, round_robin

__all__ = ["World", "Block", "RangeStats", "measured_controls", "available_memory",
           "run_bytes", "check_memory", "check_scenario_memory"]


@batch_kernel("b-b", work="4 * out.size")
@njit(cache=True, nogil=True)
def _compose_kernel(pose0, raw, out):
    B, T1, N, _ = out.shape
    for b in range(B):
        for n in range(N):
            c, s = math.cos(pose0[b, n, 2]), math.sin(pose0[b, n, 2])
            for t in range(T1):
                px, py = raw[0, t, n, 0], raw[0, t, n, 1]
                out[b, t, n, 0] = pose0[b, n, 0] + c * px - s * py
                out[b, t, n, 1] = pose0[b, n, 1] + s * px + c * py
                out[b, t, n, 2] = pose0[b, n, 2] + raw[0, t, n, 2]


def _compose_chain(pose0: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """Poses (B, T+1, N, 3) of runs starting at ``pose0`` (B, N, 3) that follow the
    chain ``raw`` (1, T+1, N, 3) integrated from the origin with heading 0.

    For the Euler unicycle the trajectory from (p0, th0) is p0 + R(th0) P_k,
    th0 + Theta_k: open-loop controls shared by every run are integrated once.
    """
    raw = np.ascontiguousarray(raw, dtype=np.float64)
    pose0 = np.ascontiguousarray(pose0, dtype=np.float64)
    B = pose0.shape[0]
    out = np.empty((B,) + raw.shape[1:])
    _compose_kernel(pose0, raw, out)
    return out


@batch_kernel("bb-----bbbb-bb", work="8 * surfaced.size")
@njit(cache=True, nogil=True)
def _surface_kernel(progress, surface, up, down, inst_up, inst_down, dt, prog_end, surfaced,
                    away, away_steps, acq, streak, fixable):
    """Depth progress (0 = at depth, 1 = at the surface) at sub-steps 0 .. T of each vehicle:
    p_t = p_0 + rate t dt clipped to [0, 1], rate = 1 / ascent_time up, -1 / descent_time
    down (a zero time: the move happens at the slot start).

    ``streak`` (B, N), in and out: sub-steps since the vehicle arrived at the surface (0 at
    the arrival, -1 when not at the surface), at sub-step 0 (updated to sub-step T, the
    next slot's 0); ``fixable[b, t, n]``: at the surface for at least ``acq`` sub-steps
    (GPS acquired; with ``acq`` = 0, at the surface)."""
    B, T1, N = surfaced.shape
    for b in range(B):
        for n in range(N):
            away_steps[b, n] = 0
            up_cmd = surface[b, n]
            if not up_cmd and (progress[b, n] <= 0.0 or inst_down):
                # at depth and staying there (most vehicles, most slots): nothing moves
                streak[b, n] = -1
                prog_end[b, n] = 0.0
                for t in range(T1):
                    surfaced[b, t, n] = False
                    fixable[b, t, n] = False
                    if t > 0:
                        away[b, t - 1, n] = False
                continue
            for t in range(T1):
                p = progress[b, n]
                if t > 0:
                    p = p + (up if up_cmd else -down) * (t * dt)
                if up_cmd and inst_up:
                    p = 1.0
                if not up_cmd and inst_down:
                    p = 0.0
                p = min(max(p, 0.0), 1.0)
                if p != p:
                    p = 0.0
                at_top = p >= 1.0 - 1e-9
                surfaced[b, t, n] = at_top
                if t > 0:
                    away[b, t - 1, n] = p > 0.0
                    if p > 0.0:
                        away_steps[b, n] += 1
                    if not at_top:
                        streak[b, n] = -1
                    elif streak[b, n] >= 0:
                        streak[b, n] += 1
                    else:
                        streak[b, n] = 0  # arrived at this sub-step
                elif not at_top:
                    streak[b, n] = -1
                elif streak[b, n] < 0:
                    streak[b, n] = 0  # an instant ascent at the slot start
                # (sub-step 0 is the previous slot's T: counted there already)
                fixable[b, t, n] = at_top and streak[b, n] >= acq
                if t == T1 - 1:
                    prog_end[b, n] = p


@njit(cache=True)
def _travel_time(truth, b, s, tx, T, dt, c):
    r"""One-way travel time tau and signal path length of run b (FAUV s sends at sub-step tx).

    Solves :math:`|p_C(t_{tx} + \tau) - p_F(t_{tx})| = c\,\tau` (the CAUV moves while
    the signal travels) by Newton's method on the piecewise-linear CAUV path; the
    start :math:`\tau = d/c` is already within v/c of the root, so a few steps
    reach machine precision. No arrival by the slot end: tau > (T - tx) dt.
    """
    tmax = (T - tx) * dt
    fx, fy = truth[b, tx, s, 0], truth[b, tx, s, 1]
    dist = math.hypot(truth[b, tx, 0, 0] - fx, truth[b, tx, 0, 1] - fy)
    if math.isinf(c):
        return 0.0, dist
    not_yet = math.hypot(truth[b, T, 0, 0] - fx, truth[b, T, 0, 1] - fy) > c * tmax
    tau = min(dist / c, tmax)
    for _ in range(4):
        f = tx + tau / dt
        i0 = min(int(f), T - 1)
        w = f - i0
        # the CAUV's velocity over step i0 of its piecewise-linear path
        vx = (truth[b, i0 + 1, 0, 0] - truth[b, i0, 0, 0]) / dt
        vy = (truth[b, i0 + 1, 0, 1] - truth[b, i0, 0, 1]) / dt
        dx = truth[b, i0, 0, 0] + w * dt * vx - fx
        dy = truth[b, i0, 0, 1] + w * dt * vy - fy
        dist = math.hypot(dx, dy)
        g = dist - c * tau
        gp = (dx * vx + dy * vy) / max(dist, 1e-12) - c
        # Newton where well conditioned, else a fixed-point step (a vehicle about
        # as fast as sound only happens in artificial tests)
        if gp < -1e-3 * c:
            tau = tau - g / min(gp, -1e-3 * c)
        else:
            tau = dist / c
        tau = min(max(tau, 0.0), tmax)
    if not_yet:
        return max(dist / c, tmax + 1e-9), dist
    f = tx + tau / dt
    i0 = min(int(f), T - 1)
    vx = (truth[b, i0 + 1, 0, 0] - truth[b, i0, 0, 0]) / dt
    vy = (truth[b, i0 + 1, 0, 1] - truth[b, i0, 0, 1]) / dt
    dx = truth[b, i0, 0, 0] + (f - i0) * dt * vx - fx
    dy = truth[b, i0, 0, 1] + (f - i0) * dt * vy - fy
    return tau, math.hypot(dx, dy)


@njit(cache=True)
def _acoustic_kernel(truth, target, complete, tx, T, dt, params, r_noise, chan, ints, flags,
                     reals):
    """This slot's exchange in every run: travel time, fate flags, measured range.

    ``params`` = (sound speed, max range, packet loss, outlier prob, outlier max,
    range std, guard time, logistic delivery (0 or 1), range50, range width). Loss:
    ``chan < packet_loss`` without the logistic model, else ``chan >= P(d)`` with
    P(d) = (1 - packet_loss) / (1 + exp((d - range50) / range_width)) at the true distance d
    (:meth:`~coopnav_env.config.AcousticConfig.delivery_probability`).
    Outputs: ``ints`` = (sender, target or 0 if not attempted),
    ``flags`` = (attempted, delivered, lost, out of range, late, outlier),
    ``reals`` = (true range, travel time, measured range or 0, reception lag).
    """
    c, max_range, packet_loss, outlier_prob, outlier_max, range_std, guard = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6])
    logistic, range50, width = params[7] != 0.0, params[8], params[9]
    for b in range(truth.shape[0]):
        s = target[b] if target[b] > 0 else 1
        tau, dist = _travel_time(truth, b, s, tx, T, dt, c)
        att = target[b] > 0 and complete
        late = att and tau > (T - tx) * dt + 1e-12
        out_of_range = att and dist > max_range
        if logistic:
            p_dlv = (1.0 - packet_loss) / (1.0 + math.exp(min((dist - range50) / width, 700.0)))
            lost = att and chan[b, 0] >= p_dlv
        else:
            lost = att and chan[b, 0] < packet_loss
        dlv = att and not late and not out_of_range and not lost
        outlier = att and chan[b, 1] < outlier_prob and outlier_max > 0 and dlv
        z = dist + range_std * r_noise[b]
        z = z + (chan[b, 2] * outlier_max if outlier else 0.0)
        ints[0, b] = s
        ints[1, b] = target[b] if att else 0
        flags[0, b] = att
        flags[1, b] = dlv
        flags[2, b] = lost
        flags[3, b] = out_of_range
        flags[4, b] = late
        flags[5, b] = outlier
        reals[0, b] = dist
        reals[1, b] = tau
        reals[2, b] = z if dlv else 0.0
        reals[3, b] = max(guard - tau, 0.0)


@njit(cache=True)
def _gps_kernel(truth, surfaced, noise, first, period, rstd, z, mask, any_fix):
    """Fixes at sub-steps first, first + period, ..: z = truth + noise * std where
    ``surfaced`` (here: at the surface with the receiver acquired)."""
    F, B, N, _ = z.shape
    for f in range(F):
        any_fix[f] = False
    for b in range(B):
        for f in range(F):
            i = first + f * period
            for n in range(N):
                m = surfaced[b, i, n]
                mask[f, b, n] = m
                any_fix[f] = any_fix[f] or m
                for q in range(3):
                    z[f, b, n, q] = truth[b, i, n, q] + noise[b, f, n, q] * rstd[q]


#: open-loop chains of config-built missions, shared by every World of a scenario
#: (at most 8, each at most 32 MB: long missions with many vehicles are not kept)
_CHAINS: dict = {}
_CHAIN_CACHE_BYTES = 32 * 2**20


def _open_loop_chain(mission: Mission, n_steps: int, dt: float,
                     key) -> tuple[np.ndarray, np.ndarray]:
    """Controls (n_steps, N, 3) and their chain from the origin (1, n_steps+1, N, 3),
    cached under ``key`` (None: not cached)."""
    hit = _CHAINS.get(key) if key is not None else None
    if hit is None:
        u = np.ascontiguousarray(mission.controls(np.arange(n_steps) * dt), dtype=float)
        raw = integrate(np.zeros((1, mission.N, 3)), u[None], dt)
        u.setflags(write=False)
        raw.setflags(write=False)
        hit = (u, raw)
        if key is not None and u.nbytes + raw.nbytes <= _CHAIN_CACHE_BYTES:
            if len(_CHAINS) >= 8:
                _CHAINS.pop(next(iter(_CHAINS)))
            _CHAINS[key] = hit
    return hit


class World:
    """B independent runs of one scenario.

    Parameters
    ----------
    config : ScenarioConfig
    seeds : int or sequence
        One seed (with ``batch``) or one seed / SeedSequence per run. Run ``b``
        of ``World(cfg, seeds=s, batch=B)`` is identical to run 0 of
        ``World(cfg, seeds=[run_seeds(s, B)[b]])``.
    batch : int, optional
        Number of runs when ``seeds`` is one int.
    mission : Mission, optional
        Overrides ``config.mission`` (e.g. a :class:`~coopnav_env.missions.CallableMission`).

    Attributes
    ----------
    belief0 : (mean (B, N, 3), cov (B, N, 3, 3))
        The estimators' initial belief drawn by the last :meth:`reset` (the
        constructor resets once): drivers that just built the World use it
        instead of resetting a second time.
    """

    def __init__(self, config: ScenarioConfig, seeds: int | Sequence = 0,
                 batch: int | None = None, mission: Mission | None = None) -> None:
        if not isinstance(config, ScenarioConfig):
            raise ValueError(f"config must be a ScenarioConfig, got {type(config).__name__}")
        self.cfg = config
        # derived step counts (properties of the config), read every slot
        self._n_steps = config.n_steps
        self._slot_steps = config.slot_steps
        self._guard_steps = config.guard_steps
        one_seed = isinstance(seeds, (int, np.integer))
        runs = (1 if batch is None else batch) if one_seed else \
            len(seeds) if hasattr(seeds, "__len__") else None
        self.N = config.n_auvs
        self.mission = mission if mission is not None else make_mission(config.mission, self.N)
        if isinstance(runs, (int, np.integer)) and runs > 0:  # before any allocation
            check_scenario_memory(config, int(runs), "batch" if one_seed else "len(seeds)",
                                  mission=self.mission)
        self.seeds = as_seed_sequences(seeds, batch)
        self.B = len(self.seeds)
        # the open-loop chain of a mission built from the config depends on the config only
        self._chain_key = (config.mission, self.N, config.n_steps, config.dt) \
            if mission is None else None
        if self.mission.N != self.N:
            raise ValueError(f"mission is for {self.mission.N} vehicles, config.n_auvs={self.N}")
        self.reset()

    # ------------------------------------------------------------------
    def reset(self) -> tuple[np.ndarray, np.ndarray]:
        """Draw the initial truth; return the estimators' initial belief (mean, cov).

        The belief is the true pose seen through a surface fix of the
        configured accuracy (``initial.belief_*_std``), never the truth itself
        unless those are zero.
        """
        cfg, B, N = self.cfg, self.B, self.N
        get_threads()  # a bad COOPNAV_THREADS is an error here, not silently ignored
        self.streams = RunStreams(self.seeds)
        ini = cfg.initial
        u = self.streams.uniform("init", (N, 3))
        pose = np.broadcast_to(self.mission.nominal_start(), (B, N, 3)).copy()
        pose[..., :2] += (2 * u[..., :2] - 1) * ini.area
        if ini.random_heading:
            pose[..., 2] = (2 * u[..., 2] - 1) * np.pi
        self.pose = pose
        self.k = 0
        self.slot = 0
        self._mission_state: dict = {}
        od = cfg.odometry
        (bias_mean, bias_std), (cur_mean, cur_std) = self.priors()
        bias = np.tile(bias_mean, (B, 1))
        if np.any(bias_std > 0):
            bias += bias_std * self.streams.normal("bias", (N,))
        self._odo_sq = np.sqrt(cfg.q_per_vehicle)
        self.bias = bias
        #: (B, N) speed scale errors: measured velocity = (1 + scale) true velocity
        scale = self._speed_scale_mean(B)
        scale_std = np.array([o.speed_scale_std for o in cfg.odometry_per_vehicle], float)
        if np.any(scale_std > 0):  # drawn after the gyro biases: they are unchanged
            scale += scale_std * self.streams.normal("bias", (N,))
        self.speed_scale = scale
        #: the Q of each block's odometry: the scenario's tuple, or (N, 3) per vehicle
        self._block_q = cfg.q_per_vehicle if cfg.vehicle_odometry else od.q
        #: (B, 2) ocean current of each run (m/s, east/north), None without one: the
        #: truth drifts with it, the odometry does not measure it
        self.current: np.ndarray | None = None
        if cfg.has_current:
            cur = np.tile(cur_mean, (B, 1))
            if cur_std > 0:
                cur += cur_std * self.streams.normal("current", (2,))
            self.current = cur
        for name, (attr, shape, kind, chunk, dtype) in self._bank_specs().items():
            setattr(self, attr, self.streams.bank(name, shape, kind, chunk, dtype))
        g = cfg.gps
        if g.schedule == "random_every":  # Fig. 8: the pick of an event is held for its window
            hold = event_hold(cfg.observation_time, g.ascent_time, g.acquisition_time)
            self._events = EventSchedule(N - 1, round(g.interval / cfg.observation_time), hold,
                                         "random")
        #: (B,) the noise group of each run and (G,) the first run of each group, when the
        #: runs of a group share their truth and odometry (restart_from(noise=...))
        self._groups = self._lead = None
        self._progress = np.zeros((B, N))  # 0 = at depth, 1 = at the surface
        # sub-steps since arriving at the surface, -1 at depth (GPS acquisition clock)
        self._acq_steps = int(math.ceil(cfg.gps.acquisition_time / cfg.dt - 1e-9))
        self._streak = np.full((B, N), -1, np.int64)
        if cfg.gps.schedule == "always":
            # vehicles that start at the surface start with the receiver acquired
            self._progress[:, list(cfg.gps.vehicles)] = 1.0
            self._streak[:, list(cfg.gps.vehicles)] = self._acq_steps
        noise = self.streams.normal("init", (N, 3))
        std = np.array([ini.belief_pos_std, ini.belief_pos_std, ini.belief_heading_std])
        mean0 = pose + noise * std
        cov0 = np.broadcast_to(np.diag(std**2), (B, N, 3, 3)).copy()
        self.total_bytes = np.zeros(B, np.int64)
        if not self.mission.closed_loop:
            # open loop: controls and their chain from the origin (once per scenario);
            # the truth of run b at step k is then pose0_b composed with raw[k]
            self._u_open, self._raw = _open_loop_chain(self.mission, cfg.n_steps, cfg.dt,
                                                       self._chain_key)
            self._pose0 = pose.copy()
        period = max(1, int(round(cfg.gps.period / cfg.dt)))
        self._gps_period = period
        self._gps_std = np.array([g.pos_std, g.pos_std, g.heading_std])
        self._gps_R = np.diag(self._gps_std**2)
        ac = cfg.acoustic
        self._ac_params = np.array([ac.sound_speed, ac.max_range, ac.packet_loss,
                                    ac.outlier_prob, ac.outlier_max, math.sqrt(ac.range_var),
                                    cfg.guard_steps * cfg.dt,
                                    1.0 if ac.delivery == "logistic" else 0.0, ac.range50,
                                    ac.range_width], float)
        #: the initial belief drawn by the last reset (what reset() returned)
        self.belief0 = (mean0, cov0)
        return mean0.copy(), cov0.copy()

    def priors(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, float]]:
        """The scenario's priors of the per-run constants: ((mean (N,), std (N,)) of the
        gyro biases, (mean (2,), std) of the ocean current, zeros without one). Public
        configuration: what an imagined future draws its constants from."""
        cfg = self.cfg
        vo = cfg.odometry_per_vehicle  # a heterogeneous team: each vehicle's own gyro bias
        bias = (np.array([o.gyro_bias for o in vo], float),
                np.array([o.gyro_bias_std for o in vo], float))
        cur = (np.array(cfg.current, float), float(cfg.current_std)) if cfg.has_current \
            else (np.zeros(2), 0.0)
        return bias, cur

    def _bank_specs(self) -> dict[str, tuple[str, tuple[int, ...], str, int, Any]]:
        """stream -> (attribute, draw shape, kind, chunk, dtype) of the buffered draws."""
        N, T = self.N, self.cfg.slot_steps
        # float32 odometry draws: 1.6x cheaper, and single precision is plenty for noise
        return {"odometry": ("_odo_bank", (N, 3), "normal", T * 8, np.float32),
                "range": ("_range_bank", (), "normal", 64, np.float64),
                "channel": ("_chan_bank", (3,), "uniform", 64, np.float64),
                "gps": ("_gps_bank", (N, 3), "normal", 64, np.float64),
                "schedule": ("_sched_bank", (), "uniform", 64, np.float64)}

    def noise_demand(self, k: int, slots: int) -> dict[str, tuple[int, tuple[int, ...], str,
                                                                   Any]]:
        """The draws ``slots`` slots from sub-step ``k`` take from each stream an imagined
        future needs (external schedules): stream -> (count, shape, kind, dtype). Pre-drawn
        in these amounts (:class:`~coopnav_env.rng.DrawBuffer`), they replace the streams
        in :meth:`restart_from`."""
        odo = slot = fixes = 0
        period = self._gps_period
        for _ in range(slots):
            if k >= self._n_steps:
                break
            T = min(self._slot_steps, self._n_steps - k)
            odo += T
            slot += 1
            fixes += len(range(period - (k % period), T + 1, period))
            k += T
        count = {"odometry": odo, "range": slot, "channel": slot, "gps": fixes}
        return {name: (count[name], shape, kind, dtype)
                for name, (_, shape, kind, _, dtype) in self._bank_specs().items()
                if name in count}

    @property
    def t(self) -> float:
        return self.k * self.cfg.dt

    @property
    def done(self) -> bool:
        return self.k >= self._n_steps

    # ------------------------------------------------------------------ schedules
    def scheduled_target(self) -> np.ndarray:
        """This slot's range target under ``acoustic.schedule`` (B,)
        (:func:`~coopnav_env.schedules.round_robin`, every FAUV allowed)."""
        if self.cfg.acoustic.schedule == "external":
            raise ValueError("acoustic.schedule is 'external': pass target= to step_slot")
        return round_robin(np.full(self.B, self.slot), self.N - 1)

    def scheduled_surface(self) -> np.ndarray:
        """This slot's surfacing commands under ``gps.schedule`` (B, N) bool (``random_every``:
        :class:`~coopnav_env.schedules.EventSchedule`, picks from the run's own stream)."""
        g, n = self.cfg.gps, self.N - 1
        cmd = np.zeros((self.B, self.N), bool)
        u = self._sched_bank.take(1)[:, 0]  # drawn every slot: keeps the stream aligned
        if g.schedule == "always":
            cmd[:, list(g.vehicles)] = True
        elif g.schedule == "random_every":
            cmd[:, 1:] = self._events.commands(np.full(self.B, self.slot), lambda B: 1 + np.minimum(
                (u * n).astype(int), n - 1))
        elif g.schedule == "external":
            raise ValueError("gps.schedule is 'external': pass surface= to step_slot")
        return cmd

    # ------------------------------------------------------------------ one slot
    def step_slot(self, target: np.ndarray | None = None,
                  surface: np.ndarray | None = None, trusted: bool = False) -> Block:
        """Simulate one slot for every run.

        Parameters
        ----------
        target : (B,) int, optional
            FAUV to range with in this slot (1 .. N-1), or 0 for silence.
            Default: ``acoustic.schedule``.
        surface : (B, N) bool, optional
            True to be at (or go to) the surface during this slot. Default:
            ``gps.schedule``.
        trusted : bool
            ``target`` and ``surface`` are already a validated contiguous int64 (B,) and
            a bool (B, N) array (the environments' core checks the actions first): they
            are not checked again.
        """
        cfg, B, N = self.cfg, self.B, self.N
        if self.done:
            raise RuntimeError("the mission is over: call reset()")
        dt = cfg.dt
        T = min(self._slot_steps, self._n_steps - self.k)
        complete = T == self._slot_steps
        sched_surface = self.scheduled_surface() if cfg.gps.schedule != "external" else None
        if not (trusted and target is not None and surface is not None):
            target = self._check_target(target)
            surface = self._check_surface(surface if surface is not None else sched_surface)

        # ---- truth and odometry
        k0 = self.k
        if self.mission.closed_loop:
            t_grid = (k0 + np.arange(T)) * dt
            u_true = np.empty((B, T, N, 3))
            truth = np.empty((B, T + 1, N, 3))
            truth[:, 0] = self.pose
            cur = self.current
            for i in range(T):
                u_true[:, i] = self.mission.control(t_grid[i], truth[:, i], self._mission_state)
                truth[:, i + 1] = integrate(truth[:, i], u_true[:, i:i + 1], dt)[:, 1]
                if cur is not None:
                    truth[:, i + 1, :, :2] += cur[:, None, :] * dt
            u_src = u_true
        else:
            u_src = self._u_open[None, k0:k0 + T]  # (1, T, N, 3): shared by every run
            # runs of one noise group (imagined futures) share truth and odometry: once each
            lead = slice(None) if self._groups is None else self._lead
            truth = _compose_chain(self._pose0[lead], self._raw[:, k0:k0 + T + 1])
            if self.current is not None:
                # the drift since the mission start: current * t (the water moves the team)
                t_abs = (k0 + np.arange(T + 1)) * dt
                truth[..., :2] += self.current[lead][:, None, None, :] * \
                    t_abs[None, :, None, None]
        if self._groups is not None and not self.mission.closed_loop:
            u_meas, raw = measured_controls(u_src, self._odo_bank.take(T, expand=False),
                                            self._odo_sq, self.bias[self._lead], dt,
                                            self.speed_scale[self._lead])
            truth, u_meas, raw = (self._per_run(i, a) for i, a in enumerate([truth, u_meas, raw]))
        else:
            u_meas, raw = measured_controls(u_src, self._odo_bank.take(T), self._odo_sq,
                                            self.bias, dt, self.speed_scale)
        events: list = []

        # ---- surfacing and GPS: fixes of surfaced vehicles every gps.period
        progress, surfaced, away, away_steps, fixable = self._surface_profile(surface, T)
        period = self._gps_period
        first = period - (k0 % period)
        F = len(range(first, T + 1, period))
        if F:
            z = np.empty((F, B, N, 3))
            mask = np.empty((F, B, N), bool)
            any_fix = np.empty(F, bool)
            _gps_kernel(truth, fixable, self._gps_bank.take(F), first, period, self._gps_std,
                        z, mask, any_fix)
            for f, fix in enumerate(any_fix.tolist()):
                if not fix:
                    continue
                i = first + f * period
                events.append(GpsEvent(index=i, time=(k0 + i) * dt, mask=mask[f], z=z[f],
                                       R=self._gps_R))

        # ---- acoustic exchange
        ac = cfg.acoustic
        r_noise = self._range_bank.take(1)[:, 0]
        chan = self._chan_bank.take(1)[:, 0]  # loss, outlier flag, outlier size
        G = self._guard_steps
        tx = T - G
        ints = np.empty((2, B), np.int64)
        flags = np.empty((6, B), bool)
        reals = np.empty((4, B))
        _acoustic_kernel(truth, target, complete, min(max(tx, 0), T), T, dt, self._ac_params,
                         r_noise, chan, ints, flags, reals)
        sender, target_used = ints
        attempted, delivered, lost, out_of_range, late, outlier = flags
        dist, tau, z_r, rx_lag = reals
        stats = RangeStats(attempted=attempted, delivered=delivered, lost=lost,
                           out_of_range=out_of_range, late=late, outlier=outlier,
                           true_range=dist, travel_time=tau)
        if complete:
            # the transmission (sub-step T - G) comes before any fix at or after it
            tx_ev = TxEvent(index=tx, time=(k0 + tx) * dt, sender=sender, active=attempted)
            at = len(events)
            while at > 0 and events[at - 1].index >= tx:
                at -= 1
            events.insert(at, tx_ev)
            events.append(RangeEvent(index=T, time=(k0 + T) * dt, receiver=0, sender=sender,
                                     valid=delivered, z=z_r, r_var=ac.range_var,
                                     rx_lag=rx_lag, tx_lag=G * dt, tx_index=tx))

        block = Block(k0=k0, T=T, t0=k0 * dt, dt=dt, truth=truth, u_src=u_src,
                      u_meas=u_meas, q=self._block_q, target=target_used,
                      events=events, ranges=stats, surfaced=surfaced, away=away,
                      away_steps=away_steps, acquired=fixable, _odo_raw=raw)
        self.pose = truth[:, -1].copy()
        self._progress = progress
        self.k += T
        self.slot += 1
        return block

    # ------------------------------------------------------------------ look-ahead
    def depth_state(self) -> dict[str, np.ndarray]:
        """Each vehicle's depth state (what its own depth sensor knows; no position truth):
        ``progress`` (B, N), 0 at depth .. 1 at the surface, and ``streak`` (B, N), the
        sub-steps spent at the surface without interruption (the GPS acquisition clock)."""
        return {"progress": self._progress.copy(), "streak": self._streak.copy()}

    def restart_from(self, k: int, pose: np.ndarray, depth: dict[str, np.ndarray],
                     bias: np.ndarray | None = None, current: np.ndarray | None = None,
                     noise: dict[str, Any] | None = None) -> None:
        """Continue every run from sub-step ``k`` (a slot boundary) at true poses ``pose``
        (B, N, 3) with depth state ``depth`` (:meth:`depth_state`). Look-ahead planners
        imagine futures with it; the episode's World is never touched.

        Without ``noise`` the runs draw on from this World's own streams, and ``bias``
        (B, N) and ``current`` (B, 2), the runs' gyro biases and ocean current, default
        to this World's own draws. With ``noise`` (stream name -> an object whose
        ``take(n)`` gives (B, n, *shape) draws, e.g. :class:`~coopnav_env.rng.DrawBuffer`
        sized by :meth:`noise_demand`, for ``odometry``, ``range``, ``channel`` and
        ``gps``) the World becomes a batch of ``B = len(pose)`` runs of any size that
        draws from those only; ``bias`` and ``current`` then default to the priors'
        means (:meth:`priors`).
        """
        cfg = self.cfg
        pose = np.asarray(pose, float)
        B = pose.shape[0] if noise is not None and pose.ndim == 3 else self.B
        if pose.shape != (B, self.N, 3):
            raise ValueError(f"pose must have shape {(B, self.N, 3)}, got {pose.shape}")
        if not 0 <= k < self._n_steps or k % self._slot_steps:
            raise ValueError(f"k must be a slot boundary in [0, {self._n_steps}), got {k}")
        if noise is not None:
            if cfg.acoustic.schedule != "external" or cfg.gps.schedule != "external":
                raise ValueError("restart_from(noise=...) needs external schedules")
            missing = {"odometry", "range", "channel", "gps"} - set(noise)
            if missing:
                raise ValueError(f"noise needs the streams {', '.join(sorted(missing))}")
            (bias_mean, _), (cur_mean, _) = self.priors()
            self.B = B
            self.streams = None  # every draw comes from ``noise``
            self._odo_bank, self._range_bank = noise["odometry"], noise["range"]
            self._chan_bank, self._gps_bank = noise["channel"], noise["gps"]
            self.bias = np.tile(bias_mean, (B, 1))
            self.speed_scale = self._speed_scale_mean(B)
            self.current = np.tile(cur_mean, (B, 1)) if cfg.has_current else None
            self.total_bytes = np.zeros(B, np.int64)
            self._mission_state = {}
        self.k = int(k)
        self.slot = int(k // self._slot_steps)
        self.pose = pose.copy()
        self._progress = np.asarray(depth["progress"], float).copy()
        self._streak = np.asarray(depth["streak"]).astype(np.int64)
        if bias is not None:
            self.bias = np.asarray(bias, float).copy()
        if current is not None and self.current is not None:
            self.current = np.asarray(current, float).copy()
        self._groups, self._lead = (None, None) if noise is None else \
            self._shared_groups(noise)
        if not self.mission.closed_loop:
            # pose0 o raw[k] = pose: th0 = th - Theta_k, p0 = p - R(th0) P_k
            raw = self._raw[0, k]
            th0 = pose[..., 2] - raw[:, 2]
            c, s = np.cos(th0), np.sin(th0)
            p0 = pose.copy()
            if self.current is not None:  # the truth drifts with the current since t = 0
                p0[..., :2] -= self.current[:, None, :] * (k * cfg.dt)
            p0[..., 0] = p0[..., 0] - (c * raw[:, 0] - s * raw[:, 1])
            p0[..., 1] = p0[..., 1] - (s * raw[:, 0] + c * raw[:, 1])
            p0[..., 2] = th0
            self._pose0 = p0

    def _shared_groups(self, noise: dict[str, Any]
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(rows, lead) when the odometry draws come in groups (a DrawBuffer with ``rows``)
        whose runs start alike (pose, gyro bias, current) on an open-loop mission: their
        truth and measured controls are then equal, computed once per group."""
        odo = noise["odometry"]
        rows = getattr(odo, "rows", None)
        if rows is None or self.mission.closed_loop or not isinstance(odo, DrawBuffer):
            return None, None
        _, lead = np.unique(rows, return_index=True)
        if len(lead) != odo.draws.shape[0] or len(lead) == len(rows):
            return None, None
        same = [a is None or np.array_equal(a, a[lead][rows])
                for a in (self.pose, self.bias, self.speed_scale, self.current)]
        return (rows, lead) if all(same) else (None, None)

    # ------------------------------------------------------------------ helpers
    def _per_run(self, i: int, a: np.ndarray) -> np.ndarray:
        """``a[self._groups]`` in buffer ``i``, kept from slot to slot (a fresh array of this
        size costs ten times the copy; an imagined block is read before the next slot)."""
        shape, bufs = (len(self._groups),) + a.shape[1:], self.__dict__.setdefault("_bufs", {})
        buf = bufs.get(i)
        if buf is None or buf.size < math.prod(shape) or buf.dtype != a.dtype:
            bufs[i] = np.empty(math.prod(shape), a.dtype)
        # mode "wrap" writes to ``out`` directly ("raise" goes through a fresh temporary)
        return np.take(a, self._groups, 0, bufs[i][:math.prod(shape)].reshape(shape), "wrap")

    def _speed_scale_mean(self, B: int) -> np.ndarray:
        """(B, N) the speed scale errors' prior means (the vehicles' odometry models, read
        once: imagined worlds restart from them at every decision)."""
        prior = self.__dict__.get("_scale_prior")
        if prior is None:
            prior = self._scale_prior = np.array(
                [o.speed_scale for o in self.cfg.odometry_per_vehicle], float)
        return np.tile(prior, (B, 1))

    def _check_target(self, target) -> np.ndarray:
        if target is None:
            return self.scheduled_target()
        t = np.asarray(target)
        if t.ndim == 0:
            t = np.full(self.B, t)
        if t.shape != (self.B,) or t.dtype.kind not in "iu":
            raise ValueError(f"target must be an integer array of shape ({self.B},) with values "
                             f"in [0, {self.N - 1}] (0 = silence), got {np.asarray(target)!r}")
        t = np.ascontiguousarray(t, dtype=np.int64)
        bad = first_outside(t, 0, self.N - 1)
        if bad >= 0:
            raise ValueError(f"target values must be in [0, {self.N - 1}] (0 = silence), "
                             f"got {t[bad]}")
        return t

    def _check_surface(self, surface) -> np.ndarray:
        if surface is None:
            raise ValueError("gps.schedule is 'external': pass surface= to step_slot")
        s = np.asarray(surface)
        if s.shape != (self.B, self.N) or s.dtype != bool:
            raise ValueError(f"surface must be a bool array of shape ({self.B}, {self.N}), "
                             f"got {s.dtype} {s.shape}")
        return s

    def _surface_profile(self, surface: np.ndarray, T: int):
        """Depth progress over the slot: surfaced (B, T+1, N), away (B, T, N), its count
        over the slot (B, N) and where a fix is possible (B, T+1, N: at the surface for
        ``gps.acquisition_time``; the clock ``self._streak`` is updated in place).

        Progress moves at 1 / ascent_time towards the surface when commanded up,
        at 1 / descent_time towards depth otherwise (a zero time: at the slot start).
        """
        g, dt = self.cfg.gps, self.cfg.dt
        B, N = surface.shape
        t_up, t_down = g.ascent_time, g.descent_time
        up = math.inf if t_up == 0 else 1.0 / t_up
        down = math.inf if t_down == 0 else 1.0 / t_down
        prog_end = np.empty((B, N))
        surfaced = np.empty((B, T + 1, N), bool)
        away = np.empty((B, T, N), bool)
        away_steps = np.empty((B, N), np.int64)
        fixable = np.empty((B, T + 1, N), bool)
        _surface_kernel(self._progress, np.ascontiguousarray(surface), up, down, t_up == 0,
                        t_down == 0, dt, prog_end, surfaced, away, away_steps, self._acq_steps,
                        self._streak, fixable)
        return prog_end, surfaced, away, away_steps, fixable
