"""Threads for the batch axis: per-run loops cut into contiguous slices of runs.

A loop over runs ``b`` can be cut into contiguous slices computed at once. Every
run is still computed by one thread in the same order, by the same scalar code,
so results are bit-identical for any thread count; only the speed changes. Two
mechanisms do the cutting:

* numba kernels declared with :func:`batch_kernel` (which arguments are sliced by
  run) get a generated *parallel twin*: compiled with ``parallel=True``, it calls
  the serial kernel on each slice from numba's own threads. A launch costs ~6 us
  (TBB, 2 cores), so loops from :data:`PAR_MIN_WORK` on are split. Twins run only
  on numba's TBB threading layer (the ``tbb`` package, a dependency on x86-64 Linux
  and Windows): it is thread- and fork-safe, and it does not share an OpenMP
  runtime with torch. numba's OpenMP layer does, and once numba has launched
  through it first, torch's ops run ~100x slower in the same process (measured: a
  1920 x 64 tanh, 21 us -> 3 ms). Without TBB, or with ``NUMBA_THREADING_LAYER``
  set to another layer, the pool below does all the splitting.
* everything else (numpy's generators, kernels without a twin): a per-process
  Python thread pool (both release the GIL). Waking a pool thread costs ~100 us on
  a small VM, so only loops from :data:`MIN_WORK` on are split.

``COOPNAV_THREADS`` (or :func:`set_threads`) sets the count; the default is the
number of CPUs this process may use. Kernels and callers state their ``work`` in
rough floating-point operations. The package sits below ``estimators`` and
``coopnav_env``, which both declare kernels with it.

Twins are compiled lazily. Compiling a ``parallel=True`` twin costs 1-3 s, more
than a short command spends in its kernel, so a twin runs only once it is
*warm*: compiled in this process, found in numba's on-disk cache, or its kernel
has spent :data:`TWIN_AFTER_SECONDS` on the pool in this process, counted in CPU time
of the calling thread, which a machine busy with other work does not inflate (a long run:
then it is compiled once and cached for every later process). Until then the
pool splits the loop. Results are the same either way (see above).
``COOPNAV_TWINS=always`` (or :func:`set_twin_mode`) compiles every twin on
first use, ``never`` keeps to the pool.

numba's on-disk cache lives in a per-user directory (:func:`cache_dir`:
``$XDG_CACHE_HOME/coopnav/numba``, ``~/.cache/coopnav/numba`` by default), not beside the
sources: an installed package's ``site-packages`` folders hold no cache files that an
uninstall would leave behind (they would make ``estimators`` an empty namespace package
that shadows a checkout). ``NUMBA_CACHE_DIR``, when set, wins. Importing this package sets
it for the process (and its subprocesses) before any kernel is declared; numba keys every
entry by the source file's path and stamp, so installs and checkouts never share one.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor


def _user_cache_dir() -> str:
    """The per-user cache folder of numba's compiled kernels (see the module docstring)."""
    home = os.path.expanduser("~")
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.join(home, "AppData", "Local")
    elif sys.platform == "darwin":
        base = os.path.join(home, "Library", "Caches")
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(home, ".cache")
    return os.path.join(base, "coopnav", "numba")


# before numba reads its configuration (and, if numba was imported first, in it too):
# every @njit(cache=True) declared from here on caches under this folder
os.environ.setdefault("NUMBA_CACHE_DIR", _user_cache_dir())

import numba  # noqa: E402 - after NUMBA_CACHE_DIR is set
from numba import njit, prange, types  # noqa: E402
from numba.extending import overload  # noqa: E402

if not numba.config.CACHE_DIR:
    numba.config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]

__all__ = ["get_threads", "set_threads", "twins_ready", "run_split", "batch_kernel",
           "BatchKernel", "chunk", "slice_runs", "MIN_WORK", "PAR_MIN_WORK",
           "TWIN_AFTER_SECONDS", "set_twin_mode", "kernels_cached", "cache_dir"]


def cache_dir() -> str:
    """The folder numba caches this process's kernels in (``NUMBA_CACHE_DIR``)."""
    return numba.config.CACHE_DIR

