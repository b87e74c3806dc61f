"""Compile a first run's numba kernels in two processes.

On a cold numba cache, ``coopnav reproduce table1`` spends most of its first run
compiling kernels, and numba compiles in one thread per process. When the machine has a
second core, the CLI starts this module beside the command (:func:`start`).
``warm_kernels.json`` lists the kernels (and argument types) that the command's cold run
compiles, costliest first, as recorded by ``benchmarks/first_run_profile.py --plan``.
Both processes go down that list into the shared on-disk cache, each claiming a kernel
(a file in a folder of claims) before it compiles it and skipping those the other has
claimed, so each kernel is compiled once and the last to finish is a small one. The
command then waits for this process and loads its kernels from the cache. (Warming by
estimator instead raced the command through the kernels that all rows share.)

Results never depend on it: a kernel loaded from the cache is the code the command would
have compiled. ``COOPNAV_WARM=0`` turns it off.

    python -m coopnav_env.warm KEY CLAIMS   (a key of warm_kernels.json, a folder)
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["PLANS", "plan", "start", "meet", "stop", "kernels", "main"]

#: run -> the top-level kernels its cold first run compiles, costliest first:
#: [kernel, argument types]
PLANS = Path(__file__).with_name("warm_kernels.json")

_planned: dict[str, str | None] = {}


def plan(command: str, key: str | None) -> None:
    """Name the recorded run (a key of :data:`PLANS`, default: the command's name; None:
    none) that ``command`` makes: its check phase calls this."""
    _planned[command] = key


def kernels(key: str) -> list[tuple[str, str]]:
    """The recorded kernels of ``key``, in the command's order ([] if none)."""
    return [tuple(k) for k in json.loads(PLANS.read_text()).get(key, [])]


def start(command: str) -> subprocess.Popen | None:
    """Start the warming process for ``command`` and compile with it (:func:`meet`); None:
    no recorded kernels for its run, one CPU only or ``COOPNAV_WARM=0``. The caller checks
    that the cache is cold, and stops it (:func:`stop`)."""
    key = _planned.pop(command, command)
    if key is None or os.environ.get("COOPNAV_WARM") == "0" or not kernels(key):
        return None
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    if cpus < 2:
        return None
    claims = tempfile.mkdtemp(prefix="coopnav-warm-")
    # ``-m`` puts the working folder first on sys.path: run from this package's parent
    # folder, so that it imports this copy of the package (a checkout in the working
    # folder would be another one, with a cache folder of its own). A session of its own:
    # Linux shares one session's CPU (its autogroup) among its processes, so on a busy
    # machine a second process in the command's session would gain nothing.
    try:
        process = subprocess.Popen([sys.executable, "-m", __name__, key, claims],
                                   cwd=Path(__file__).resolve().parents[1],
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL, start_new_session=True)
    except OSError:  # no process to spare: the command compiles alone
        shutil.rmtree(claims, ignore_errors=True)
        return None
    process.claims = claims
    try:
        meet(process, key)
    except BaseException:  # an interrupt while compiling: stop it, leave no claims
        stop(process)
        raise
    return process


def _compile(key: str, claims: str) -> None:
    """Compile the kernels of ``key`` (costliest first) that the other process has not
    claimed in the folder ``claims``, each after claiming it (an entry the code no longer
    has is skipped: the command compiles what is missing)."""
    import importlib

    from numba.core import types

    names = {**vars(types), "bool": types.boolean, "omitted": types.Omitted}
    for i, (kernel, signature) in enumerate(kernels(key)):
        try:
            os.close(os.open(os.path.join(claims, str(i)), os.O_CREAT | os.O_EXCL))
        except OSError:  # the other process has it
            continue
        module, name = kernel.rsplit(".", 1)
        try:
            obj = getattr(importlib.import_module(module), name)
            getattr(obj, "kernel", obj).compile(  # a batch kernel's serial kernel
                eval(signature, {"__builtins__": {}}, names))
        except Exception:  # noqa: BLE001 - stale entry: not needed for correct results
            continue


def meet(process: subprocess.Popen, key: str) -> None:
    """Compile ``key``'s kernels with the warming process, then wait for it (at most
    5 min; the command compiles what is missing)."""
    _compile(key, process.claims)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(timeout=300)


def stop(process: subprocess.Popen) -> None:
    """Stop the warming process (what it compiled is cached) and remove its claims."""
    if process.poll() is None:
        process.terminate()
    try:
        process.wait(timeout=5)
    except subprocess.TimeoutExpired:  # pragma: no cover
        process.kill()
    shutil.rmtree(process.claims, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """Compile the kernels of a recorded run with the command, claiming each in the folder
    given (``python -m coopnav_env.warm KEY CLAIMS``)."""
    key, claims = sys.argv[1:] if argv is None else argv
    _compile(key, claims)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
