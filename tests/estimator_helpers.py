"""Shared test inputs for the estimator tests."""

from __future__ import annotations

import numpy as np


def random_range_geometry(rng: np.random.Generator, B: int, spread: float, lever: float):
    """Random poses of two vehicles in B runs and a lever arm for each, in the order drawn:
    ``(pa, tha, la, pb, thb, lb)`` (positions N(0, spread), headings U(-3, 3), lever arms
    N(0, lever))."""
    pa, pb = rng.normal(0, spread, (B, 2)), rng.normal(0, spread, (B, 2))
    tha, thb = rng.uniform(-3, 3, B), rng.uniform(-3, 3, B)
    la, lb = rng.normal(0, lever, (B, 2)), rng.normal(0, lever, (B, 2))
    return pa, tha, la, pb, thb, lb
