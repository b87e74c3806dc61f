"""Monte Carlo runner: B runs of one scenario through several estimators at once.

All estimators see the same world (truth, odometry, ranges, fixes), so their
errors are paired. Runs are processed in chunks of ``batch`` runs; since every
run draws from its own seeded streams, the chunk size never changes a result.

>>> from coopnav_env import preset
>>> from coopnav_env.runner import run_monte_carlo
>>> res = run_monte_carlo(preset("paper_table1"), ["prediction"], runs=4, seed=0,
...                       progress=False)
>>> res.summary("prediction")["mean_error_m"] > 0
True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimators import Estimator, drive_block, make_estimator
from estimators.validation import integer

from .config import ScenarioConfig
from .metrics import ErrorAccumulator, pose_nees, summarize
from .rng import run_seeds
from .world import Block, World

__all__ = ["estimator_from_config", "run_monte_carlo", "RunResult", "progress_bar"]


def estimator_from_config(name: str, cfg: ScenarioConfig, **overrides: Any) -> Estimator:
    """Build estimator ``name`` with the filter parameters of scenario ``cfg``.

    The filters assume the scenario's Q and R (a matched model): with
    ``vehicle_odometry`` each vehicle's filter uses its own Q
    (``cfg.q_per_vehicle``, (N, 3)), else the 3 variances of ``odometry``.
    Innovation gating (chi-square, p = 0.99) is switched on when the scenario has
    multipath outliers, unless ``gate_prob`` is given.
    """
    ac = cfg.acoustic
    q = cfg.q_per_vehicle if cfg.vehicle_odometry else cfg.odometry.q
    kw: dict[str, Any] = dict(n_vehicles=cfg.n_auvs, dt=cfg.dt, q=q,
                              range_var=ac.range_var, quantize=ac.quantize,
                              frame_bytes=ac.frame_bytes, oversize=ac.oversize,
                              gate_prob=0.99 if ac.outlier_prob > 0 else None)
    kw.update(overrides)
    return make_estimator(name, **kw)


def progress_bar(total: int, desc: str, enabled: bool):
    """A tqdm bar on stderr (a no-op object when disabled or tqdm is missing)."""
    if enabled:
        try:
            from tqdm.auto import tqdm

            return tqdm(total=total, desc=desc, unit="slot", leave=False, dynamic_ncols=True)
        except ImportError:  # pragma: no cover
            pass

    class _Null:
        def update(self, n=1):
            pass

        def close(self):
            pass

    return _Null()


@dataclass
class RunResult:
    """Per-run results of :func:`run_monte_carlo`.

    ``err[name]`` (runs, N): eq. 7 error of every vehicle; ``nees[name]``
    (runs, N): pose NEES averaged over slot ends; ``traj``/``truth``/``cov``
    only when recorded (poses at every step 0 .. n_steps).
    """

    config: ScenarioConfig
    seed: int
    runs: int
    names: list[str]
    err: dict[str, np.ndarray]
    nees: dict[str, np.ndarray]
    bytes_sent: dict[str, np.ndarray]
    delivered: np.ndarray
    attempted: np.ndarray
    surface_seconds: np.ndarray
    traj: dict[str, np.ndarray] = field(default_factory=dict)
    cov: dict[str, np.ndarray] = field(default_factory=dict)
    truth: np.ndarray | None = None
    times: np.ndarray | None = None

    def summary(self, name: str, vehicle: int = 0) -> dict[str, float]:
        """Mean and variance over runs of ``vehicle``'s eq. 7 error (0 = CAUV)."""
        return summarize(self.err[name][:, vehicle])


