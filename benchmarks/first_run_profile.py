"""Where a cold first run spends its CPU: numba's compiles per kernel, the rest of the command.

    python benchmarks/first_run_profile.py [--json FILE] -- reproduce table1 --out DIR

Runs the ``coopnav`` command given after ``--`` in this process with an empty numba cache
(a fresh ``NUMBA_CACHE_DIR`` in a temporary folder, removed at the end, unless one is
set) and no warming process (``COOPNAV_WARM=0``), and records numba's ``numba:compile``
events: per dispatcher (kernel or numba's own overloads), the compiles and the CPU time
of the compiling thread, inclusive (with the kernels it compiles on the way) and
exclusive. Prints the command's CPU time, the compiles' share, the kernels by exclusive
time and the sums per module.
CPU time, not wall time: on a shared machine the wall time follows the load.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import sys
import tempfile
import threading
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None, help="also write the figures here")
    p.add_argument("--top", type=int, default=25, help="kernels to list (default 25)")
    p.add_argument("--order", default=None, metavar="FILE",
                   help="also write every compile, in the order they started: kernel, "
                        "signature, exclusive and inclusive CPU seconds, nesting depth")
    p.add_argument("--plan", default=None, metavar="KEY",
                   help="record the command's top-level compiles, costliest first, as KEY "
                        "in coopnav_env/warm_kernels.json (what the warming process and the "
                        "command compile together)")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the coopnav command")
    args = p.parse_args()
    argv = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not argv:
        p.error("give the coopnav command after --, e.g. -- reproduce table1 --out /tmp/t1")
    cold = None if "NUMBA_CACHE_DIR" in os.environ else tempfile.mkdtemp(prefix="coopnav-cold-")
    if cold is not None:  # removed at the end
        os.environ["NUMBA_CACHE_DIR"] = cold
    os.environ["COOPNAV_WARM"] = "0"
    from numba.core import event

    local = threading.local()
    rows: dict[str, list[float]] = collections.defaultdict(lambda: [0, 0.0, 0.0])
    top_level = [0.0]
    order: list[list] = []

    class Compiles(event.Listener):
        def on_start(self, ev):
            if not hasattr(local, "stack"):
                local.stack = []
            d = ev.data["dispatcher"]
            order.append([f"{d.py_func.__module__}.{d.py_func.__qualname__}",
                          repr(tuple(ev.data["args"])), 0.0, 0.0, len(local.stack)])
            local.stack.append([d, time.thread_time(), 0.0, order[-1]])

        def on_end(self, ev):
            d, t0, inner, entry = local.stack.pop()
            dt = time.thread_time() - t0
            entry[2:4] = [round(dt - inner, 4), round(dt, 4)]
            r = rows[f"{d.py_func.__module__}.{d.py_func.__qualname__}"]
            r[0] += 1
            r[1] += dt
            r[2] += dt - inner
            if local.stack:
                local.stack[-1][2] += dt
            else:
                top_level[0] += dt

    event.register("numba:compile", Compiles())
    from coopnav_env.cli import main as coopnav

    t0 = time.process_time()
    try:
        code = coopnav(argv)
    finally:
        if cold is not None:
            shutil.rmtree(cold, ignore_errors=True)
    cpu = time.process_time() - t0
    kernels = sorted(([k, *v] for k, v in rows.items()), key=lambda r: -r[3])
    modules: dict[str, float] = collections.Counter()
    for name, _, _, exc in kernels:
        modules[name.split(".<locals>")[0].rsplit(".", 1)[0]] += exc
    print(f"\ncoopnav {' '.join(argv)}: exit {code}, {cpu:.1f} s CPU, of which compiling "
          f"{top_level[0]:.1f} s ({len(rows)} dispatchers, "
          f"{sum(int(r[0]) for r in rows.values())} compiles)")
    print(f"\n{'exclusive s':>11} {'inclusive s':>11} {'n':>3}  kernel")
    for name, n, inc, exc in kernels[:args.top]:
        print(f"{exc:11.2f} {inc:11.2f} {int(n):3d}  {name}")
    print(f"\n{'exclusive s':>11}  module")
    for mod, s in modules.most_common():
        print(f"{s:11.2f}  {mod}")
    if args.order:
        with open(args.order, "w") as f:
            json.dump(order, f, indent=0)
    if args.plan:
        from coopnav_env.warm import PLANS

        plans = json.loads(PLANS.read_text()) if PLANS.exists() else {}
        plans[args.plan] = [[k, sig] for k, sig, _, _, depth in  # costliest first
                            sorted(order, key=lambda e: -e[3]) if depth == 0]
        PLANS.write_text("{\n" + ",\n".join(  # one kernel a line
            f"{json.dumps(k)}: [\n" + ",\n".join(json.dumps(e) for e in v) + "\n]"
            for k, v in plans.items()) + "\n}\n")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"argv": argv, "exit": code, "cpu_seconds": cpu,
                       "compile_seconds": top_level[0], "kernels": kernels,
                       "modules": dict(modules)}, f, indent=1)
    sys.exit(code)


if __name__ == "__main__":
    main()
