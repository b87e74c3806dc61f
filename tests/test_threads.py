"""Splitting batch loops over threads changes no number (coopnav_kernels)."""

from __future__ import annotations

import os

import numpy as np
import pytest

import coopnav_env.world as world_mod
import coopnav_kernels as threads
from coopnav_env import preset, run_monte_carlo
from coopnav_env.vector_env import CoopNavVectorEnv
from estimators import available


@pytest.fixture(params=["twins", "pool"])
def always_split(monkeypatch, request):
    """Every batch loop is split, however small: kernels with a parallel twin through
    numba's threads ("twins"), or every loop through the thread pool ("pool")."""
    monkeypatch.setattr(threads, "MIN_WORK", 0)
    monkeypatch.setattr(threads, "PAR_MIN_WORK", 0)
    # twins compiled even where numba's cache is cold, or never run
    threads.set_twin_mode("never" if request.param == "pool" else "always")
    yield request.param
    threads.set_threads(None)
    threads.set_twin_mode(None)


def _table1(n_threads: int):
    threads.set_threads(n_threads)
    cfg = preset("paper_table1", duration=60.0)
    return run_monte_carlo(cfg, available(), runs=7, seed=3, progress=False)


def test_monte_carlo_is_bit_identical_for_any_thread_count(always_split):
    one, two, three = _table1(1), _table1(2), _table1(3)
    for name in one.names:
        assert np.array_equal(one.err[name], two.err[name]), name
        assert np.array_equal(one.err[name], three.err[name]), name
        assert np.array_equal(one.nees[name], two.nees[name]), name


def _episode(n_threads: int):
    threads.set_threads(n_threads)
    env = CoopNavVectorEnv(num_envs=5, estimator="alg2")
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(0)
    out = [obs]
    for _ in range(30):
        a = np.concatenate([rng.integers(0, 4, (5, 1)), rng.integers(0, 2, (5, 3))], 1)
        obs, rew, term, trunc, _ = env.step(a)
        out += [obs, rew]
    return out


def test_vector_env_is_bit_identical_for_any_thread_count(always_split):
    a, b = _episode(1), _episode(2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_every_declared_twin_runs(always_split):
    """The two scenarios above run every batch kernel through its generated twin (so the
    bit-identity they check covers each layout)."""
    if always_split != "twins" or not threads.twins_ready():
        pytest.skip("twins only (numba's TBB layer)")
    _episode(2), _table1(2)
    assert len(threads._TWINS) >= 11
    assert all(twin.signatures for twin in threads._TWINS.values())


def test_thread_count_is_validated(monkeypatch):
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="threads must be a positive integer"):
            threads.set_threads(bad)
    threads.set_threads(None)
    monkeypatch.setenv("COOPNAV_THREADS", "zero")
    with pytest.raises(ValueError, match="COOPNAV_THREADS must be a positive integer"):
        threads.get_threads()
    threads.set_threads(None)
    with pytest.raises(ValueError, match="COOPNAV_THREADS"):
        world_mod.World(preset("paper_table1"), seeds=0, batch=1)  # checked on creation
    for good in ("1", "3"):  # the smallest count is valid
        monkeypatch.setenv("COOPNAV_THREADS", good)
        threads.set_threads(None)
        assert threads.get_threads() == int(good)
    monkeypatch.setenv("COOPNAV_THREADS", "0")
    threads.set_threads(None)
    with pytest.raises(ValueError, match="COOPNAV_THREADS must be a positive integer"):
        threads.get_threads()
    monkeypatch.delenv("COOPNAV_THREADS")
    threads.set_threads(None)
    monkeypatch.setenv("COOPNAV_THREADS", "3")
    assert threads.get_threads() == 3


def _fork_episode(_=None):
    return [x.tolist() for x in _episode(2)[-4:]]


def test_forked_child_gives_the_same_numbers(monkeypatch):
    # a forked child splits as its parent did, with the same numbers (numba's OpenMP layer
    # would abort it: "fork() called from a process already using GNU OpenMP"; TBB does not)
    import multiprocessing as mp

    monkeypatch.setattr(threads, "PAR_MIN_WORK", 0)
    monkeypatch.setattr(threads, "MIN_WORK", 0)
    threads.set_twin_mode("always")
    try:
        parent = _fork_episode()  # launches the parallel twins here
        with mp.get_context("fork").Pool(1) as pool:
            child = pool.apply_async(_fork_episode).get(timeout=60)
    finally:
        threads.set_threads(None)
        threads.set_twin_mode(None)
    assert child == parent