def run_monte_carlo(cfg: ScenarioConfig, estimators: Sequence[str] | dict[str, Callable],
                    runs: int = 400, seed: int = 0, *, batch: int | None = None,
                    record: bool = False, record_cov: bool = False, progress: bool = True,
                    policy: Callable[[World, dict[str, Estimator]], tuple] | None = None,
                    estimator_kwargs: dict[str, dict] | None = None,
                    check_numerics: bool = False, run_offset: int = 0,
                    on_slot: Callable[[int, slice, Block, dict[str, Estimator]], None] | None = None
                    ) -> RunResult:
    """Run ``runs`` Monte Carlo runs of ``cfg`` through every estimator.

    Parameters
    ----------
    estimators : names, or {label: factory(cfg) -> Estimator}
    batch : runs per chunk (default: all at once, at most 1000)
    record : keep full trajectories (truth and every estimator's means)
    record_cov : also keep every estimator's covariances at every step
    policy : optional ``policy(world, estimators) -> (target, surface)`` called
        before each slot (None entries fall back to the scenario's schedules)
    run_offset : first run index: runs ``run_offset .. run_offset+runs-1`` of
        experiment ``seed`` (a sweep computes one experiment in chunks)
    on_slot : optional ``on_slot(k, runs, block, estimators)``, called once the estimators
        processed slot ``k`` (0 first in each chunk) of the runs ``runs`` (a slice of the
        result arrays): per-slot statistics (``coopnav consistency``) without another loop
    """
    integer("runs", runs, 1)
    if isinstance(estimators, dict):
        factories = dict(estimators)
    else:
        ek = estimator_kwargs or {}
        factories = {n: (lambda c, n=n: estimator_from_config(n, c, **ek.get(n, {})))
                     for n in estimators}
    if not factories:
        raise ValueError("estimators must name at least one estimator")
    names = list(factories)
    batch = min(runs, 1000) if batch is None else int(batch)
    if batch < 1:
        raise ValueError(f"batch must be a positive integer, got {batch!r}")
    N, K = cfg.n_auvs, cfg.n_steps
    err = {n: np.zeros((runs, N)) for n in names}
    nees_out = {n: np.zeros((runs, N)) for n in names}
    bytes_sent = {n: np.zeros(runs, np.int64) for n in names}
    delivered = np.zeros(runs, np.int64)
    attempted = np.zeros(runs, np.int64)
    surf = np.zeros((runs, N))
    traj = {n: np.zeros((runs, K + 1, N, 3)) for n in names} if record else {}
    covs = {n: np.zeros((runs, K + 1, N, 3, 3)) for n in names} if record_cov else {}
    truth_all = np.zeros((runs, K + 1, N, 3)) if record else None
    bar = progress_bar(runs * cfg.n_slots, f"{cfg.name} x{runs}", progress)
    try:
        for start in range(0, runs, batch):
            stop = min(runs, start + batch)
            seeds = run_seeds(seed, stop - start, offset=run_offset + start)
            world = World(cfg, seeds)
            mean0, cov0 = world.belief0  # drawn by World()
            ests = {n: factories[n](cfg) for n in names}
            acc = {}
            nees_sum = {n: np.zeros((stop - start, N)) for n in names}
            for n, e in ests.items():
                e.record_cov = record_cov
                e.reset(mean0, cov0)
                acc[n] = ErrorAccumulator(stop - start, N)
                acc[n].add(world.pose, e.mean)
                if record:
                    traj[n][start:stop, 0] = e.mean
                if record_cov:
                    covs[n][start:stop, 0] = e.cov
            if record:
                truth_all[start:stop, 0] = world.pose
            n_nees = 0
            while not world.done:
                target = surface = None
                if policy is not None:
                    target, surface = policy(world, ests)
                block: Block = world.step_slot(target, surface)
                odo = block.odometry()
                k0 = block.k0
                truth_c = block.truth_complex
                for n, e in ests.items():
                    tr = drive_block(e, odo, block.events, lazy=True)
                    acc[n].add_track(truth_c, tr)
                    mean, cov = e.beliefs()
                    nees_sum[n] += pose_nees(block.truth[:, -1], mean, cov)
                    if record:
                        traj[n][start:stop, k0 + 1:k0 + 1 + block.T] = tr.array
                    if record_cov:
                        covs[n][start:stop, k0 + 1:k0 + 1 + block.T] = e.cov_traj
                    if check_numerics:
                        e.check_numerics()
                if on_slot is not None:
                    on_slot(n_nees, slice(start, stop), block, ests)
                n_nees += 1
                if record:
                    truth_all[start:stop, k0 + 1:k0 + 1 + block.T] = block.truth[:, 1:]
                delivered[start:stop] += block.ranges.delivered
                attempted[start:stop] += block.ranges.attempted
                surf[start:stop] += block.surface_seconds
                bar.update(stop - start)
            for n, e in ests.items():
                err[n][start:stop] = acc[n].mean()
                nees_out[n][start:stop] = nees_sum[n] / max(n_nees, 1)
                bytes_sent[n][start:stop] = e.bytes_sent
    finally:
        bar.close()
    times = np.arange(K + 1) * cfg.dt if record else None
    return RunResult(config=cfg, seed=seed, runs=runs, names=names, err=err, nees=nees_out,
                     bytes_sent=bytes_sent, delivered=delivered, attempted=attempted,
                     surface_seconds=surf, traj=traj, cov=covs, truth=truth_all, times=times)
