"""Collision geometry (sweepengine/geometry.py) against the convention, system by system."""

from __future__ import annotations

import numpy as np
import pytest

from sweepengine.geometry import place_swarms


def reference(shape_a, shape_b, n_a, n_b, theta, D, speed_a, speed_b, M):
    """The convention (geometry.GEOMETRY_CONVENTION) written out for one system at a time."""
    S = len(n_a)
    x, v = np.zeros((S, M, 2)), np.zeros((S, M, 2))
    for s in range(S):
        a, b = n_a[s], n_b[s]
        e = np.array([np.cos(theta[s]), np.sin(theta[s])])
        x[s, :a] = shape_a[s, :a] + np.array([-D[s] / 2, 0.0])
        x[s, a : a + b] = shape_b[s, :b] + D[s] / 2 * e
        v[s, :a] = [speed_a[s], 0.0]
        v[s, a : a + b] = -speed_b[s] * e
    return x, v


@pytest.mark.parametrize("sizes", ["one size (the slice path)", "mixed sizes (the masked path)"])
def test_swarms_start_where_the_convention_puts_them(sizes):
    rng = np.random.default_rng(2)
    S, M = 9, 30
    if sizes.startswith("one"):
        n_a, n_b = np.full(S, 12), np.full(S, 15)
    else:
        n_a, n_b = rng.integers(1, 16, S), rng.integers(1, 15, S)
    shape_a = rng.standard_normal((S, 16, 2)).astype(np.float32)
    shape_b = rng.standard_normal((S, 16, 2)).astype(np.float32)
    theta, D = rng.random(S), 20 + 10 * rng.random(S)
    speed_a, speed_b = 0.3 + rng.random(S), 0.3 + rng.random(S)
    args = (shape_a, shape_b, n_a, n_b, theta, D, speed_a, speed_b, M)
    x, v = place_swarms(*args)
    x_ref, v_ref = reference(*args)
    np.testing.assert_array_equal(x, x_ref)  # the same float64 sums, padding zero
    np.testing.assert_array_equal(v, v_ref)
    assert x.dtype == v.dtype == np.float64 and x.shape == (S, M, 2)
