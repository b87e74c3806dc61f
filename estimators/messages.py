"""Acoustic message payloads: explicit byte layouts, quantization, accounting.

Every message an estimator sends over the modem is declared as a
:class:`MessageLayout`, a list of typed fields. ``encode`` packs a batch of
messages into real bytes (uint8 array (B, size)), ``decode`` unpacks them; the
channel always counts ``size`` bytes per message and refuses (or drops) layouts
larger than the frame (32 bytes for the WHOI Micro-Modem FSK frame).

Field kinds and their quantization
----------------------------------
=========  =====  =============================================================
kind       bytes  encoding
=========  =====  =============================================================
``id``     1      uint8 vehicle index
``time``   2      uint16, 0.1 s units modulo 6553.6 s
``flags``  1      uint8 bit field
``pos``    3      int24, 1 cm (range +-83.9 km): one coordinate (x or y)
``angle``  2      uint16, 2 pi / 65536 rad
``vec2``   6      two int24 at 1 cm (e.g. the 2 Jacobian parameters)
``cov3``   9      3x3 pose covariance as 3 float16 standard deviations (rounded
                  up) + 3 int8 correlations (rounded toward zero, ``|rho| <= 0.99``)
``cov2``   5      2x2 covariance (e.g. of the odometry biases) as 2 float16
                  standard deviations (rounded up) + 1 int8 correlation
``f16``    2      IEEE half float
``f32``    4      IEEE single float
=========  =====  =============================================================

Quantization error is accounted for: a decoded ``cov3`` is inflated by the
variance of the rounding of the position (``(0.01 m)^2/12`` per axis) and angle
(``(2 pi/65536)^2/12``) fields it describes, and the correlation rounding keeps
the matrix positive semi-definite. With quantization off (``quantize=False``),
the values pass through exactly but the bytes are still counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from .models import f64

__all__ = ["MessageLayout", "FIELD_BYTES", "POS_RES", "ANGLE_RES", "roundtrip_kernel"]

FIELD_BYTES = {"id": 1, "time": 2, "flags": 1, "pos": 3, "angle": 2, "vec2": 6, "cov3": 9,
               "cov2": 5, "f16": 2, "f32": 4}
POS_RES = 0.01
ANGLE_RES = 2 * np.pi / 65536
_INT24_MAX = 2**23 - 1
POS_QVAR = POS_RES**2 / 12.0
ANGLE_QVAR = ANGLE_RES**2 / 12.0


#: every float16 value, indexed by its bit pattern (decoding), and the finite
#: non-negative ones in increasing order (bits 0x0000 .. 0x7BFF, then 0x7C00 = inf)
_HALF = np.arange(65536, dtype=np.uint16).view(np.float16).astype(np.float64)
_HALF_POS = _HALF[:0x7C01].copy()


@njit(cache=True)
def _put_be(out, b, off, q, nbytes):
    """Write the low ``nbytes`` bytes of integer q, big-endian, at out[b, off:]."""
    for i in range(nbytes):
        out[b, off + i] = (q >> (8 * (nbytes - 1 - i))) & 0xFF


@njit(cache=True)
def _get_be(data, b, off, nbytes):
    q = 0
    for i in range(nbytes):
        q = (q << 8) | np.int64(data[b, off + i])
    return q


@njit(cache=True)
def _encode_scalars_kernel(values, kinds, offs, res, out):
    """Fields of one value per run, field f = ``values[f]`` (F, B) at byte ``offs[f]``:
    kind 0 id/flags (uint8), 1 time (uint16, 0.1 s modulo), 2 pos (int24 at ``res``),
    3 angle (uint16, 2 pi / 65536), all big-endian. Returns (field, run) of the first
    value outside the int24 range (or not finite), (-1, -1) if none."""
    for f in range(values.shape[0]):
        v = values[f]
        kind = kinds[f]
        off = offs[f]
        # (a byte count known only at run time: one specialization of _put_be, not one per
        # literal count, which is a compile on every first run)
        nbytes = 3 if kind == 2 else 2
        for b in range(v.shape[0]):
            if kind == 0:
                out[b, off] = np.int64(v[b]) & 0xFF
            elif kind == 1:
                _put_be(out, b, off, np.int64(np.rint(v[b] / 0.1)) % 65536, nbytes)
            elif kind == 2:
                q = np.rint(v[b] / res)
                if not (abs(q) <= _INT24_MAX):  # also catches NaN and inf
                    return f, b
                _put_be(out, b, off, np.int64(q) & 0xFFFFFF, nbytes)
            else:
                a = np.rint((v[b] % (2 * math.pi)) / ANGLE_RES)
                _put_be(out, b, off, np.int64(a) % 65536, nbytes)
    return -1, -1


@njit(cache=True)
def _decode_scalars_kernel(data, kinds, offs, res, out):
    """Inverse of :func:`_encode_scalars_kernel` into float64 ``out`` (F, B)."""
    for f in range(kinds.shape[0]):
        kind = kinds[f]
        off = offs[f]
        nbytes = 3 if kind == 2 else 2  # (at run time: see _encode_scalars_kernel)
        for b in range(data.shape[0]):
            if kind == 0:
                out[f, b] = data[b, off]
            elif kind == 1:
                out[f, b] = _get_be(data, b, off, nbytes) * 0.1
            elif kind == 2:
                q = _get_be(data, b, off, nbytes)
                if q >= 2 ** 23:
                    q -= 2 ** 24
                out[f, b] = q * res
            else:
                out[f, b] = _get_be(data, b, off, nbytes) * ANGLE_RES


@njit(cache=True)
def _half_ceil(x, half_pos):
    """Bit pattern of the smallest float16 >= x (x >= 0): binary search in ``half_pos``."""
    lo, hi = 0, half_pos.shape[0] - 1  # half_pos[hi] = inf >= x
    while lo < hi:
        mid = (lo + hi) // 2
        if half_pos[mid] >= x:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _encode_cov_kernel(P, half_pos, out, off):
    """cov3 (P (B, 3, 3)) or cov2 (P (B, 2, 2)): the float16 standard deviations rounded up,
    then the int8 correlations (0, 1), (0, 2), (1, 2) rounded toward zero (|rho| <= 0.99:
    a decoded cov2 is positive definite). Returns False if a standard deviation exceeds
    float16."""
    d = P.shape[1]
    sd = np.empty(d)
    for b in range(P.shape[0]):
        for i in range(d):
            sd[i] = math.sqrt(max(P[b, i, i], 0.0))
            if not sd[i] <= 65504.0:  # also NaN
                return False
            h = _half_ceil(sd[i], half_pos)
            out[b, off + 2 * i] = h & 0xFF  # little-endian float16
            out[b, off + 2 * i + 1] = h >> 8
        q = off + 2 * d
        for i in range(d):
            for j in range(i + 1, d):
                rho = P[b, i, j] / max(sd[i] * sd[j], 1e-300)
                rho = min(max(rho, -0.99), 0.99)
                out[b, q] = np.int64(rho * 127) & 0xFF  # toward zero
                q += 1
    return True


@njit(cache=True)
def _decode_cov_kernel(data, off, half, pos_qvar, angle_qvar, out, sd_out, need):
    """Inverse of :func:`_encode_cov_kernel`, inflated by the quantization variances.

    Returns the number of runs whose correlation matrix may need a diagonal load (det(C) <=
    9e-6: ``need[b]``); for those, ``out[b]`` holds the correlations C and ``sd_out[b]`` the
    standard deviations, to be finished by :func:`_finish_cov` (an eigenvalue, kept out of
    numba: compiling LAPACK's costs every first run seconds, for a case that is rare)."""
    sd = np.empty(3)
    C = np.empty((3, 3))
    pending = 0
    for b in range(data.shape[0]):
        for i in range(3):
            sd[i] = half[np.int64(data[b, off + 2 * i]) | (np.int64(data[b, off + 2 * i + 1]) << 8)]
            sd_out[b, i] = sd[i]
        for i in range(3):
            C[i, i] = 1.0
        for q, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
            r8 = np.int64(data[b, off + 6 + q])
            r = (r8 - 256 if r8 >= 128 else r8) / 127.0
            C[i, j] = r
            C[j, i] = r
        # correlation rounding can leave a slightly indefinite matrix: load the diagonal.
        # The smallest eigenvalue is >= det(C) / 9 (the others are <= 3), so only
        # matrices with det(C) <= 9e-6 can need loading.
        r01, r02, r12 = C[0, 1], C[0, 2], C[1, 2]
        det = 1.0 - r01 * r01 - r02 * r02 - r12 * r12 + 2.0 * r01 * r02 * r12
        need[b] = det <= 9e-6
        if need[b]:
            pending += 1
            for i in range(3):
                for j in range(3):
                    out[b, i, j] = C[i, j]
            continue
        for i in range(3):
            for j in range(3):
                out[b, i, j] = C[i, j] * sd[i] * sd[j]
        out[b, 0, 0] += pos_qvar
        out[b, 1, 1] += pos_qvar
        out[b, 2, 2] += angle_qvar
    return pending


def _finish_cov(out: np.ndarray, sd: np.ndarray, need: np.ndarray, pos_qvar: float,
                angle_qvar: float) -> None:
    """The runs :func:`_decode_cov_kernel` left as correlations (``need``): load the diagonal
    up to a smallest eigenvalue of 1e-6, scale by the standard deviations and add the
    quantization variances, with the kernel's operations (in place)."""
    C = out
    for b in np.flatnonzero(need):
        # correlation rounding can leave a slightly indefinite matrix: load the diagonal
        load = max(0.0, 1e-6 - float(np.linalg.eigvalsh(C[b])[0]))
        for i in range(3):
            C[b, i, i] += load
        for i in range(3):
            for j in range(3):
                C[b, i, j] = C[b, i, j] * sd[b, i] * sd[b, j]
        C[b, 0, 0] += pos_qvar
        C[b, 1, 1] += pos_qvar
        C[b, 2, 2] += angle_qvar


@njit(cache=True)
def _decode_cov2_kernel(data, off, half, out):
    """Inverse of :func:`_encode_cov_kernel` for cov2."""
    for b in range(data.shape[0]):
        s0 = half[np.int64(data[b, off]) | (np.int64(data[b, off + 1]) << 8)]
        s1 = half[np.int64(data[b, off + 2]) | (np.int64(data[b, off + 3]) << 8)]
        r8 = np.int64(data[b, off + 4])
        r = (r8 - 256 if r8 >= 128 else r8) / 127.0
        out[b, 0, 0] = s0 * s0
        out[b, 1, 1] = s1 * s1
        out[b, 0, 1] = r * s0 * s1
        out[b, 1, 0] = r * s0 * s1


@njit(cache=True)
def roundtrip_kernel(values, kinds, offs, cov_off, half_pos, half, cov, data, vals_out,
                     cov_out, sd, need):
    """``decode(encode(.))`` of a layout's scalar columns ``values`` (F, B) and of its one
    cov3 field ``cov`` (B, 3, 3) at byte ``cov_off`` (-1: none), through the bytes ``data``
    (B, size), in one call: the kernels of :meth:`MessageLayout.encode` and
    :meth:`MessageLayout.decode` in their order. Returns -1 if a value cannot be encoded
    (the caller lets ``encode`` name it), else the number of runs :func:`_finish_cov` must
    finish."""
    f, _ = _encode_scalars_kernel(values, kinds, offs, POS_RES, data)
    if f >= 0 or (cov_off >= 0 and not _encode_cov_kernel(cov, half_pos, data, cov_off)):
        return -1
    _decode_scalars_kernel(data, kinds, offs, POS_RES, vals_out)
    if cov_off < 0:
        return 0
    return _decode_cov_kernel(data, cov_off, half, POS_QVAR, ANGLE_QVAR, cov_out, sd, need)


_SCALAR_KINDS = {"id": 0, "flags": 0, "time": 1, "pos": 2, "angle": 3}


@dataclass(frozen=True)
class MessageLayout:
    """A named, ordered list of ``(field, kind)``; ``size`` is its length in bytes."""

    name: str
    fields: tuple[tuple[str, str], ...]

    def __post_init__(self) -> None:
        for fname, kind in self.fields:
            if kind not in FIELD_BYTES:
                raise ValueError(f"message {self.name!r} field {fname!r}: kind must be one of "
                                 f"{', '.join(FIELD_BYTES)}, got {kind!r}")

    @cached_property
    def names(self) -> frozenset[str]:
        """The field names."""
        return frozenset(f for f, _ in self.fields)

    @cached_property
    def size(self) -> int:
        """Length of the encoded message in bytes."""
        return sum(FIELD_BYTES[k] for _, k in self.fields)

    def describe(self) -> str:
        """A human-readable byte map, e.g. for the README and ``--help``."""
        rows, off = [], 0
        for fname, kind in self.fields:
            n = FIELD_BYTES[kind]
            rows.append(f"  bytes {off:2d}-{off + n - 1:2d}  {fname:<12s} {kind}")
            off += n
        return f"{self.name}: {off} bytes\n" + "\n".join(rows)

    # ------------------------------------------------------------------
    @cached_property
    def _plan(self):
        """Byte offsets per field, and the scalar columns (field, component, kind code,
        offset) encoded together by one kernel (vec2 = two int24 columns)."""
        offsets, cols, off = [], [], 0
        for fname, kind in self.fields:
            offsets.append(off)
            if kind in _SCALAR_KINDS:
                cols.append((fname, None, _SCALAR_KINDS[kind], off))
            elif kind == "vec2":
                cols += [(fname, 0, 2, off), (fname, 1, 2, off + 3)]
            off += FIELD_BYTES[kind]
        kinds = np.array([c[2] for c in cols], np.int64)
        offs = np.array([c[3] for c in cols], np.int64)
        return tuple(offsets), tuple(cols), kinds, offs

    @cached_property
    def _others(self) -> tuple[tuple[str, str, int], ...]:
        """(field, kind, offset) of the fields not in the scalar kernel (cov3, cov2, f16,
        f32)."""
        offsets = self._plan[0]
        return tuple((f, k, o) for (f, k), o in zip(self.fields, offsets)
                     if k not in _SCALAR_KINDS and k != "vec2")

    def encode(self, msg: dict[str, np.ndarray]) -> np.ndarray:
        """Pack a batch of messages into bytes: uint8 array (B, size)."""
        offsets, cols, kinds, offs = self._plan
        if not self.names <= msg.keys():
            fname = next(f for f, _ in self.fields if f not in msg)
            raise ValueError(f"message {self.name!r} is missing field {fname!r}")
        if not self.fields:
            raise ValueError(f"message {self.name!r} has no fields")
        B = np.shape(msg[self.fields[0][0]])[0]
        out = np.empty((B, self.size), np.uint8)
        if cols:
            values = np.empty((len(cols), B))
            for i, (fname, comp, _, _) in enumerate(cols):
                v = msg[fname]
                values[i] = v if comp is None else np.asarray(v)[:, comp]
            f, b = _encode_scalars_kernel(values, kinds, offs, POS_RES, out)
            if f >= 0:
                fname, comp = cols[f][0], cols[f][1]
                bad = np.asarray(msg[fname])[b] if comp is None else np.asarray(msg[fname])[b, comp]
                raise ValueError(f"message field {fname!r} must be finite and within "
                                 f"+-{_INT24_MAX * POS_RES:g} m, got {bad!r}")
        for fname, kind, off in self._others:
            if kind in ("cov3", "cov2"):
                P, d = f64(msg[fname]), 3 if kind == "cov3" else 2
                if P.shape != (B, d, d) or not _encode_cov_kernel(P, _HALF_POS, out, off):
                    raise ValueError(f"message field {fname!r} of kind {kind!r} must be "
                                     f"(B, {d}, {d}) with standard deviations below 65504 "
                                     f"(float16), got shape {P.shape} or a larger or "
                                     "non-finite value")
            elif kind in ("f16", "f32"):
                v = np.asarray(msg[fname])
                out[:, off:off + FIELD_BYTES[kind]] = \
                    v.astype("<f2" if kind == "f16" else "<f4")[:, None].view(np.uint8)
        return out

    def from_columns(self, vals: np.ndarray, others: dict[str, np.ndarray]
                     ) -> dict[str, np.ndarray]:
        """The message of scalar columns ``vals`` (F, B) (:meth:`sources`; ids and flags as
        int64, a vec2 as (B, 2)) and the other fields ``others``, in field order."""
        out: dict[str, np.ndarray] = {}
        for fname, how, c in self._recipe:
            out[fname] = vals[c] if how == 0 else vals[c].astype(np.int64) if how == 1 else \
                vals[c:c + 2].T if how == 2 else others[fname]
        return out

    @cached_property
    def _recipe(self) -> tuple[tuple[str, int, int], ...]:
        """Per field: (name, 0 a float column / 1 an integer one / 2 a vec2 / 3 other, its
        first column)."""
        out, c = [], 0
        for fname, kind in self.fields:
            how = 0 if kind in ("time", "pos", "angle") else 1 if kind in ("id", "flags") else \
                2 if kind == "vec2" else 3
            out.append((fname, how, c))
            c += 1 if how < 2 else 2 if how == 2 else 0
        return tuple(out)

    def sources(self, names: tuple, filler: str) -> np.ndarray:
        """For a kernel (``filler``, named in the error) that fills the scalar columns (F, B)
        (one per scalar field, two per vec2, in field order) from ``names`` (field names, or
        (name, component) for a vec2): column c's index in ``names``. ``ValueError`` if a
        column is not among them."""
        hit = self._sources.get(names)
        if hit is None:
            keys = [f if comp is None else (f, comp) for f, comp, _, _ in self._plan[1]]
            missing = [k for k in keys if k not in names]
            if missing:
                raise ValueError(f"{filler}: message {self.name!r} has fields it does not fill: "
                                 f"{missing} (it fills {', '.join(map(str, names))})")
            hit = self._sources[names] = np.array([names.index(k) for k in keys], np.int64)
        return hit

    @cached_property
    def _sources(self) -> dict[tuple, np.ndarray]:
        return {}

    def decode(self, data: np.ndarray) -> dict[str, np.ndarray]:
        """Unpack bytes (B, size) into float arrays (cov3 with quantization accounted)."""
        if data.ndim != 2 or data.shape[1] != self.size:
            raise ValueError(f"message {self.name!r}: expected bytes of shape (B, {self.size}), "
                             f"got {data.shape}")
        data = np.ascontiguousarray(data, dtype=np.uint8)
        B = data.shape[0]
        offsets, cols, kinds, offs = self._plan
        vals = np.empty((len(cols), B))
        if cols:
            _decode_scalars_kernel(data, kinds, offs, POS_RES, vals)
        others: dict[str, np.ndarray] = {}
        for fname, kind, off in self._others:
            if kind == "cov3":
                P, sd, need = self.roundtrip_buffers(B)[2:]
                if _decode_cov_kernel(data, off, _HALF, POS_QVAR, ANGLE_QVAR, P, sd, need):
                    _finish_cov(P, sd, need, POS_QVAR, ANGLE_QVAR)
                others[fname] = P
            elif kind == "cov2":
                P = np.empty((B, 2, 2))
                _decode_cov2_kernel(data, off, _HALF, P)
                others[fname] = P
            else:
                n = FIELD_BYTES[kind]
                dt = "<f2" if kind == "f16" else "<f4"
                others[fname] = data[:, off:off + n].copy().view(dt)[:, 0].astype(float)
        return self.from_columns(vals, others)

    def roundtrip(self, msg: dict[str, np.ndarray], quantize: bool = True) -> dict[str, np.ndarray]:
        """What the receiver gets: ``decode(encode(msg))``, or ``msg`` itself unquantized."""
        if not quantize:
            return {k: np.array(v, dtype=float, copy=True) for k, v in msg.items()}
        return self.decode(self.encode(msg))

    @cached_property
    def kernel_plan(self) -> tuple:
        """:func:`roundtrip_kernel`'s arguments after ``values`` (kinds, byte offsets, the
        cov3 field's offset or -1, then, after ``cov``, :meth:`roundtrip_buffers`): a layout
        of scalars and at most one cov3 (else ``ValueError``)."""
        others = self._others
        if len(others) > 1 or any(k != "cov3" for _, k, _ in others):
            raise ValueError(f"message {self.name!r}: only scalar fields and at most one cov3 "
                             "have a round-trip kernel")
        _, _, kinds, offs = self._plan
        return kinds, offs, others[0][2] if others else -1, _HALF_POS, _HALF

    def roundtrip_buffers(self, B: int) -> tuple[np.ndarray, ...]:
        """The outputs of :func:`roundtrip_kernel` for B messages: bytes, decoded columns,
        the decoded cov3 and its work arrays."""
        return (np.empty((B, self.size), np.uint8), np.empty((len(self._plan[1]), B)),
                np.empty((B, 3, 3)), np.empty((B, 3)), np.empty(B, bool))

    @staticmethod
    def finish_cov(pending: int, P: np.ndarray, sd: np.ndarray, need: np.ndarray) -> None:
        """After :func:`roundtrip_kernel` returned ``pending`` > 0: the decoded covariances
        that need a diagonal load (in place)."""
        if pending > 0:
            _finish_cov(P, sd, need, POS_QVAR, ANGLE_QVAR)
