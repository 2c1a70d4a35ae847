"""gamma(r) against brute force and its log-log slope against the dimension of known mixtures."""

from __future__ import annotations

import numpy as np
import pytest

from sweepengine.analysis.mixing import fit_slope, gamma, slope_over_time

rng = np.random.default_rng(7)


def _labels(n_a: int, n_b: int) -> np.ndarray:
    return np.r_[np.zeros(n_a, int), np.ones(n_b, int)]


def test_gamma_counts_cross_pairs_like_brute_force():
    x = rng.normal(size=(30, 2))
    swarm = _labels(12, 18)
    x[3] = np.nan  # an absent agent is ignored
    r = np.array([0.1, 0.5, 1.0, 3.0, 100.0])
    brute = [sum(np.hypot(*(x[i] - x[j])) < rr for i in range(12) if i != 3 for j in range(12, 30)) for rr in r]
    np.testing.assert_array_equal(gamma(r, x, swarm), brute)
    assert gamma(np.array([100.0]), x, swarm)[0] == 11 * 18


def test_slope_is_the_dimension_of_a_uniform_mixture():
    # two swarms uniformly mixed in a 2-D disk: gamma ~ r^2; mixed on a line: gamma ~ r^1
    n = 400
    rad = np.sqrt(rng.random(2 * n))
    phi = 2 * np.pi * rng.random(2 * n)
    disk = np.stack([rad * np.cos(phi), rad * np.sin(phi)], -1)
    line = np.stack([rng.random(2 * n), np.zeros(2 * n)], -1)
    swarm = _labels(n, n)
    assert fit_slope(disk, swarm).mu == pytest.approx(2.0, abs=0.15)
    assert fit_slope(line, swarm).mu == pytest.approx(1.0, abs=0.1)
    fit = fit_slope(disk, swarm)
    assert 0 < fit.r_lo < fit.r_hi < 2.0


def test_slope_uncertainty_over_time_windows():
    frames = []
    for _ in range(5):
        rad = np.sqrt(rng.random(400))
        phi = 2 * np.pi * rng.random(400)
        frames.append(np.stack([rad * np.cos(phi), rad * np.sin(phi)], -1))
    mu, err, fits = slope_over_time(np.array(frames), _labels(200, 200))
    assert len(fits) == 5 and mu == pytest.approx(2.0, abs=0.2) and 0 < err < 0.3