_LAYER_SCRIPT = """
import os

import numpy as np
from coopnav_env.vector_env import CoopNavVectorEnv
import coopnav_kernels as threads
env = CoopNavVectorEnv(num_envs=64, estimator="alg2")
obs, _ = env.reset(seed=5)
a = np.zeros((64, 4), np.int64)
a[:, 0] = 1
for _ in range(3):
    obs, *_ = env.step(a)
import numba
try:
    layer = numba.threading_layer()
except ValueError:  # no layer started
    layer = "none"
print(threads.twins_ready(), layer, repr(float(obs.sum())))
"""


def _layer_run(env_extra):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", _LAYER_SCRIPT], env=env, check=True,
                         capture_output=True, text=True, timeout=300).stdout.split()
    return out[0] == "True", out[1], out[2]


def test_numba_openmp_layer_is_never_started():
    # numba's OpenMP layer shares torch's OpenMP runtime and slows torch's ops ~100x once
    # it started first: coopnav's parallel kernels run on TBB, or not at all
    twins, layer, obs = _layer_run({})
    assert layer != "omp"
    assert twins == (layer == "tbb")
    # another layer chosen by the user: the thread pool splits instead, same numbers
    twins_u, layer_u, obs_u = _layer_run({"NUMBA_THREADING_LAYER": "omp"})
    assert not twins_u and layer_u == "none"
    assert obs_u == obs


def test_cold_twins_wait_for_a_long_run(monkeypatch):
    """A twin neither compiled nor cached runs on the pool until its kernel has spent
    TWIN_AFTER_SECONDS there (short commands skip its 1-3 s compile); results agree."""
    from estimators.window_kernels import window_kernel as declared

    monkeypatch.setattr(threads, "_on_disk", lambda d: False)
    monkeypatch.setattr(threads, "MIN_WORK", 0)
    _window_kernel, twin = declared.kernel, declared.twin
    assert threads._TWINS[_window_kernel] is twin
    monkeypatch.setattr(twin, "overloads", {})  # as in a fresh process
    threads.set_twin_mode("auto")
    try:
        assert not threads._twin_warm(_window_kernel, twin)
        threads._pool_seconds[_window_kernel] = threads.TWIN_AFTER_SECONDS
        threads._warm.pop(_window_kernel)
        assert threads._twin_warm(_window_kernel, twin)
        threads.set_twin_mode("never")
        assert not threads._twin_warm(_window_kernel, twin)
        with pytest.raises(ValueError, match="twin mode must be one of"):
            threads.set_twin_mode("sometimes")
    finally:
        threads._pool_seconds.pop(_window_kernel, None)
        threads.set_twin_mode(None)


def _child_threads(_=None):
    return threads.get_threads()


def test_forked_child_reads_its_default_thread_count_again():
    """After a fork the default count (COOPNAV_THREADS or the CPUs) is read again, as a
    positive integer, in the child."""
    import multiprocessing as mp

    threads.set_threads(None)
    parent = threads.get_threads()
    with mp.get_context("fork").Pool(1) as pool:
        child = pool.apply_async(_child_threads).get(timeout=60)
    assert isinstance(child, int) and child >= 1
    assert child == parent or child == len(os.sched_getaffinity(0))


_CACHE_SCRIPT = """
import numpy as np
import coopnav_kernels as threads
from estimators.ekf import _joseph_kernel, joseph_update
threads.PAR_MIN_WORK = 0
threads.set_threads(2)
threads.set_twin_mode("always")
joseph_update(np.zeros((4, 3)), np.eye(3)[None].repeat(4, 0), np.eye(3), np.ones((4, 3)),
              np.eye(3))
stats = _joseph_kernel.twin.stats
print(threads.twins_ready(), sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
"""


def test_generated_twins_are_cached_on_disk(tmp_path):
    """A twin generated by batch_kernel is saved in numba's cache: a second process loads
    it instead of compiling it again."""
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    runs = [subprocess.run([sys.executable, "-c", _CACHE_SCRIPT], env=env, check=True,
                           capture_output=True, text=True, timeout=300).stdout.split()
            for _ in range(2)]
    if runs[0][0] != "True":
        pytest.skip("numba's TBB layer is not available: no twins")
    assert runs[0][1:] == ["0", "1"]  # compiled (a cold cache)
    assert runs[1][1:] == ["1", "0"]  # loaded
