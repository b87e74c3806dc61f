"""Memory checks made before a batch is allocated: one clear error instead of a crash."""

from __future__ import annotations

from .config import ScenarioConfig
from .missions import Mission, make_mission

__all__ = ["available_memory", "run_bytes", "check_memory", "check_scenario_memory",
           "MEMORY_FRACTION", "SMALL_BYTES"]

#: share of the available memory one batch may take (the estimate is conservative too)
MEMORY_FRACTION = 0.8
#: needs up to this many bytes are not checked against the machine
SMALL_BYTES = 64 * 2**20


def available_memory() -> int | None:
    """Bytes of memory this process may still allocate: ``MemAvailable`` of
    ``/proc/meminfo`` (else ``os.sysconf``'s available pages), capped by a cgroup v2
    limit (``memory.max`` minus ``memory.current``) where one applies; None if unknown."""
    import os

    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit != "max":
            with open("/sys/fs/cgroup/memory.current") as f:
                avail = min(avail, int(limit) - int(f.read().strip()))
    except (OSError, ValueError):
        pass
    return max(int(avail), 0)


def run_bytes(config: ScenarioConfig, estimators: int = 1) -> int:
    """Estimated peak bytes of one run (one env copy) while a slot is simulated and
    ``estimators`` estimators are driven on it.

    With A the bytes of one slot's poses ((T + 1) x N x 3 float64) and C those of one
    joint covariance (3N x 3N float64): 16 A (truth, controls, odometry, noise, the
    estimator's track and temporaries), 2 A more per further estimator, 4 C per
    estimator, and 4 kB of generators and bookkeeping. Measured peaks (tracemalloc:
    the vector env over the suite's tasks and estimators, the Monte Carlo runner with
    one and with every estimator) lie between 0.45 and 0.85 of it
    (``tests/test_robustness.py``).
    """
    N, T = config.n_auvs, config.slot_steps
    A, C = (T + 1) * N * 3 * 8, (3 * N) ** 2 * 8
    k = max(int(estimators), 1)
    return (16 + 2 * (k - 1)) * A + 4 * k * C + 4096


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # pragma: no cover


def check_scenario_memory(config: ScenarioConfig, runs: int, runs_name: str = "batch",
                          duration_name: str = "duration", estimators: int = 1,
                          mission: Mission | None = None) -> None:
    """:func:`check_memory` of ``runs`` runs of ``config`` (:func:`run_bytes`) and of its
    open-loop mission's controls and chain, computed once for the whole mission (4
    arrays of n_steps x N x 3 float64), each naming its argument."""
    mission = make_mission(config.mission, config.n_auvs) if mission is None else mission
    chain = 0
    if not mission.closed_loop:
        per_step = 4 * config.n_auvs * 3 * 8
        chain = config.n_steps * per_step
        check_memory(duration_name, config.n_steps, per_step, scale=config.dt, unit="s")
    check_memory(runs_name, int(runs), run_bytes(config, estimators), fixed=chain)


def check_memory(name: str, count: int, per_item: int, fixed: int = 0,
                 available: int | None = None, scale: float = 1.0, unit: str = "") -> None:
    """``ValueError`` naming ``name`` unless ``count`` items of ``per_item`` bytes (and
    ``fixed`` more) fit in :data:`MEMORY_FRACTION` of the :func:`available_memory`.

    Parameters
    ----------
    name : str
        The argument (``"num_envs"``) or command-line flag (``"--n-envs"``) that sets
        ``count``; the message names it and the largest value that fits.
    count, per_item, fixed : int
        How many, bytes each, bytes besides.
    available : int, optional
        Bytes available (default: :func:`available_memory`; unknown: no check).
    scale, unit : float, str
        ``name``'s value is ``count * scale`` ``unit`` (a duration of ``count`` steps).
    """
    need = count * per_item + fixed
    if available is None and need <= SMALL_BYTES:
        return  # no machine lacks this much: skip reading /proc (env resets call this)
    avail = available_memory() if available is None else available
    if avail is None:
        return
    budget = int(MEMORY_FRACTION * avail)
    if need <= budget:
        return
    largest = max((budget - fixed) // max(per_item, 1), 0)

    def value(n: int) -> str:
        return f"{n}" if scale == 1.0 and not unit else f"{n * scale:g}{' ' + unit if unit else ''}"

    shown = f"{name} {value(count)}" if name.startswith("-") else f"{name}={value(count)}"
    fit = f"the largest {name} that fits is {value(largest)}" if largest >= 1 else \
        "not even one fits"
    each = f"{_size(per_item)} per {'step' if unit else 'copy'}"
    raise ValueError(f"{shown} needs about {_size(need)} of memory ({each}) but "
                     f"{_size(avail)} is available: {fit}")
