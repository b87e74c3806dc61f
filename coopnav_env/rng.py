"""Per-run random streams: a run's draws depend on its seed alone.

Every run ``b`` of a batch owns one :class:`numpy.random.Generator` per
*purpose* (initial poses, odometry noise, range noise, ...), all spawned from
that run's :class:`numpy.random.SeedSequence`. Draws are made per run, so the
numbers a run sees never depend on the batch size or on which other runs share
the batch. To keep the per-run Python overhead small, draws are made in chunks
and buffered (:class:`StreamBank`); since a generator's output does not depend
on how a sequence of draws is split into calls, chunking changes nothing.

Streams are drawn whether or not the value is used (a silent slot still draws
its range noise), so two policies evaluated on the same seed see the same
noise: common random numbers for paired comparisons.

**Episode keys.** A policy may key draws of its own by episode (a planner's imagined
futures, Fig. 8's random picks) with :func:`episode_keys`: an opaque value derived from
the episode's sequence in a domain of its own, from which the episode's streams cannot
be recreated. :class:`KeyedDraws` turns (key, counter) pairs into generators cheaply,
and :class:`DrawBuffer` hands pre-drawn numbers to a World in place of its streams.

Large refills are split over threads (numpy's generators release the GIL while
they fill an array): each run's generator is still used by one thread, in
order, so the numbers are the same for any thread count
(:mod:`coopnav_kernels`); small refills stay serial.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from coopnav_kernels import run_split
from estimators.validation import integer, one_of

#: stream purposes; a stream's index is part of its seed, so new purposes are only ever
#: appended (every existing stream keeps its numbers)
STREAMS = ("init", "odometry", "range", "channel", "gps", "schedule", "bias", "current")
#: the spawn-key entry of the episode keys: a domain of its own, far from the stream indices
EPISODE_KEY_DOMAIN = 0x6B6579  # "key"


def run_seeds(seed: int, runs: int, offset: int = 0) -> list[np.random.SeedSequence]:
    """The seed sequences of runs ``offset .. offset+runs-1`` of experiment ``seed``.

    Run ``b``'s sequence is ``SeedSequence(seed, spawn_key=(b,))``: it depends on
    ``(seed, b)`` only, so a run can be recomputed alone or in any batch.
    """
    integer("seed", seed, 0)
    return [np.random.SeedSequence(int(seed), spawn_key=(offset + b,)) for b in range(runs)]


def as_seed_sequences(seeds: int | Sequence[int | np.random.SeedSequence],
                      batch: int | None = None) -> list[np.random.SeedSequence]:
    """Normalise ``seeds`` (one int with ``batch``, or one seed per run)."""
    if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
        return run_seeds(int(seeds), 1 if batch is None else batch)
    out = []
    for s in seeds:
        if isinstance(s, np.random.SeedSequence):
            out.append(s)
        elif isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s >= 0:
            out.append(np.random.SeedSequence(int(s)))
        else:
            raise ValueError(f"seeds must be non-negative integers or SeedSequences, got {s!r}")
    if batch is not None and len(out) != batch:
        raise ValueError(f"seeds must have one entry per run (batch={batch}), got {len(out)}")
    if not out:
        raise ValueError("seeds must not be empty")
    return out


def _fill(gens, buf: np.ndarray, r: int, size: int, normal: bool, dt, lo: int, hi: int) -> None:
    for b in range(lo, hi):  # fill in place: no per-run temporaries
        if normal:
            gens[b].standard_normal(out=buf[b, r:size], dtype=dt)
        else:
            gens[b].random(out=buf[b, r:size], dtype=dt)


class StreamBank:
    """Buffered per-run draws for one purpose.

    ``take(n)`` returns an array ``(B, n, *shape)`` of the next ``n`` draws of
    every run; ``kind`` is ``"normal"`` or ``"uniform"``. Internally each run
    draws ``chunk`` items at a time. The returned array is a view of the bank's
    buffer, valid until the bank refills twice (two buffers alternate, so that
    refills write into memory already mapped): use it right away or copy it.
    """

    def __init__(self, gens, shape: tuple[int, ...], kind: str, chunk: int = 64,
                 dtype=np.float64, batch: int | None = None):
        # ``gens``: the per-run generators, or (mapping, name) to look them up on first refill
        self._gens = gens
        self.shape = tuple(shape)
        self.kind = kind
        self.chunk = max(1, int(chunk))
        self.dtype = np.dtype(dtype)
        B = len(gens) if batch is None else int(batch)
        self._buf = np.empty((B, 0, *self.shape), self.dtype)
        self._spare: np.ndarray | None = None
        self._end = 0  # valid draws in _buf[:, :_end]
        self._pos = 0

    @property
    def gens(self) -> list[np.random.Generator]:
        if isinstance(self._gens, tuple):
            mapping, name = self._gens
            self._gens = mapping[name]
        return self._gens

    def _refill(self, need: int) -> None:
        n = max(self.chunk, need)
        r = self._end - self._pos
        size = r + n
        buf = self._spare
        if buf is None or buf.shape[1] < size:
            buf = np.empty((self._buf.shape[0], size, *self.shape), self.dtype)
        buf[:, :r] = self._buf[:, self._pos:self._end]
        normal = self.kind == "normal"
        gens = self.gens
        draws = len(gens) * n * max(1, int(np.prod(self.shape)))  # ~2 flops' time each
        run_split(lambda lo, hi: _fill(gens, buf, r, size, normal, self.dtype, lo, hi),
                  len(gens), 2 * draws)
        self._spare = self._buf
        self._buf = buf
        self._end = size
        self._pos = 0

    def take(self, n: int) -> np.ndarray:
        if self._end - self._pos < n:
            self._refill(n - (self._end - self._pos))
        out = self._buf[:, self._pos:self._pos + n]
        self._pos += n
        return out


class _LazyGens(dict):
    """{stream name: per-run generators}, each list built on first use (streams a
    scenario never draws from, e.g. the schedule under external control, cost nothing)."""

    def __init__(self, seeds: list[np.random.SeedSequence]):
        super().__init__()
        self._seeds = seeds

    def __missing__(self, name: str) -> list[np.random.Generator]:
        i = STREAMS.index(name)
        # children derived from (entropy, spawn_key) without mutating the parent
        # (SeedSequence.spawn would advance its counter: a second World or reset()
        # from the same object would then draw different numbers)
        gens = [np.random.Generator(np.random.PCG64(
            np.random.SeedSequence(s.entropy, spawn_key=(*s.spawn_key, i), pool_size=s.pool_size)))
            for s in self._seeds]
        self[name] = gens
        return gens


class RunStreams:
    """One generator per (run, purpose), created when the purpose is first drawn from."""

    def __init__(self, seeds: Sequence[np.random.SeedSequence]):
        self.seeds = list(seeds)
        self.gens: dict[str, list[np.random.Generator]] = _LazyGens(self.seeds)

    @property
    def batch(self) -> int:
        return len(self.seeds)

    def bank(self, name: str, shape: tuple[int, ...], kind: str, chunk: int,
             dtype=np.float64) -> StreamBank:
        one_of("stream", name, STREAMS, quote=False)
        return StreamBank((self.gens, name), shape, kind, chunk, dtype, batch=self.batch)

    def normal(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """One unbuffered draw per run: array (B, *shape)."""
        return np.stack([g.standard_normal(shape) for g in self.gens[name]])

    def uniform(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        return np.stack([g.random(shape) for g in self.gens[name]])


def episode_keys(seeds: Sequence[np.random.SeedSequence]) -> np.ndarray:
    """(B, 2) uint64: each episode's opaque key.

    ``SeedSequence(entropy, spawn_key=(*spawn_key, EPISODE_KEY_DOMAIN))`` hashed to two
    words: it depends on the episode's sequence alone (copy b of a batch equals a single
    env on the same seed), and since the hash cannot be inverted, a policy keying its own
    draws with it cannot recreate the episode's streams (its future noise).
    """
    return np.array([np.random.SeedSequence(
        s.entropy, spawn_key=(*s.spawn_key, EPISODE_KEY_DOMAIN), pool_size=s.pool_size
    ).generate_state(2, np.uint64) for s in seeds], np.uint64).reshape(len(seeds), 2)


class KeyedDraws:
    """Counter-based generators: :meth:`at` ``(key, counter)`` returns a generator on the
    Philox stream of that key (2 uint64) from that counter (4 uint64).

    Streams whose counters differ in words 1..3 never overlap (a stream advances word 0,
    by one per 4 draws). Setting the state of one Philox generator takes a few us,
    against 30-50 us to build a seeded generator, so a planner can afford one stream
    per (episode, slot, sample) and decision. The returned generator is shared: use it
    before the next call of :meth:`at`.
    """

    def __init__(self) -> None:
        self._bits = np.random.Philox(key=0)
        self._gen = np.random.Generator(self._bits)
        self._buffer = np.zeros(4, np.uint64)

    @staticmethod
    def key(*words: int) -> np.ndarray:
        """(2,) uint64: a Philox key hashed from non-negative integers (any size)."""
        return np.random.SeedSequence([int(w) for w in words]).generate_state(2, np.uint64)

    @staticmethod
    def episode_key(seed: int, episode_key: np.ndarray) -> np.ndarray:
        """(2,) uint64, read-only: :meth:`key` of a policy's ``seed`` and the two words of a
        view's episode key, cached (the last 4,096 episodes): a policy's streams per episode."""
        return _cached_key(int(seed), int(episode_key[0]), int(episode_key[1]))

    def at(self, key: np.ndarray, counter: Sequence[int]) -> np.random.Generator:
        self._bits.state = {"bit_generator": "Philox",
                            "state": {"counter": np.asarray(counter, np.uint64),
                                      "key": np.asarray(key, np.uint64)},
                            "buffer": self._buffer, "buffer_pos": 4, "has_uint32": 0,
                            "uinteger": 0}
        return self._gen


@functools.lru_cache(maxsize=4096)
def _cached_key(*words: int) -> np.ndarray:
    key = KeyedDraws.key(*words)
    key.setflags(write=False)
    return key


class DrawBuffer:
    """Pre-drawn numbers in place of a :class:`StreamBank`: ``take(n)`` returns the next
    ``n`` draws (B, n, *shape) of every run.

    ``draws`` (G, L, *shape) holds ``L`` draws of ``G`` groups; run ``b`` reads group
    ``rows[b]`` (default: run b reads group b). Runs of one group see the same numbers:
    common random numbers for candidates compared on equal futures.
    """

    def __init__(self, draws: np.ndarray, rows: np.ndarray | None = None) -> None:
        self.draws = draws
        self.rows = None if rows is None else np.asarray(rows, np.int64)
        self._pos = 0

    @property
    def batch(self) -> int:
        return self.draws.shape[0] if self.rows is None else len(self.rows)

    def take(self, n: int, expand: bool = True) -> np.ndarray:
        """The next ``n`` draws of every run (B, n, *shape); ``expand=False``: of every
        group (G, n, *shape)."""
        end = self._pos + n
        if end > self.draws.shape[1]:
            raise RuntimeError(f"DrawBuffer holds {self.draws.shape[1]} draws, "
                               f"{end} were asked for")
        part = self.draws[:, self._pos:end]
        self._pos = end
        return part if self.rows is None or not expand else part[self.rows]