MIN_WORK = 400_000  # ~flops below which a loop is not handed to the thread pool
PAR_MIN_WORK = 20_000  # ~flops below which a kernel's parallel twin is not used
#: pool seconds of one kernel after which its (cold) parallel twin is compiled
TWIN_AFTER_SECONDS = 3.0
_TWIN_MODES = ("auto", "always", "never")
_twin_mode: str | None = None  # set_twin_mode(); None: COOPNAV_TWINS or "auto"
_warm: dict[Callable, bool] = {}  # kernel -> its twin may run
_pool_seconds: dict[Callable, float] = {}  # kernel -> seconds spent on the pool (cold twin)

#: serial kernel -> its parallel twin, ``twin(n_slices, *kernel_args)``
_TWINS: dict[Callable, Callable] = {}
_PROBES: list[Callable] = []  # the kernels kernels_cached() looks for

_lock = threading.Lock()
_pool: tuple[int, ThreadPoolExecutor] | None = None  # (threads, pool)
_threads: int | None = None  # set_threads(); None: the default below
_default: int | None = None  # COOPNAV_THREADS or the CPUs, read once per process


_twins_ok: bool | None = None  # None: not decided yet (twins_ready)


def _after_fork() -> None:  # a child inherits neither the pool's threads nor its affinity
    global _pool, _default
    _pool = None
    _default = None


os.register_at_fork(after_in_child=_after_fork)


def twins_ready() -> bool:
    """Whether parallel twins may run: numba's TBB layer is (or will be) the one in use."""
    global _twins_ok
    if _twins_ok is None:
        _twins_ok = _select_tbb()
    return _twins_ok


def _select_tbb() -> bool:
    """Choose numba's TBB layer if TBB 2021.6 or later loads (public APIs only)."""
    import ctypes
    import sys

    import numba

    chosen = os.environ.get("NUMBA_THREADING_LAYER")
    if chosen is not None and chosen not in ("tbb", "safe"):
        return False  # the user picked another layer
    try:
        return numba.threading_layer() == "tbb"  # somebody launched already: TBB only
    except ValueError:
        pass  # no layer started yet
    name = {"win32": "tbb12.dll", "darwin": "libtbb.12.dylib"}.get(sys.platform, "libtbb.so.12")
    # pip's tbb wheel puts libtbb in <prefix>/lib, where the loader may not look (a
    # virtualenv): load it by path first, so that numba finds it by name
    for path in [os.path.join(p, "lib", name) for p in (sys.prefix, sys.base_prefix)] + [name]:
        try:
            lib = ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
        except OSError:
            continue
        if lib.TBB_runtime_interface_version() < 12060:  # numba's minimum: 2021 update 6
            return False
        numba.config.THREADING_LAYER = "tbb"
        return True
    return False


def _default_threads() -> int:
    env = os.environ.get("COOPNAV_THREADS")
    if env is not None:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"COOPNAV_THREADS must be a positive integer, got {env!r}")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def set_threads(n: int | None) -> None:
    """Threads for batch loops (None: ``COOPNAV_THREADS`` or the CPUs, read again).
    Results do not depend on it."""
    global _threads, _default
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"threads must be a positive integer or None, got {n!r}")
    _threads = n
    _default = None


def get_threads() -> int:
    """The thread count in use (``set_threads``, else ``COOPNAV_THREADS`` or the CPUs)."""
    global _default
    if _threads is not None:
        return _threads
    if _default is None:
        _default = _default_threads()
    return _default


def _executor(n: int) -> ThreadPoolExecutor:
    global _pool
    with _lock:
        if _pool is None or _pool[0] != n:
            if _pool is not None:
                _pool[1].shutdown(wait=False)
            _pool = (n, ThreadPoolExecutor(n, thread_name_prefix="coopnav"))
        return _pool[1]


def _slices(B: int, work: int, min_work: int | None = None) -> int:
    """How many slices a loop of ``work`` over ``B`` runs is cut into (1: not split)."""
    if work < (MIN_WORK if min_work is None else min_work) \
            or threading.current_thread().name.startswith("coopnav"):
        return 1  # small, or already on a pool thread (no nested hand-offs)
    return min(get_threads(), B)


def set_twin_mode(mode: str | None) -> None:
    """When parallel twins run: ``auto`` (once warm, the default), ``always``, ``never``;
    None reads ``COOPNAV_TWINS`` again. Results do not depend on it."""
    global _twin_mode
    if mode is not None and mode not in _TWIN_MODES:
        raise ValueError(f"twin mode must be one of {', '.join(_TWIN_MODES)}, got {mode!r}")
    _twin_mode = mode
    _warm.clear()


