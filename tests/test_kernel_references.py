"""The Joseph update and the SEKF predict kernels (FEJ included) agree with their numpy
references (``joseph_reference``, ``sekf_predict_reference``): the Joseph kernel unsplit and
split by run (parallel twins, thread pool), with shared and per-run Jacobians and noise, B = 1
included; the SEKF predict kernel (serial: the range event kernel that calls it is split)."""

from __future__ import annotations

import numpy as np
import pytest

import coopnav_kernels as threads
from estimators.alg2_slam_ekf import _sekf_predict_kernel, sekf_predict_reference
from estimators.ekf import _joseph_kernel, joseph_reference, joseph_update

TOL = dict(rtol=1e-12, atol=1e-12)


@pytest.fixture(params=["serial", "twins", "pool"])
def split(monkeypatch, request):
    """How the batch loop runs: one call, numba's twins or the thread pool (2 threads)."""
    if request.param != "serial":
        monkeypatch.setattr(threads, "MIN_WORK", 0)
        monkeypatch.setattr(threads, "PAR_MIN_WORK", 0)
        threads.set_threads(2)
    threads.set_twin_mode("always" if request.param == "twins" else "never")
    yield request.param
    threads.set_threads(None)
    threads.set_twin_mode(None)


def _spd(rng, *shape):
    A = rng.normal(size=shape + (shape[-1],))
    return A @ np.swapaxes(A, -1, -2) + shape[-1] * np.eye(shape[-1])


@pytest.mark.parametrize("B", [1, 6])
@pytest.mark.parametrize("m", [1, 2, 3])
def test_joseph_kernel_matches_its_reference(split, B, m):
    rng = np.random.default_rng(10 * B + m)
    n = 6
    for per_run_H in (False, True):
        for per_run_R in (False, True):
            for diagnostics in (True, False):
                x = rng.normal(size=(B, n))
                P = _spd(rng, B, n)
                H = rng.normal(size=(B, m, n) if per_run_H else (m, n))
                R = _spd(rng, B, m) if per_run_R else _spd(rng, m)
                y = 4 * rng.normal(size=(B, m))
                mask = rng.random(B) < 0.7
                gate = 3.0  # some runs are gated out
                got = joseph_update(x, P, H, y, R, mask, gate, (m - 1,), diagnostics)
                ref = joseph_reference(x, P, H, y, R, mask, gate, (m - 1,), diagnostics)
                x1, P1, res = got
                np.testing.assert_array_equal(res.applied, ref[2])
                np.testing.assert_allclose(x1, ref[0], **TOL)
                np.testing.assert_allclose(P1, ref[1], **TOL)
                np.testing.assert_allclose(res.nis, ref[3], equal_nan=True, **TOL)
                np.testing.assert_allclose(res.S, ref[4], equal_nan=True, **TOL)
    if split == "twins" and B > 1 and threads.twins_ready():
        assert _joseph_kernel.twin.signatures  # the generated twin did the work


def _sekf_args(rng, B, N, has_msg):
    n3 = 3 * N
    angles = lambda *s: rng.uniform(-3.0, 3.0, s)  # noqa: E731
    x = rng.normal(size=(B, n3)) * 10
    x[:, 2::3] = angles(B, N)
    anchor = np.concatenate([rng.normal(size=(B, N, 2)), angles(B, N, 1)], axis=2)
    table = np.concatenate([rng.normal(size=(B, N, 2)), angles(B, N, 1)], axis=2)
    return (x, _spd(rng, B, n3), anchor, rng.normal(size=(B, N, 2)), _spd(rng, B, N, 3),
            angles(B), table, rng.integers(1, N, B), has_msg, rng.normal(size=(B, 2)),
            angles(B), _spd(rng, B, 3), rng.random(B) < 0.4, rng.normal(size=B),
            rng.normal(size=B), rng.normal(size=(B, N, 2)) * 10)


@pytest.mark.parametrize("B", [1, 5])
@pytest.mark.parametrize("has_msg", [False, True])
@pytest.mark.parametrize("fej", [False, True])
def test_sekf_predict_kernel_matches_its_reference(B, has_msg, fej):
    """Alg2's SEKF prediction, with and without first-estimates Jacobians (a serial kernel:
    the range event's kernel, which calls it, is the one split by run)."""
    rng = np.random.default_rng(B + 7 * has_msg + 13 * fej)
    for N in (2, 4):
        args = (*_sekf_args(rng, B, N, has_msg), fej)
        out = (np.empty_like(args[0]), np.empty_like(args[1]), np.empty((B, N, 2)),
               np.empty((B, N), bool), np.empty((B, N, 2)))
        _sekf_predict_kernel(*args, *out)
        ref = sekf_predict_reference(*args)
        for got, want in zip(out, ref):
            np.testing.assert_allclose(got, want, **TOL)
        x_out, P_out, d_used, move, first_out = out
        if has_msg:  # an absolute message replaced the sender's entry: no cross terms
            for b in np.flatnonzero(args[12]):
                o = 3 * args[7][b]
                assert not np.any(P_out[b, o:o + 3, :o]) and not np.any(P_out[b, :o, o:o + 3])
        # the moved entries' first estimates are their predictions; FEJ moves them by the
        # prediction minus the old first estimate, the standard filter by the displacement
        assert move[:, 0].all()
        np.testing.assert_array_equal(first_out[:, 0], x_out[:, :2])
        if fej:
            np.testing.assert_allclose(d_used[:, 0], x_out[:, :2] - args[15][:, 0], **TOL)
        else:
            np.testing.assert_allclose(d_used[:, 0], x_out[:, :2] - args[0][:, :2], **TOL)


def test_a_layout_names_every_argument():
    from numba import njit

    def kernel(a, out):
        out[:] = a

    for bad in ("b", "bbb", "bx", "--"):
        with pytest.raises(ValueError, match="layout must have one letter"):
            threads.batch_kernel(bad, work="out.size")(njit(kernel))
