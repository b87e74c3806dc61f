"""Input checks shared by the estimators, the simulator and the command line.

Every check raises ``ValueError`` naming the argument (or event field) and the
allowed values, *before* any state changes or any numba kernel runs: a kernel
indexes its arrays without bounds checks, so an index past the end of a block
reads (or writes) outside it instead of failing.

The checks are O(1) Python comparisons, plus one vectorized pass over the
(B,) arrays of an event; nothing loops over runs or time steps in Python.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

import numpy as np
from numba import njit

__all__ = ["number", "integer", "one_of", "noise_diagonal", "check_range_event", "check_tx_event",
           "check_gps_event", "check_events"]


def number(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, *,
           lo_open: bool = False, hi_open: bool = False, allow_inf: bool = False) -> float:
    """``value`` as a float if it is a real number in the interval, else ``ValueError``.

    Parameters
    ----------
    name : str
        What to call the value in the message (an argument or a field).
    value : Any
        The candidate; ``bool`` and strings are rejected, numpy scalars accepted.
    lo, hi : float
        Bounds of the allowed interval.
    lo_open, hi_open : bool
        Exclude the bound itself.
    allow_inf : bool
        Accept an infinite value inside the bounds.

    Returns
    -------
    float
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a real number{_interval(lo, hi, lo_open, hi_open)}, "
                         f"got {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf) or v < lo or v > hi \
            or (lo_open and v == lo) or (hi_open and v == hi):
        fin = "" if allow_inf else " finite"
        raise ValueError(f"{name} must be a{fin} number{_interval(lo, hi, lo_open, hi_open)}, "
                         f"got {value!r}")
    return v


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    if math.isinf(lo) and math.isinf(hi):
        return ""
    if math.isinf(hi):
        return f" {'>' if lo_open else '>='} {lo:g}"
    return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def integer(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool) in [lo, hi], else ``ValueError``."""
    ok = isinstance(value, Integral) and not isinstance(value, (bool, np.bool_))
    if not ok or value < lo or (hi is not None and value > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be an integer {rng}, got {value!r}")
    return int(value)


def one_of(name: str, value: Any, allowed: Any, quote: bool = True) -> Any:
    """``value`` if it is one of ``allowed``, else ``ValueError`` naming ``name`` and them
    (each quoted, unless ``quote=False``)."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr if quote else str, allowed))}"
                         f", got {value!r}")
    return value


def noise_diagonal(name: str, q: Any, n_vehicles: int) -> np.ndarray:
    """Check a control-noise diagonal: 3 variances, or one row of 3 per vehicle.

    Parameters
    ----------
    name : str
        The argument's name in the message (``q``).
    q : sequence of 3 numbers or array (n_vehicles, 3)
        Variances (vx, vy, turn rate); finite and non-negative.
    n_vehicles : int
        Rows expected for a per-vehicle Q.

    Returns
    -------
    numpy.ndarray
        ``q`` as float64, shape (3,) or (n_vehicles, 3).
    """
    allowed = f"3 finite non-negative variances or an ({n_vehicles}, 3) array of them"
    if isinstance(q, (str, bytes)):
        raise ValueError(f"{name} must be {allowed}, got {q!r}")
    try:
        a = np.asarray(q)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {allowed}, got {q!r}") from None
    if a.dtype == object or a.dtype.kind not in "iuf" or a.shape not in ((3,), (n_vehicles, 3)):
        raise ValueError(f"{name} must be {allowed}, got {q!r}")
    a = a.astype(np.float64)
    if not (np.all(np.isfinite(a)) and np.all(a >= 0.0)):
        raise ValueError(f"{name} must be {allowed}, got {q!r}")
    return a


# ---------------------------------------------------------------------- events
def _index(kind: str, field: str, value: Any, lo: int, hi: int) -> int:
    if type(value) is not int and (not isinstance(value, Integral)
                                   or isinstance(value, (bool, np.bool_))):
        value = None
    if value is None or not lo <= value <= hi:
        raise ValueError(f"{kind}.{field} must be an integer sub-step in [{lo}, {hi}] "
                         f"(the block has T={hi} steps), got {value!r}")
    return int(value)


def _per_run(kind: str, field: str, value: Any, B: int, kinds: str) -> np.ndarray:
    a = value if type(value) is np.ndarray else np.asarray(value)
    if a.shape != (B,) or a.dtype.kind not in kinds:
        raise ValueError(f"{kind}.{field} must be a ({B},) array (one entry per run), got "
                         f"shape {a.shape} dtype {a.dtype}")
    return a


_INF = math.inf


def _real(name: str, value: Any, lo: float, lo_open: bool) -> None:
    """:func:`number` for a scalar event field, with a fast path for Python floats."""
    if type(value) is float and lo < value < _INF:
        return
    number(name, value, lo, lo_open=lo_open)