def _mode() -> str:
    global _twin_mode
    if _twin_mode is None:
        env = os.environ.get("COOPNAV_TWINS", "auto")
        if env not in _TWIN_MODES:
            raise ValueError(f"COOPNAV_TWINS must be one of {', '.join(_TWIN_MODES)}, "
                             f"got {env!r}")
        _twin_mode = env
    return _twin_mode


def _on_disk(dispatcher) -> bool:
    """Whether numba's cache holds compiled code of ``dispatcher``: its index file, named
    ``<module>.<qualname>-<line>.py<version>.nbi`` in the dispatcher's cache folder."""
    try:
        folder = dispatcher.stats.cache_path
        py = dispatcher.py_func
    except AttributeError:  # not a caching dispatcher
        return False
    if not folder:
        return False
    module = os.path.splitext(os.path.basename(py.__code__.co_filename))[0]
    qualname = py.__qualname__.replace("<", "").replace(">", "")
    name = (f"{module}.{qualname}-{py.__code__.co_firstlineno}.py{sys.version_info[0]}"
            f"{sys.version_info[1]}{getattr(sys, 'abiflags', '')}.nbi")
    return os.path.exists(os.path.join(folder, name))


def kernels_cached() -> bool:
    """Whether the core kernels (declared with ``probe=True``) are in numba's on-disk
    cache (else the first use compiles them)."""
    return bool(_PROBES) and all(_on_disk(k) for k in _PROBES)


def _twin_warm(kernel: Callable, twin) -> bool:
    hit = _warm.get(kernel)
    if hit is None:
        mode = _mode()
        hit = mode == "always" or (mode == "auto" and (bool(twin.overloads) or _on_disk(twin)))
        if hit or mode == "never" or _pool_seconds.get(kernel, 0.0) < TWIN_AFTER_SECONDS:
            _warm[kernel] = hit
        else:
            _warm[kernel] = hit = True  # a long run: worth compiling the twin now
    return hit


@njit(cache=True, nogil=True)
def chunk(B, n, i):
    """Runs ``lo .. hi - 1`` of slice ``i`` of ``n`` (the same cut as :func:`run_split`)."""
    return B * i // n, B * (i + 1) // n


def slice_runs(arrays, lo, hi):  # pragma: no cover - only called from numba
    """A tuple of arrays, each cut to runs ``lo .. hi - 1`` (numba only)."""
    raise NotImplementedError


@overload(slice_runs, jit_options={"cache": True})
def _slice_runs(arrays, lo, hi):
    if isinstance(arrays, types.BaseTuple):  # one implementation per length (part of the type)
        cut = "".join(f"arrays[{i}][lo:hi], " for i in range(len(arrays)))
        return eval(compile(f"lambda arrays, lo, hi: ({cut})", __file__, "eval"))
    return None


