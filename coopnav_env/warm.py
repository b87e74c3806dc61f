"""Compile a first run's numba kernels in a second process, from the other end.

On a cold numba cache, ``coopnav reproduce table1`` spends most of its first run
compiling kernels, and numba compiles in one thread per process. When the machine has an
idle core, the CLI starts this module beside the command (:func:`start`). The command
compiles its kernels in a fixed order (its first use of each); ``warm_kernels.json``
lists them (kernel, argument types), as recorded from a cold run by
``benchmarks/first_run_profile.py --plan``. This process compiles them **last first**, each
into the shared on-disk cache. numba looks in that cache whenever it meets a new
signature, so each kernel is compiled once, by whichever process gets there first, and
the two meet in the middle. (Warming by estimator instead raced the command through the
kernels all rows share.) The command stops it when it ends.

Results never depend on it: a kernel loaded from the cache is the code the command would
have compiled. ``COOPNAV_WARM=0`` turns it off, ``COOPNAV_WARM=1`` starts it even without
an idle core.

    python -m coopnav_env.warm KEY    (a key of warm_kernels.json: "reproduce table1")
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

__all__ = ["PLANS", "plan", "start", "kernels", "main"]

#: run -> the top-level kernels its cold first run compiles, in order: [kernel, argument types]
PLANS = Path(__file__).with_name("warm_kernels.json")

_planned: dict[str, str | None] = {}


def plan(command: str, key: str | None) -> None:
    """Say which recorded run ``command`` is about to make (a key of :data:`PLANS`; None:
    none recorded, no warming); its check phase calls this. Without a plan, the key is the
    command's name."""
    _planned[command] = key


def kernels(key: str) -> list[tuple[str, str]]:
    """The recorded kernels of ``key``, in the command's order ([] if none)."""
    return [tuple(k) for k in json.loads(PLANS.read_text()).get(key, [])]


def start(command: str) -> subprocess.Popen | None:
    """Start the warming process for ``command`` (None: no recorded kernels for its run,
    one CPU only, no idle core (a 1-minute load average above the CPUs less one) unless
    ``COOPNAV_WARM=1``, or ``COOPNAV_WARM=0``). The caller checks that the cache is cold."""
    key = _planned.pop(command, command)
    mode = os.environ.get("COOPNAV_WARM", "")
    if key is None or mode == "0" or not kernels(key):
        return None
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    if cpus < 2 or (mode != "1" and os.getloadavg()[0] > cpus - 1):
        return None  # no core to spare: it would only slow the command down
    # ``-m`` puts the working folder first on sys.path: run from this package's parent
    # folder, so that it imports this copy of the package (a checkout in the working
    # folder would be another one, with a cache folder of its own)
    try:
        return subprocess.Popen([sys.executable, "-m", __name__, key],
                                cwd=Path(__file__).resolve().parents[1],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    except OSError:  # no process to spare: the command compiles alone
        return None


def _dispatcher(kernel: str):
    import importlib

    module, name = kernel.rsplit(".", 1)
    obj = getattr(importlib.import_module(module), name)
    return getattr(obj, "kernel", obj)  # a batch kernel's serial kernel


def main(argv: list[str] | None = None) -> int:
    """Compile the kernels of a recorded run, last first (an entry the code no longer has
    is skipped: the command compiles what is missing)."""
    from numba.core import types

    (key,) = sys.argv[1:] if argv is None else argv
    names = {**vars(types), "bool": types.boolean, "omitted": types.Omitted}
    for kernel, signature in reversed(kernels(key)):
        try:
            _dispatcher(kernel).compile(eval(signature, {"__builtins__": {}}, names))
        except Exception:  # noqa: BLE001 - stale entry: not needed for correct results
            continue
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
