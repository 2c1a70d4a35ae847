"""lam_min interpolation and the scaling collapse on synthetic data with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from sweepengine.analysis.fits import collapse, collapse_spread, fit_power_law, lam_min_from_fractions, minimise_over


def test_lam_min_interpolates_the_half_crossing():
    lam = np.array([0.2, 0.4, 0.6, 0.8, 1.0])
    frac = np.array(
        [
            [0.0, 0.0, 0.25, 0.75, 1.0],  # crossing midway between 0.6 and 0.8
            [0.0, 0.0, 0.0, 0.0, 0.0],  # never a mill
            [1.0, 1.0, 1.0, 1.0, 1.0],  # a mill already at the first point: below the grid
            [0.0, 0.5, 1.0, 0.0, 0.0],  # exactly 1/2 on a grid point; the later drop (flocks) is ignored
        ]
    )
    value, err = lam_min_from_fractions(lam, frac, n_replicas=4)
    assert value[0] == pytest.approx(0.7)
    assert np.isnan(value[1]) and np.isnan(value[2])
    assert value[3] == pytest.approx(0.4)
    # spacing and replica terms: sqrt((0.2/sqrt 12)^2 + (sqrt(1/16) / 2.5)^2), capped at the spacing
    assert err[0] == pytest.approx(min(np.hypot(0.2 / np.sqrt(12), 0.25 / 2.5), 0.2))
    more = lam_min_from_fractions(lam, frac, n_replicas=400)[1]
    assert more[0] < err[0]
    with pytest.raises(ValueError, match="increasing"):
        lam_min_from_fractions(lam[::-1], frac, 4)


def test_minimum_over_theta_ignores_missing():
    v = np.array([[0.9, np.nan, 0.7], [np.nan, np.nan, np.nan]])
    e = np.array([[0.1, 0.2, 0.05], [1, 1, 1]])
    best, err, idx = minimise_over(v, e, axis=1)
    assert best[0] == 0.7 and err[0] == 0.05 and idx[0] == 2
    assert np.isnan(best[1]) and np.isnan(err[1])


def test_collapse_recovers_a_known_scaling_exactly():
    # synthetic truth: N lam_min / v^2 = a (C/l - 1)^b for every N and alpha
    a, b, beta = 3.7, 0.62, 5.0
    N = np.array([10, 20, 40, 100])[:, None, None, None]
    alpha = np.array([1.0, 2.0])[None, :, None, None]
    C = np.array([1.0, 1.2, 1.5, 2.0])[None, None, :, None]
    l = np.array([0.5, 0.75])[None, None, None, :]
    lam_min = a * (C / l - 1) ** b * (alpha / beta) / N
    x, y = collapse(lam_min, N, alpha, beta, C, l)
    assert x.shape == (4, 2, 4, 2)
    assert collapse_spread(x, y) == pytest.approx(0.0, abs=1e-12)
    fit = fit_power_law(x, y)
    assert fit.a == pytest.approx(a, rel=1e-10) and fit.b == pytest.approx(b, rel=1e-10)
    assert fit.rms_log_residual < 1e-10
    # a broken collapse (an N-dependent factor) shows as spread
    y_bad = y * (1 + 0.1 * np.log(N / 10.0))
    assert collapse_spread(x, y_bad) > 0.05
    with pytest.raises(ValueError, match="two or more"):
        fit_power_law(np.ones(3), np.ones(3))


def test_bootstrap_interval_covers_the_grid_bracket_and_widens_with_replica_noise():
    from sweepengine.analysis.fits import lam_min_bootstrap

    lam = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    # every replica agrees: mill from lam = 0.3 on; the interval is exactly the bracket [0.2, 0.3]
    clean = np.zeros((5, 8), bool)
    clean[2:] = True
    value, lo, hi = lam_min_bootstrap(lam, clean, np.ones_like(clean))
    assert lo == pytest.approx(0.2) and hi == pytest.approx(0.3) and 0.2 <= value <= 0.3
    # replicas disagree near the threshold: the interval reaches into the neighbouring brackets
    noisy = clean.copy()
    noisy[1, :3] = True  # 3/8 mill at lam = 0.2
    noisy[2, :3] = False  # 5/8 mill at lam = 0.3
    noisy[3, :2] = False  # 6/8 at 0.4
    v2, lo2, hi2 = lam_min_bootstrap(lam, noisy, np.ones_like(noisy))
    assert lo2 <= 0.2 and hi2 >= 0.3 and (lo2 < 0.2 or hi2 > 0.3)
    assert lo2 <= v2 <= hi2
    # replicas that do not count (unrelaxed) are left out: the mill fraction is over the rest
    counted = np.ones_like(clean)
    counted[2, :4] = False
    clean_left_out = clean.copy()
    clean_left_out[2, :4] = False  # the left-out replicas "did not mill", which must not matter
    v3, lo3, hi3 = lam_min_bootstrap(lam, clean_left_out, counted)
    assert (lo3, hi3) == (pytest.approx(0.2), pytest.approx(0.3))
    # no crossing on the grid: NaN
    assert np.isnan(lam_min_bootstrap(lam, np.zeros((5, 4), bool), np.ones((5, 4), bool))[0])


def test_power_law_errors_nan_through_two_points_and_polyfit_cov_through_more():
    # a two-parameter fit through two points: an exact line, no residual degree of freedom
    two = fit_power_law(np.array([0.5, 2.0]), np.array([1.0, 3.0]))
    assert two.n_points == 2 and two.b == pytest.approx(np.log(3.0) / np.log(4.0))
    assert np.isnan(two.a_err) and np.isnan(two.b_err) and np.isnan(two.rms_log_residual)
    # with stated uncertainties the errors propagate them (no residual scaling): finite through two points
    weighted = fit_power_law(np.array([0.5, 2.0]), np.array([1.0, 3.0]), y_err=np.array([0.1, 0.3]))
    assert np.isfinite(weighted.a_err) and np.isfinite(weighted.b_err) and np.isnan(weighted.rms_log_residual)
    # 3+ noisy points: the unweighted fit's errors are numpy.polyfit's covariance on log-log data
    rng = np.random.default_rng(7)
    for n in (3, 4, 9):
        x = np.geomspace(0.1, 3.0, n)
        y = 2.5 * x**0.7 * np.exp(rng.normal(0.0, 0.1, n))
        fit = fit_power_law(x, y)
        (b, log_a), cov = np.polyfit(np.log(x), np.log(y), 1, cov=True)
        assert fit.n_points == n
        assert fit.b == pytest.approx(b, rel=1e-10) and fit.a == pytest.approx(np.exp(log_a), rel=1e-10)
        assert fit.b_err == pytest.approx(np.sqrt(cov[0, 0]), rel=1e-8)
        assert fit.a_err == pytest.approx(np.exp(log_a) * np.sqrt(cov[1, 1]), rel=1e-8)
        resid = np.log(y) - np.polyval([b, log_a], np.log(x))
        assert fit.rms_log_residual == pytest.approx(np.sqrt(np.mean(resid**2)), rel=1e-8) and fit.rms_log_residual > 0