def run_split(fn: Callable[[int, int], None], B: int, work: int) -> None:
    """Call ``fn(lo, hi)`` over contiguous slices of ``range(B)`` covering it, on up to
    :func:`get_threads` threads when ``work >= MIN_WORK`` (else once, here)."""
    k = _slices(B, work)
    if k <= 1:
        fn(0, B)
        return
    cuts = [B * i // k for i in range(k + 1)]
    ex = _executor(k)
    futures = [ex.submit(fn, cuts[i], cuts[i + 1]) for i in range(1, k)]
    fn(cuts[0], cuts[1])  # the caller takes the first slice
    for f in futures:
        f.result()


_LAYOUT = "bat-"  # the letters of a batch_kernel layout (see batch_kernel)


def batch_kernel(layout: str, work: str, probe: bool = False) -> Callable:
    """Decorator: declare an ``@njit`` kernel whose outer loop runs over the batch axis,
    and generate its parallel twin. Calling the result calls the kernel on contiguous
    slices of runs, through the twin or the pool as described above (an unsplit call goes
    straight to the kernel, unsliced).

    ``layout`` has one letter per argument: ``b`` an array whose first axis is the batch
    (sliced; the first one gives B), ``t`` a tuple of such arrays, ``a`` an array sliced
    when its first axis is B and shared otherwise (one control sequence, one Jacobian for
    every run), ``-`` shared (passed whole). ``work``: the call's rough floating-point
    operations, an expression in the argument names (``"8 * out.size"``). ``probe``: the
    kernel stands for the others in :func:`kernels_cached`.

    The twin (``twin(n_slices, *args)``, compiled with ``parallel=True``) calls the kernel
    on each slice (:func:`chunk`, :func:`slice_runs`) in a ``prange`` loop. Its source is
    generated here and compiled under the kernel's file name, so that numba caches it on
    disk beside the kernel; its name carries a hash of that source (a changed twin is a
    new cache entry).
    """
    def declare(kernel: Callable) -> BatchKernel:
        return BatchKernel(kernel, layout, work, probe)
    return declare


class BatchKernel:
    """A kernel declared with :func:`batch_kernel`: ``kernel`` the serial dispatcher,
    ``twin`` its parallel twin."""

    def __init__(self, kernel: Callable, layout: str, work: str, probe: bool) -> None:
        import hashlib
        import inspect

        py = kernel.py_func
        names = list(inspect.signature(py).parameters)
        if len(layout) != len(names) or set(layout) - set(_LAYOUT) or "b" not in layout:
            raise ValueError(f"{py.__name__}: layout must have one letter of {_LAYOUT!r} per "
                             f"argument ({len(names)}) and at least one 'b', got {layout!r}")
        self.kernel, self.layout, self.__doc__ = kernel, layout, py.__doc__
        self._b = layout.index("b")
        cut = {"b": "{0}[_lo:_hi]", "t": "_slice_runs({0}, _lo, _hi)", "-": "{0}",
               "a": "({0}[_lo:_hi] if _a_{0} else {0})"}
        body = [f"    _B = {names[self._b]}.shape[0]"]
        body += [f"    _a_{a} = {a}.shape[0] == _B" for a, c in zip(names, layout) if c == "a"]
        body += ["    for _i in _prange(_n):", "        _lo, _hi = _chunk(_B, _n, _i)",
                 "        _kernel(" + ", ".join(cut[c].format(a) for a, c in zip(names, layout))
                 + ")"]
        src = "\n".join(body)
        name = f"{py.__name__}_par_{hashlib.sha1(src.encode()).hexdigest()[:10]}"
        src = f"def {name}(_n, {', '.join(names)}):\n{src}\n"
        env = {"__name__": py.__module__, "_kernel": kernel, "_chunk": chunk,
               "_prange": prange, "_slice_runs": slice_runs}
        # at the kernel's line of its own file: numba's cache locator and messages find it
        exec(compile("\n" * (py.__code__.co_firstlineno - 1) + src, py.__code__.co_filename,
                     "exec"), env)
        self.twin = _TWINS[kernel] = njit(cache=True, nogil=True, parallel=True)(env[name])
        self._work = eval(f"lambda {', '.join(names)}: {work}")
        if probe:
            _PROBES.append(kernel)

    def __call__(self, *args) -> None:
        kernel, layout = self.kernel, self.layout
        B = args[self._b].shape[0]
        if B < 2:  # the common small case, first
            kernel(*args)
            return
        work = self._work(*args)
        if work < PAR_MIN_WORK and work < MIN_WORK:
            kernel(*args)
            return
        twin = self.twin
        cold = False
        if twins_ready():
            if _twin_warm(kernel, twin):
                k = _slices(B, work, PAR_MIN_WORK)
                if k > 1:
                    twin(k, *args)
                else:
                    kernel(*args)
                return
            cold = True
        if _slices(B, work) <= 1:
            kernel(*args)
            return

        def part(lo: int, hi: int) -> None:
            kernel(*[a[lo:hi] if c == "b" or c == "a" and a.shape[0] == B
                     else tuple([x[lo:hi] for x in a]) if c == "t" else a
                     for c, a in zip(layout, args)])

        if not cold:
            run_split(part, B, work)
            return
        compiled = len(kernel.overloads)
        t0 = time.thread_time()  # CPU seconds: a loaded machine does not make a run long
        run_split(part, B, work)
        if len(kernel.overloads) != compiled:  # this call compiled the kernel: not run time
            return
        spent = _pool_seconds[kernel] = _pool_seconds.get(kernel, 0.0) + time.thread_time() - t0
        if spent >= TWIN_AFTER_SECONDS:
            _warm.pop(kernel, None)  # decided again at the next call: compile the twin
