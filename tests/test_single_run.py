"""One run (B = 1): drive_block with trusted events (the block checked once, no event
checks), vehicle rows read without fancy indexing and pose fixes straight to the Joseph
kernel each give the numbers of the general path, bit for bit."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from coopnav_env.env import Core, make_env_config
from estimators import drive_block
from estimators.ekf import joseph_update, pose_fixes
from estimators.models import vehicle_rows

ESTIMATORS = ["alg2", "alg1", "cekf", "ci", "cona", "prediction", "alg2_bias", "cekf_inv",
              "alg2_fej_som"]


@pytest.mark.parametrize("name", ESTIMATORS)
def test_one_run_drive_equals_the_general_loop(name):
    core = Core(make_env_config(estimator=name, n_fauvs=3), 1)
    core.reset([np.random.SeedSequence(11)])
    fast, general = core.est, copy.deepcopy(core.est)
    rng = np.random.default_rng(3)
    ranged = fixed = 0
    for _ in range(40):
        target = rng.integers(0, 4, 1)
        surface = np.zeros((1, 4), bool)
        surface[0, 1:] = rng.random(3) < 0.4
        block = core.world.step_slot(target, surface)
        odo = block.odometry()
        a = drive_block(fast, odo, block.events, lazy=True, trusted=True)
        b = drive_block(general, odo, block.events, lazy=True, trusted=False)
        np.testing.assert_array_equal(a.array, b.array)
        np.testing.assert_array_equal(a.position_error(block.truth_complex, True),
                                      b.position_error(block.truth_complex, True))
        for x, y in zip(fast.beliefs(), general.beliefs()):
            np.testing.assert_array_equal(x, y)
        ranged += int(block.ranges.delivered[0])
        fixed += sum(type(ev).__name__ == "GpsEvent" for ev in block.events)
    assert ranged > 5 and fixed > 5  # both kinds of update were exercised


@pytest.mark.parametrize("B", [1, 3])
def test_vehicle_rows_is_the_fancy_index_and_a_copy(B):
    rng = np.random.default_rng(0)
    a = rng.random((B, 4, 3, 3))
    s = rng.integers(0, 4, B)
    rows = vehicle_rows(a, s)
    np.testing.assert_array_equal(rows, a[np.arange(B), s])
    assert rows.shape == (B, 3, 3) and rows.flags.c_contiguous
    rows[...] = -1.0
    assert (a >= 0).all()  # the caller's array is untouched


def test_pose_fixes_equal_the_masked_joseph_update():
    rng = np.random.default_rng(1)
    M = 6
    x = rng.normal(size=(M, 3))
    x[:, 2] *= 4.0  # headings far from the fixes: the wrapped innovation row matters
    L = rng.normal(size=(M, 3, 3))
    P = L @ L.transpose(0, 2, 1) + 0.1 * np.eye(3)
    z = rng.normal(size=(M, 3))
    R = np.diag([1.0, 1.0, 0.01])
    mask = np.array([True, False, True, True, False, True])
    xs, Ps = pose_fixes(x, P, z, R, mask)
    xr, Pr, _ = joseph_update(x, P, np.eye(3), z - x, R, mask=mask, angle_rows=(2,),
                              diagnostics=False)
    np.testing.assert_array_equal(xs, xr)
    np.testing.assert_array_equal(Ps, Pr)
    np.testing.assert_array_equal(xs[~mask], x[~mask])
    assert not np.array_equal(xs[mask], x[mask])