@njit(cache=True, nogil=True)
def _scan_senders(where, sender, N):
    """Index of the first run where ``where`` and ``sender`` is not in [1, N-1], else -1."""
    for b in range(where.shape[0]):
        if where[b] and (sender[b] < 1 or sender[b] > N - 1):
            return b
    return -1


@njit(cache=True, nogil=True)
def _scan_ranges(valid, z, lag, span, zmin):
    """(1, b): z[b] not a finite range >= zmin where valid; (2, b): lag[b] outside [0, span]."""
    for b in range(valid.shape[0]):
        if valid[b] and not (z[b] >= zmin and z[b] < np.inf):
            return 1, b
        if not (lag[b] >= 0.0 and lag[b] <= span):
            return 2, b
    return 0, -1


_I64, _BOOL, _F64 = np.dtype(np.int64), np.dtype(np.bool_), np.dtype(np.float64)


def _senders(kind: str, sender: Any, where: np.ndarray, B: int, N: int) -> None:
    s = sender
    if type(s) is not np.ndarray or s.shape != (B,) or s.dtype.kind not in "iu":
        s = _per_run(kind, "sender", sender, B, "iu")
    if s.dtype is _I64 and where.dtype is _BOOL:
        bad = _scan_senders(where, s, N)
    else:
        out = np.flatnonzero(where & ((s < 1) | (s > N - 1)))
        bad = int(out[0]) if out.size else -1
    if bad >= 0:
        raise ValueError(f"{kind}.sender must be a FAUV index in [1, {N - 1}] where the "
                         f"event is live (0 is the CAUV itself), got {int(s[bad])}")


def check_tx_event(ev, B: int, N: int, T: int) -> None:
    """``ValueError`` unless a :class:`~estimators.events.TxEvent` fits a (B, N, T) block."""
    _index("TxEvent", "index", ev.index, 0, T)
    _real("TxEvent.time", ev.time, -math.inf, False)
    active = _per_run("TxEvent", "active", ev.active, B, "b")
    _senders("TxEvent", ev.sender, active, B, N)


def check_range_event(ev, B: int, N: int, T: int, dt: float) -> None:
    """``ValueError`` unless a :class:`~estimators.events.RangeEvent` can be true.

    Checked: ``index`` and ``tx_index`` sub-steps inside the block
    (``tx_index <= index``), ``receiver`` the CAUV, ``sender`` a FAUV where
    ``valid``, ``z`` finite and >= 0 where ``valid``, ``r_var`` positive and
    finite, the lags finite, non-negative and inside the block.
    """
    k = _index("RangeEvent", "index", ev.index, 0, T)
    tx = ev.tx_index
    if type(tx) is not int and (not isinstance(tx, Integral)
                                or isinstance(tx, (bool, np.bool_))):
        tx = None
    if tx is None or not 0 <= tx <= k:
        raise ValueError(f"RangeEvent.tx_index must be an integer sub-step in [0, index={k}], "
                         f"got {ev.tx_index!r}")
    _real("RangeEvent.time", ev.time, -math.inf, False)
    if ev.receiver != 0:
        raise ValueError(f"RangeEvent.receiver must be 0 (the CAUV), got {ev.receiver!r}")
    _real("RangeEvent.r_var", ev.r_var, 0.0, True)
    _real("RangeEvent.tx_lag", ev.tx_lag, 0.0, False)
    valid = _per_run("RangeEvent", "valid", ev.valid, B, "b")
    _senders("RangeEvent", ev.sender, valid, B, N)
    z = _per_run("RangeEvent", "z", ev.z, B, "iuf")
    lag = _per_run("RangeEvent", "rx_lag", ev.rx_lag, B, "iuf")
    span = k * dt
    # a measured range is the distance plus N(0, r_var) noise: near zero distance it
    # can be slightly negative, but not by more than the noise can explain
    floor = -_Z_SIGMAS * math.sqrt(float(ev.r_var))
    if valid.dtype is _BOOL and z.dtype is _F64 and lag.dtype is _F64:
        code, bad = _scan_ranges(valid, z, lag, span * (1 + 1e-12) + 1e-12, floor)
    else:
        zbad = np.flatnonzero(valid & ~((z >= floor) & (z < math.inf)))
        lbad = np.flatnonzero(~((lag >= 0.0) & (lag <= span * (1 + 1e-12) + 1e-12)))
        code, bad = (1, int(zbad[0])) if zbad.size else (2, int(lbad[0])) if lbad.size \
            else (0, -1)
    if code == 1:
        raise ValueError(f"RangeEvent.z must be a finite range >= {floor:.3g} m (0 less "
                         f"{_Z_SIGMAS:g} noise stds) where valid, got {float(z[bad])!r}")
    if code == 2:
        raise ValueError(f"RangeEvent.rx_lag must be in [0, index * dt = {span:g}] s (the "
                         f"reception lies inside the block), got {float(lag[bad])!r}")


