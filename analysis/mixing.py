"""Mixing metric gamma(r) of Appendix A and its log-log slope (docs/physics.md §5).

gamma(r) = sum_{i in A} sum_{j in B} 1[|a_i - b_j| < r] counts the cross-swarm pairs closer than
r. On log-log axes it has an inertial range where it is roughly a power law r^mu; the paper finds
mu = 1.59 +- 0.19 for its mixed-reality runs (two uniformly mixed 2-D swarms give mu = 2, one
swarm strung along a line through the other gives mu = 1). The range is chosen automatically:
between the smallest cross distances (gamma below ``min_pairs``) and saturation (gamma above
``saturation`` x N_A N_B), the window of ``width`` decades in r where the local slope
d log gamma / d log r varies least; mu is the least-squares slope there. The uncertainty is the
spread of mu over snapshots (time windows). Pure NumPy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def cross_distances(x: np.ndarray, swarm: np.ndarray) -> np.ndarray:
    """Sorted distances [n_A n_B] between every agent of swarm A (label 0) and of swarm B (label 1).

    x [M, 2] positions; swarm [M] labels (0 A, 1 B, -1 absent); non-finite positions are absent.
    """
    x = np.asarray(x, dtype=np.float64)
    swarm = np.asarray(swarm)
    ok = np.all(np.isfinite(x), -1)
    a = x[(swarm == 0) & ok]
    b = x[(swarm == 1) & ok]
    d = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1]).ravel()
    return np.sort(d)


def gamma(r: np.ndarray, x: np.ndarray, swarm: np.ndarray) -> np.ndarray:
    """gamma(r) [R]: the number of cross-swarm pairs closer than each r [R]."""
    d = cross_distances(x, swarm)
    return np.searchsorted(d, np.asarray(r, dtype=np.float64), side="left").astype(np.float64)


@dataclass(frozen=True)
class SlopeFit:
    """Slope mu of log gamma vs log r over [r_lo, r_hi] (one snapshot)."""

    mu: float
    r_lo: float
    r_hi: float


def fit_slope(
    x: np.ndarray,
    swarm: np.ndarray,
    *,
    n_r: int = 64,
    width: float = 0.6,
    min_pairs: float = 5.0,
    saturation: float = 0.5,
) -> SlopeFit:
    """Log-log slope of gamma(r) over an automatically chosen inertial range (see module doc).

    ``width`` is the window width in decades of r; if the usable range is narrower, all of it is
    used. NaN when fewer than 3 usable radii remain.
    """
    d = cross_distances(x, swarm)
    if len(d) < 4 or d[-1] <= 0:
        return SlopeFit(np.nan, np.nan, np.nan)
    positive = d[d > 0]
    r = np.geomspace(positive[0], d[-1], n_r)
    g = np.searchsorted(d, r, side="left").astype(np.float64)
    usable = (g >= min_pairs) & (g <= saturation * len(d))
    lr, lg = np.log10(r[usable]), np.log10(np.maximum(g[usable], 1e-300))
    if len(lr) < 3:
        return SlopeFit(np.nan, np.nan, np.nan)
    step = lr[1] - lr[0]
    k = max(3, int(round(width / step)) + 1)
    if k >= len(lr):
        mu = np.polyfit(lr, lg, 1)[0]
        return SlopeFit(float(mu), float(10 ** lr[0]), float(10 ** lr[-1]))
    local = np.diff(lg) / step
    best, best_var = 0, np.inf
    for s in range(len(lr) - k + 1):
        var = np.var(local[s : s + k - 1])
        if var < best_var:
            best, best_var = s, var
    sl = slice(best, best + k)
    mu = np.polyfit(lr[sl], lg[sl], 1)[0]
    return SlopeFit(float(mu), float(10 ** lr[sl][0]), float(10 ** lr[sl][-1]))


def slope_over_time(x: np.ndarray, swarm: np.ndarray, **kwargs) -> tuple[float, float, list[SlopeFit]]:
    """Mean slope mu and its standard deviation over snapshots x [T, M, 2] (the time windows)."""
    fits = [fit_slope(frame, swarm, **kwargs) for frame in np.asarray(x)]
    mus = np.array([f.mu for f in fits])
    mus = mus[np.isfinite(mus)]
    if len(mus) == 0:
        return float("nan"), float("nan"), fits
    return float(mus.mean()), float(mus.std(ddof=1)) if len(mus) > 1 else float("nan"), fits
