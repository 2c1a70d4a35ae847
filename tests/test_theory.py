"""Constant-density theory (docs/physics.md §4) against analytic limits and independent estimates."""

from __future__ import annotations

import numpy as np
import pytest

from sweepengine.analysis.theory import (
    asymmetric_threshold,
    disk_overlap,
    disk_potential,
    disk_potential_derivative,
    equivalent_radius,
    flock_potential,
    morse,
    morse_derivative,
    symmetric_threshold,
)

C, L = 10 / 9, 0.75
D = np.linspace(0.3, 8.0, 25)


def test_disk_potential_tends_to_pair_potential_as_radius_vanishes():
    for R, tol in ((1e-3, 1e-5), (1e-2, 1e-3)):
        np.testing.assert_allclose(disk_potential(D, C, L, R), morse(D, C, L), atol=tol)
    np.testing.assert_allclose(disk_potential_derivative(D, C, L, 1e-3), morse_derivative(D, C, L), atol=1e-4)
    # the approach is smooth: the error shrinks with R
    err = [np.max(np.abs(disk_potential(D, C, L, R) - morse(D, C, L))) for R in (0.4, 0.2, 0.1)]
    assert err[0] > err[1] > err[2]


def test_disk_potential_matches_monte_carlo_and_its_derivative_matches_finite_differences():
    rng = np.random.default_rng(0)
    n = 200_000

    def disk(R):
        r = R * np.sqrt(rng.random(n))
        p = 2 * np.pi * rng.random(n)
        return np.stack([r * np.cos(p), r * np.sin(p)], -1)

    x, y = disk(1.0), disk(0.6)
    for d in (0.5, 2.0, 4.0):
        mc = np.mean(morse(np.hypot(d + y[:, 0] - x[:, 0], y[:, 1] - x[:, 1]), C, L))
        assert disk_potential(np.array([d]), C, L, 1.0, 0.6)[0] == pytest.approx(mc, abs=3e-3 * abs(mc) + 2e-4)
    h = 1e-4
    for R1, R2 in ((1.07, 1.07), (1.0, 0.5)):
        fd = (disk_potential(D + h, C, L, R1, R2) - disk_potential(D - h, C, L, R1, R2)) / (2 * h)
        np.testing.assert_allclose(disk_potential_derivative(D, C, L, R1, R2), fd, rtol=2e-3, atol=2e-5)
    # and for relaxed-flock shapes (here a small random cluster)
    shape = disk(1.0)[:12]
    v_p, dv_p = flock_potential(D + h, C, L, shape, shape)
    v_m, _ = flock_potential(D - h, C, L, shape, shape)
    np.testing.assert_allclose(flock_potential(D, C, L, shape, shape)[1], (v_p - v_m) / (2 * h), rtol=1e-3, atol=1e-6)


def test_overlap_area_limits():
    assert disk_overlap(np.array([0.0]), 1.0, 0.5)[0] == pytest.approx(np.pi * 0.25)
    assert disk_overlap(np.array([1.5]), 1.0, 0.5)[0] == pytest.approx(0.0, abs=1e-12)
    # equal disks: 2R^2 acos(s/2R) - (s/2) sqrt(4R^2 - s^2)
    s = 0.7
    assert disk_overlap(np.array([s]), 1.0, 1.0)[0] == pytest.approx(2 * np.arccos(s / 2) - s / 2 * np.sqrt(4 - s * s))


def test_lam_min_is_exactly_proportional_to_v2_over_N():
    base = symmetric_threshold(10, 1.0, 5.0, C, L, R=1.07)
    assert 0.3 < base.lam_min < 1.0  # the notes' estimate is ~0.5 for N = 10
    for N, alpha in ((20, 1.0), (40, 2.0), (100, 0.5)):
        t = symmetric_threshold(N, alpha, 5.0, C, L, R=1.07)
        assert N * t.lam_min / (alpha / 5.0) == pytest.approx(10 * base.lam_min / 0.2, rel=1e-12)
        assert t.d_star == base.d_star
    # point swarms: h = (d/2) U'(d) maximised on a fine grid, independently
    d = np.linspace(0.01, 20, 200_001)
    h = 0.5 * d * morse_derivative(d, C, L)
    t0 = symmetric_threshold(10, 1.0, 5.0, C, L, R=0.0)
    assert t0.h_max == pytest.approx(h.max(), rel=1e-6)
    assert t0.d_star == pytest.approx(d[np.argmax(h)], abs=1e-3)
    assert t0.orbit_radius == pytest.approx(t0.d_star / 2)
    with pytest.raises(ValueError, match="no mill orbit"):
        symmetric_threshold(10, 1.0, 5.0, 3.0, 1.0, R=0.5)  # repulsion everywhere: h <= 0


def test_flock_shape_theory_is_close_to_the_equivalent_disk():
    rng = np.random.default_rng(1)
    r = 1.0 * np.sqrt(rng.random(60))
    p = 2 * np.pi * rng.random(60)
    shape = np.stack([r * np.cos(p), r * np.sin(p)], -1)
    R = equivalent_radius(shape)
    assert R == pytest.approx(1.0, rel=0.1)
    a = symmetric_threshold(10, 1.0, 5.0, C, L, shape=shape)
    b = symmetric_threshold(10, 1.0, 5.0, C, L, R=R)
    assert a.lam_min == pytest.approx(b.lam_min, rel=0.03)


def test_asymmetric_solver_reduces_to_the_closed_form():
    closed = symmetric_threshold(10, 1.0, 5.0, C, L, R=1.07)
    numeric = asymmetric_threshold(10, 10, 1.0, 1.0, 5.0, C, L, R1=1.07, R2=1.07)
    assert numeric.lam_min == pytest.approx(closed.lam_min, rel=0.01)
    assert numeric.d_star == pytest.approx(closed.d_star, rel=0.05)


def test_the_maximiser_finds_the_disk_curves_peak_of_a_fine_grid():
    """``symmetric_threshold`` refines a coarse grid by golden-section search; the reference is h(d)
    (``h_curve``) on a grid 100x finer than the coarse one, over where disks of these radii peak."""
    from sweepengine.analysis.theory import h_curve

    d = np.linspace(0.5, 8.0, 3001)  # spacing 0.0025
    for R, CC, LL in ((1.07, C, L), (1.6, C, L), (1.6, 1.5, 0.5), (2.5, 0.9, 0.75)):
        h = h_curve(d, CC, LL, R)
        t = symmetric_threshold(100, 1.0, 5.0, CC, LL, R=R)
        assert t.h_max >= h.max() * (1 - 1e-12)  # no grid point beats it
        assert t.h_max == pytest.approx(float(h_curve(np.array([t.d_star]), CC, LL, R)[0]), rel=1e-12)
        assert t.d_star == pytest.approx(d[np.argmax(h)], abs=0.0025)
        assert t.lam_min == pytest.approx(0.2 / (100 * h.max()), rel=1e-5)
