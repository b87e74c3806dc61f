"""The batched engine behind every driver: B copies of the environment in one World."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from estimators import drive_block
from estimators.events import GpsEvent, RangeEvent

from .contacts import NO_EXCHANGES, apply_masks, record_slot
from .env_config import EnvConfig
from .observation import ObservationState
from .render import Trail
from .rng import episode_keys
from .runner import estimator_from_config
from .views import BeliefView, CoreSnapshot, PrivilegedView
from .world import World

__all__ = ["Core"]


def _pos_std(cov: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(cov[..., 0, 0] + cov[..., 1, 1], 0.0))


class Core:
    """B copies of the environment in one :class:`World` and one batched estimator.

    Drivers (the ParallelEnv with B = 1, :class:`~coopnav_env.wrappers.SchedulingEnv`,
    :class:`~coopnav_env.vector_env.CoopNavVectorEnv`) translate actions into
    ``target`` (B,) and ``surface`` (B, n) and read the batched results:
    ``obs`` (B, spec.dim) float32 (flat: cauv block + table, then each FAUV's
    block; :mod:`coopnav_env.observation`), ``reward`` (B,), ``cauv_mask`` (B, n + 1)
    and ``fauv_mask`` (B, n, 2) int8, diagnostics ``err`` (B, N) (truth), ``pos_std``
    (B, N),
    ``delivered`` (B,), ``surface_seconds`` (B, N), ``invalid_cauv`` (B,),
    ``invalid_fauv`` (B, n).

    ``record`` lists the copies whose trajectories are kept for rendering. With
    ``errors=False`` the truth-based error (``err``, and with it an error reward) is not
    computed (NaN): a look-ahead planner that scores its imagined futures by the beliefs
    saves that work; with ``errors="cauv"`` only the CAUV's (the FAUVs' NaN), for one that
    scores them by the CAUV's error.
    """

    def __init__(self, config: EnvConfig, batch: int, record: Sequence[int] = (),
                 errors: bool | str = True) -> None:
        if errors not in (True, False, "cauv"):
            raise ValueError(f"errors must be True, False or 'cauv', got {errors!r}")
        self.config = config
        self.errors = errors
        self.cfg = cfg = config.scenario
        self.B = int(batch)
        self.N = cfg.n_auvs
        self.n = self.N - 1
        self.est = estimator_from_config(config.estimator, cfg)
        # the CAUV learns a FAUV's uncertainty only from a message that can be sent
        self.has_messages = self.est.uplink is not None and not self.est.drop_messages
        self.max_steps = config.max_steps
        self.spec = config.obs_spec
        self.obs_dim = self.spec.dim
        self.cauv_dim = self.spec.agent_slice("cauv").stop
        self._delivery = cfg.acoustic.delivery_probability
        self.record = tuple(int(r) for r in record)
        self.world: World | None = None
        self.steps = 0

    # ------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Mission time (s) at the current slot boundary."""
        return self.steps * self.cfg.observation_time

    @property
    def truncated(self) -> bool:
        return self.steps >= self.max_steps

    def reset(self, seeds: Sequence[np.random.SeedSequence]) -> None:
        """Start a new episode in every copy; copy b draws from ``seeds[b]`` only."""
        if len(seeds) != self.B:
            raise ValueError(f"need {self.B} seeds, got {len(seeds)}")
        B, N, n = self.B, self.N, self.n
        self.world = World(self.cfg, seeds=list(seeds))
        #: (B, 2) uint64 each copy's opaque episode key (:func:`coopnav_env.rng.episode_keys`)
        self.episode_keys = episode_keys(self.world.seeds)
        mean0, cov0 = self.world.belief0  # drawn by World(): no second reset
        self.est.reset(mean0, cov0)
        self.steps = 0
        self.t_fix = np.zeros((B, N))
        self.t_range = np.zeros((B, N))
        mean, cov = self.est.beliefs()
        self.pos_std = _pos_std(cov)
        self.table_std = self.pos_std[:, 1:].copy()
        self.last_range = np.zeros((B, n))
        self.report_pos = mean[:, 1:, :2].copy()
        sx = np.sqrt(np.maximum(cov[:, 1:, 0, 0], 0.0))
        sy = np.sqrt(np.maximum(cov[:, 1:, 1, 1], 0.0))
        rho = np.where(sx * sy > 0, cov[:, 1:, 0, 1] / np.maximum(sx * sy, 1e-300), 0.0)
        self.report_shape = np.stack([sx, sy, rho], -1)
        self.surfaced = np.zeros((B, N), bool)
        self.transit = np.zeros((B, N), bool)
        self.budget_used = np.zeros(B)
        d = self.world.pose[..., :2] - mean[..., :2]
        self._start(cov, mean, np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2))
        self.history = {b: Trail.for_scenario(self.world.pose[b], mean[b], self.cfg)
                        for b in self.record}  # fixed size: what a frame shows

    def _start(self, cov: np.ndarray, mean: np.ndarray, err: np.ndarray) -> None:
        """No slot played yet: its outputs zero (``err`` the errors now), masks and features
        from the beliefs."""
        B = self.B
        self.err, self.reward = err, np.zeros(B)
        self.delivered, self.target = np.zeros(B, bool), np.zeros(B, np.int64)
        self.surface_seconds = np.zeros((B, self.N))
        self.invalid_cauv, self.invalid_fauv = np.zeros(B, bool), np.zeros((B, self.n), bool)
        self._observe(cov, mean)
        self.cov = cov

    def step(self, target: np.ndarray, surface: np.ndarray, observe: bool = True) -> None:
        """One slot in every copy. ``target`` (B,) int in [0, n], ``surface`` (B, n) bool.

        The inputs must already be validated (the drivers do it); masked
        choices are replaced by their no-op (silence, stay at depth). ``observe=False``:
        no features (``obs`` None), for a look-ahead's last imagined slot.
        """
        B, N = self.B, self.N
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        if self.truncated:
            raise RuntimeError("the episode is over: call reset()")
        tgt = np.empty(B, np.int64)
        full = np.empty((B, N), bool)
        self.invalid_cauv = np.empty(B, bool)
        self.invalid_fauv = np.empty((B, self.n), bool)
        apply_masks(self.cauv_mask, self.fauv_mask, np.ascontiguousarray(target, np.int64),
                    np.ascontiguousarray(surface, bool), tgt, full, self.invalid_cauv,
                    self.invalid_fauv)
        # validated above (and by the drivers); the events are the World's own for this
        # block, valid by construction: neither is checked a second time
        block = self.world.step_slot(tgt, full, trusted=True)
        track = drive_block(self.est, block.odometry(), block.events, lazy=True, trusted=True)
        mean, cov = self.est.beliefs()
        self.steps += 1

        # eq. 7 over the slot's sub-steps 1..T (truth: reward and diagnostics only)
        self.err = np.full((B, N), np.nan)
        if self.errors:
            V = 1 if self.errors == "cauv" else N
            self.err[:, :V] = track.position_error(block.truth_complex_of(V),
                                                   sum_over_time=True) * (1.0 / block.T)

        range_ev = None
        for ev in block.events:
            if isinstance(ev, GpsEvent):
                np.copyto(self.t_fix, ev.time, where=ev.mask)
            elif isinstance(ev, RangeEvent):
                range_ev = ev
        delivered = block.ranges.delivered
        self.delivered = delivered
        self.target = block.target
        self.surfaced = block.surfaced[:, -1].copy()
        self.transit = block.away[:, -1] & ~self.surfaced
        self.surface_seconds = ss = block.surface_seconds
        ss_total = ss.sum(axis=1)
        self.budget_used += ss_total
        # the range bookkeeping needs this slot's position std: computed with the features
        self._observe(cov, mean, range_ev if range_ev is not None and delivered.any() else None,
                      tgt, observe)
        pos_std = self.pos_std
        ec = self.config
        if ec.reward_mode == "error":
            e = self.err.mean(axis=1) if ec.team_reward else self.err[:, 0]
        else:
            e = pos_std.mean(axis=1) if ec.team_reward else pos_std[:, 0]
        self.reward = -e - ec.surfacing_cost * ss_total
        self.cov = cov
        for b in self.record:
            self.history[b].add(block.truth[b, 1:], track.array[b])

    # ------------------------------------------------------------------ views
    def snapshot(self) -> CoreSnapshot:
        """The state every copy's next slot depends on, *without the truth*: beliefs,
        contact table, schedule and depth state and the filters' state, all values
        (copies; later steps leave the snapshot unchanged)."""
        if self.world is None:
            raise RuntimeError("call reset() before snapshot()")
        mean, cov = self.est.beliefs()
        return CoreSnapshot(
            steps=self.steps, mean=mean.copy(), cov=cov.copy(), t_fix=self.t_fix.copy(),
            t_range=self.t_range.copy(), table_std=self.table_std.copy(),
            last_range=self.last_range.copy(), report_pos=self.report_pos.copy(),
            report_shape=self.report_shape.copy(), surfaced=self.surfaced.copy(),
            transit=self.transit.copy(), budget_used=self.budget_used.copy(),
            depth=self.world.depth_state(), filters=self.est.save_runs())

    def belief_view(self) -> BeliefView:
        """What a causal policy decides from (:class:`~coopnav_env.views.BeliefView`):
        observations, beliefs, contact table, schedule state, slots, episode keys and the
        filters' state, all copies; no truth and no live object."""
        snap = self.snapshot()
        return BeliefView(config=self.config, obs=self.obs.copy(),
                          slot=np.full(self.B, self.steps, np.int64),
                          episode_key=self.episode_keys.copy(), state=snap)

    def privileged_view(self) -> PrivilegedView:
        """The :meth:`belief_view` plus the true poses, gyro biases and current *now*
        (:class:`~coopnav_env.views.PrivilegedView`): for the privileged reference only."""
        v = self.belief_view()
        w = self.world
        return PrivilegedView(config=v.config, obs=v.obs, slot=v.slot,
                              episode_key=v.episode_key, state=v.state,
                              true_pose=w.pose.copy(), true_bias=w.bias.copy(),
                              true_current=None if w.current is None else w.current.copy())

    # ------------------------------------------------------------------ look-ahead
    def restart_from(self, snap: CoreSnapshot, truth: np.ndarray,
                     bias: np.ndarray | None = None, current: np.ndarray | None = None,
                     noise: dict[str, Any] | None = None) -> None:
        """Continue from ``snap`` (one entry per copy) with true poses ``truth`` (B, N, 3):
        a look-ahead planner's imagined futures, on a core of its own.

        The estimator takes over the snapshot's filter state (runs ``snap.runs`` of
        ``snap.filters``: joint covariances too; without ``filters``, the marginal
        beliefs). ``bias``, ``current``: the runs' gyro biases and ocean current.

        Without ``noise`` the copies draw on from this core's World (reset it once, with
        as many copies as the snapshot has; ``bias`` and ``current`` default to its own
        draws). With ``noise`` (:meth:`coopnav_env.world.World.restart_from`: pre-drawn
        numbers per stream) the core takes the snapshot's batch size, whatever it was,
        and draws from ``noise`` only (no reset needed).
        """
        B = snap.batch
        if truth.shape != (B, self.N, 3):
            raise ValueError(f"restart_from needs the truth (B, N, 3) = ({B}, {self.N}, 3) of "
                             f"the snapshot's copies, got {truth.shape}")
        if noise is None:
            if self.world is None:
                raise RuntimeError("reset() the look-ahead core once before restart_from()")
            if B != self.B:
                raise ValueError(f"restart_from needs {self.B} copies of the snapshot (or "
                                 f"noise=...), got {B}")
        elif self.world is None:
            # a placeholder World: every draw of an imagined future comes from ``noise``
            self.world = World(self.cfg, seeds=[np.random.SeedSequence(0)])
        self.B = B
        self.steps = snap.steps
        self.world.restart_from(snap.steps * self.cfg.slot_steps, truth, snap.depth, bias,
                                current, noise)
        if snap.filters is not None:
            self.est.load_runs(snap.filters, np.arange(B) if snap.runs is None else snap.runs)
        else:
            self.est.reset(snap.mean, snap.cov)
        for name in ("t_fix", "t_range", "table_std", "last_range", "report_pos",
                     "report_shape", "surfaced", "transit", "budget_used"):
            setattr(self, name, getattr(snap, name).copy())
        self.episode_keys = np.zeros((B, 2), np.uint64)  # imagined: no episode of its own
        self.record, self.history = (), {}
        mean, cov = self.est.beliefs()
        self._start(cov, mean, np.zeros((B, self.N)))

    # ------------------------------------------------------------------
    def _observe(self, cov: np.ndarray, mean: np.ndarray, range_ev: RangeEvent | None = None,
                 target: np.ndarray | None = None, observe: bool = True) -> None:
        """The contact table (``range_ev``: this slot's delivered exchanges), the action
        masks (:func:`coopnav_env.contacts.record_slot`) and the features of every copy,
        encoded by the observation spec (:mod:`coopnav_env.observation`; not with
        ``observe=False``)."""
        B, N, n = self.B, self.N, self.n
        budget = self.config.surfacing_budget
        if range_ev is not None:
            delivered, z = self.delivered, range_ev.z
        else:
            delivered, target, z = NO_EXCHANGES
        self.pos_std = np.empty((B, N))
        self.cauv_mask = np.empty((B, n + 1), np.int8)
        self.fauv_mask = np.empty((B, n, 2), np.int8)
        record_slot(cov, mean, self.t, delivered, target, z, self.has_messages,
                    self.spec.encodes_reports, self.transit, self.budget_used < budget,
                    self.pos_std, self.t_range, self.last_range, self.table_std,
                    self.report_pos, self.report_shape, self.cauv_mask, self.fauv_mask)
        if not observe and np.isfinite(self.pos_std).all() and np.isfinite(cov[..., 2, 2]).all():
            self.obs = None  # (a non-finite belief is reported by the encoder below)
            return
        self.obs = np.empty((B, self.obs_dim), np.float32)
        st = ObservationState(
            t=self.t, t_fix=self.t_fix, t_range=self.t_range, surfaced=self.surfaced,
            transit=self.transit, time_left=1.0 - self.steps / self.max_steps,
            budget_left=1.0 - self.budget_used / budget if math.isfinite(budget) else
            np.ones(B), table_std=self.table_std, last_range=self.last_range,
            report_pos=self.report_pos, report_shape=self.report_shape, obs=self.obs)
        if not self.spec.encode(st, cov, mean, self._delivery):
            raise FloatingPointError(f"estimator {self.config.estimator!r} produced a "
                                     f"non-finite covariance at t={self.t:g} s")

    # ------------------------------------------------------------------ spaces
    def flat_low(self) -> np.ndarray:
        return self.spec.low.copy()

    def flat_high(self) -> np.ndarray:
        return self.spec.high.copy()

    def frame(self, b: int = 0) -> dict[str, Any]:
        """What the renderer draws for copy ``b`` (must be in ``record``)."""
        truth, est = self.history[b].arrays()
        mean, _ = self.est.beliefs()
        return {"truth": truth, "est": est, "mean": mean[b].copy(), "cov": self.cov[b].copy(),
                "target": int(self.target[b]), "delivered": bool(self.delivered[b]),
                "surfaced": self.surfaced[b].copy(), "transit": self.transit[b].copy(),
                "t": self.t, "reward": float(self.reward[b]), "step": self.steps,
                "estimator": self.config.estimator}
