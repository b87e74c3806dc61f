"""Compile the Monte Carlo kernels in a second process while a first command runs.

On a cold numba cache, a command that runs many estimators (``coopnav reproduce``,
``coopnav consistency``) spends most of its first run compiling kernels, and numba
compiles in one thread per process. When the machine has a second core, the CLI starts
this module beside such a command (:func:`start`; not when the load average says that no
core is idle): it runs a tiny Monte Carlo of the
estimators the command will run (its check phase names them: :func:`plan`), in the
reverse order. The command compiles from its first row on, this process from its last;
every kernel either one compiles goes to the shared on-disk cache, where the other finds
it when it gets there instead of compiling it (numba looks in its cache before it
compiles a new signature), so the two meet somewhere in the middle, whatever each row
costs. The command stops it when it ends.

Results never depend on it: a kernel loaded from the cache is the code the command would
have compiled. ``COOPNAV_WARM=0`` turns it off.

    python -m coopnav_env.warm [ESTIMATOR ...]    (in the order to compile; default:
                                                   Table I's rows, last first)
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["start", "plan", "WARM_COMMANDS", "main"]

#: commands whose first run compiles many estimators' kernels
WARM_COMMANDS = ("reproduce", "consistency")

_planned: dict[str, list[str]] = {}


def plan(command: str, names: Sequence[str]) -> None:
    """Name the estimators ``command`` will run, in its order (its check phase calls
    this); :func:`start` then has them compiled last first. Without a plan, every row
    of Table I."""
    _planned[command] = list(dict.fromkeys(names))


def start(command: str) -> subprocess.Popen | None:
    """Start the warming process for ``command`` (None: not such a command, one CPU only,
    no idle core (a 1-minute load average above the CPUs less one) or ``COOPNAV_WARM=0``).
    The caller checks first that numba's cache is cold."""
    if command not in WARM_COMMANDS or os.environ.get("COOPNAV_WARM", "1") == "0":
        return None
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    if cpus < 2 or os.getloadavg()[0] > cpus - 1:  # no core to spare: it would only
        return None  # compile beside the command what the command compiles too
    names = _planned.pop(command, [])[::-1]
    # ``-m`` puts the working folder first on sys.path: run from this package's parent
    # folder, so that it imports this copy of the package (a checkout in the working
    # folder would be another one, with a cache folder of its own)
    try:
        return subprocess.Popen([sys.executable, "-m", __name__, *names],
                                cwd=Path(__file__).resolve().parents[1],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    except OSError:  # no process to spare: the command compiles alone
        return None


def main(argv: list[str] | None = None) -> int:
    from .config import preset
    from .reproduce import table1_estimators
    from .runner import run_monte_carlo

    names = list(sys.argv[1:] if argv is None else argv) or table1_estimators(variants=True)[::-1]
    # Table I's scenario (the same code paths and argument types), 2 runs of 6 slots
    run_monte_carlo(preset("paper_table1", duration=30.0), names, runs=2, seed=0,
                    progress=False)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