#: how many range-noise standard deviations a measured range may fall below zero
_Z_SIGMAS = 8.0


def check_gps_event(ev, B: int, N: int, T: int) -> None:
    """``ValueError`` unless a :class:`~estimators.events.GpsEvent` can be true.

    ``mask`` (B, N) bool, ``z`` (B, N, 3) finite where masked, ``R`` a finite
    symmetric positive definite (3, 3) matrix.
    """
    _index("GpsEvent", "index", ev.index, 0, T)
    _real("GpsEvent.time", ev.time, -math.inf, False)
    mask = ev.mask if type(ev.mask) is np.ndarray else np.asarray(ev.mask)
    if mask.shape != (B, N) or mask.dtype.kind != "b":
        raise ValueError(f"GpsEvent.mask must be a ({B}, {N}) bool array, got shape "
                         f"{mask.shape} dtype {mask.dtype}")
    z = ev.z if type(ev.z) is np.ndarray else np.asarray(ev.z)
    if z.shape != (B, N, 3) or z.dtype.kind not in "iuf":
        raise ValueError(f"GpsEvent.z must be a ({B}, {N}, 3) array, got shape {z.shape}")
    R = ev.R if type(ev.R) is np.ndarray else np.asarray(ev.R)
    if R.shape != (3, 3) or R.dtype.kind not in "iuf":
        raise ValueError(f"GpsEvent.R must be a finite symmetric positive definite (3, 3) "
                         f"matrix, got {R!r}")
    if mask.dtype is _BOOL and z.dtype is _F64 and R.dtype is _F64:
        code = _scan_gps(mask, z, R)
    else:
        code = 1 if not np.isfinite(z[mask]).all() else 0 if _spd3(R.tolist()) else 2
    if code == 1:
        raise ValueError("GpsEvent.z must be finite where mask is set")
    if code == 2:
        raise ValueError(f"GpsEvent.R must be a finite symmetric positive definite (3, 3) "
                         f"matrix, got {R!r}")


@njit(cache=True, nogil=True)
def _scan_gps(mask, z, R):
    """1: z not finite where mask; 2: R not finite, symmetric and positive definite."""
    for b in range(mask.shape[0]):
        for v in range(mask.shape[1]):
            if mask[b, v]:
                for i in range(3):
                    if not np.isfinite(z[b, v, i]):
                        return 1
    for i in range(3):
        for j in range(3):
            if not np.isfinite(R[i, j]):
                return 2
    tol = 1e-12 * max(abs(R[0, 0]), abs(R[1, 1]), abs(R[2, 2]), 1e-300)
    if abs(R[0, 1] - R[1, 0]) > tol or abs(R[0, 2] - R[2, 0]) > tol \
            or abs(R[1, 2] - R[2, 1]) > tol:
        return 2
    m2 = R[0, 0] * R[1, 1] - R[0, 1] * R[1, 0]
    m3 = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1])
          - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
          + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))
    if not (R[0, 0] > 0 and m2 > 0 and m3 > 0):
        return 2
    return 0


def _spd3(r: list) -> bool:
    """A finite, symmetric, positive definite 3 x 3 matrix (Sylvester's criterion)."""
    (a, b, c), (d, e, f), (g, h, i) = r
    if not all(math.isfinite(v) for v in (a, b, c, d, e, f, g, h, i)):
        return False
    tol = 1e-12 * max(abs(a), abs(e), abs(i), 1e-300)
    if abs(b - d) > tol or abs(c - g) > tol or abs(f - h) > tol:
        return False
    return a > 0 and a * e - b * d > 0 and a * (e * i - f * h) - b * (d * i - f * g) \
        + c * (d * h - e * g) > 0


def check_events(events, B: int, N: int, T: int, dt: float) -> None:
    """Check every event of a block and their order (sub-steps non-decreasing)."""
    from .events import GpsEvent, RangeEvent, TxEvent

    last = 0
    for ev in events:
        if type(ev) is RangeEvent or isinstance(ev, RangeEvent):
            check_range_event(ev, B, N, T, dt)
        elif isinstance(ev, TxEvent):
            check_tx_event(ev, B, N, T)
        elif isinstance(ev, GpsEvent):
            check_gps_event(ev, B, N, T)
        else:
            raise ValueError(f"events must be TxEvent, RangeEvent or GpsEvent, got "
                             f"{type(ev).__name__}")
        if ev.index < last:
            raise ValueError(f"events must be in time order: {type(ev).__name__}.index "
                             f"{ev.index} comes after sub-step {last}")
        last = ev.index
