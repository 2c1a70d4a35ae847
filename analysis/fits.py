"""lam_min from outcome fractions and the scaling collapse N lam_min / v^2 against C/l - 1.

docs/physics.md §3-§4 (Hindes et al., Phys. Rev. E 103, 062602 (2021)): lam_min is the smallest
coupling at which a collision ends in a mill. Measured on a grid, it is where the mill fraction
over replicas first reaches 1/2 as lam grows, linearly interpolated between the bracketing grid
points; its uncertainty combines the grid spacing (the crossing is anywhere in the bracket:
spacing / sqrt(12)) and the replicas (binomial error sqrt(1/4n) of a fraction near 1/2, turned
into a lam error by the fraction's slope across the bracket), capped at the bracket width. The
theory says N lam_min / v^2 (v^2 = alpha/beta) depends on (C, l) only: ``collapse`` forms those
points, ``collapse_spread`` measures how well they collapse and ``fit_power_law`` fits
y = a x^b with x = C/l - 1 (least squares in log-log; no error estimate through two points).
Pure NumPy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def lam_min_from_fractions(
    lam: np.ndarray, mill_fraction: np.ndarray, n_replicas: int, level: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """lam_min [...] and its uncertainty [...] from mill fractions [..., L] over a sorted lam grid [L].

    NaN where the fraction never reaches ``level`` (no mill on the grid) or already does at the
    first grid point (lam_min below the grid).
    """
    lam = np.asarray(lam, dtype=np.float64)
    f = np.asarray(mill_fraction, dtype=np.float64)
    if lam.ndim != 1 or f.shape[-1] != lam.shape[0]:
        raise ValueError(f"mill_fraction must be [..., {lam.shape[0]}] over lam, got {f.shape}")
    if np.any(np.diff(lam) <= 0):
        raise ValueError("lam must be strictly increasing")
    above = np.nan_to_num(f, nan=-1.0) >= level
    any_above = above.any(-1)
    k = np.argmax(above, axis=-1)  # first grid point at or above the level
    valid = any_above & (k > 0)
    k1 = np.where(valid, k, 1)
    k0 = k1 - 1
    f0 = np.take_along_axis(f, k0[..., None], -1)[..., 0]
    f1 = np.take_along_axis(f, k1[..., None], -1)[..., 0]
    l0, l1 = lam[k0], lam[k1]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (level - f0) / (f1 - f0)
        value = l0 + t * (l1 - l0)
        spacing = l1 - l0
        slope = (f1 - f0) / spacing
        replica = np.sqrt(0.25 / max(int(n_replicas), 1)) / slope
        err = np.minimum(np.hypot(spacing / np.sqrt(12.0), replica), spacing)
    return np.where(valid, value, np.nan), np.where(valid, err, np.nan)


def minimise_over(values: np.ndarray, errors: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum over ``axis`` ignoring NaN (e.g. lam_min over small theta), its error and its index."""
    v = np.asarray(values, dtype=np.float64)
    filled = np.where(np.isnan(v), np.inf, v)
    idx = np.argmin(filled, axis=axis)
    best = np.take_along_axis(filled, np.expand_dims(idx, axis), axis).squeeze(axis)
    err = np.take_along_axis(np.asarray(errors, dtype=np.float64), np.expand_dims(idx, axis), axis).squeeze(axis)
    best = np.where(np.isinf(best), np.nan, best)
    return best, np.where(np.isnan(best), np.nan, err), idx


def collapse(
    lam_min: np.ndarray, N: np.ndarray, alpha: np.ndarray, beta: float, C: np.ndarray, l: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Collapse coordinates (broadcast): x = C/l - 1 (repulsion at contact), y = N lam_min / v^2, v^2 = alpha/beta."""
    x = np.asarray(C, dtype=np.float64) / np.asarray(l, dtype=np.float64) - 1.0
    y = np.asarray(N, dtype=np.float64) * np.asarray(lam_min, dtype=np.float64) * beta / np.asarray(alpha, float)
    return np.broadcast_arrays(x, y)


def collapse_spread(x: np.ndarray, y: np.ndarray) -> float:
    """Mean relative spread (std / mean) of y among points sharing the same x (NaN ignored).

    0 for a perfect collapse; NaN when no x has two finite points.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    spreads = []
    for xv in np.unique(np.round(x, 12)):
        ys = y[np.isclose(x, xv, rtol=1e-9, atol=1e-12)]
        if len(ys) >= 2:
            spreads.append(np.std(ys) / abs(np.mean(ys)))
    return float(np.mean(spreads)) if spreads else float("nan")


@dataclass(frozen=True)
class PowerLawFit:
    """y = a x^b: amplitude a, exponent b, their standard errors (NaN where the fit gives no estimate:
    ``fit_power_law``), points used, rms of log residuals (NaN through two points)."""

    a: float
    b: float
    a_err: float
    b_err: float
    n_points: int
    rms_log_residual: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.a * np.asarray(x, dtype=np.float64) ** self.b


def fit_power_law(x: np.ndarray, y: np.ndarray, y_err: np.ndarray | None = None) -> PowerLawFit:
    """Least squares of log y = log a + b log x over finite positive points (>= 2 distinct x).

    Unweighted without ``y_err`` (the collapse fit): then the parameter errors scale the covariance
    by the residual variance over ``n_points - 2`` degrees of freedom (``numpy.polyfit(...,
    cov=True)`` on log-log data). With ``n_points == 2`` there is no residual degree of freedom: the
    line passes exactly through both points, so a_err and b_err are NaN (no error estimate) and so
    is rms_log_residual (0 by construction, not a measure of fit quality). With ``y_err`` the fit is
    weighted by 1 / (y_err / y)^2 and the errors propagate those uncertainties (no residual
    scaling: finite even through two points); rms_log_residual is NaN through two points.
    rms_log_residual is the root mean square of the log residuals over the n_points.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    e = np.ones_like(y) if y_err is None else np.broadcast_to(np.asarray(y_err, dtype=np.float64), y.shape).ravel()
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0) & np.isfinite(e)
    if len(np.unique(x[ok])) < 2:
        raise ValueError("a power-law fit needs finite positive points at two or more distinct x")
    lx, ly = np.log(x[ok]), np.log(y[ok])
    sig = np.where(e[ok] > 0, e[ok] / y[ok], 1.0) if y_err is not None else np.ones_like(ly)
    w = 1.0 / sig**2
    A = np.stack([np.ones_like(lx), lx], -1)
    cov = np.linalg.inv(A.T @ (A * w[:, None]))
    coef = cov @ (A.T @ (w * ly))
    resid = ly - A @ coef
    dof = len(ly) - 2  # residual degrees of freedom
    if y_err is not None:
        scale = 1.0
    else:
        scale = float(np.sum(w * resid**2) / dof) if dof > 0 else float("nan")
    err = np.sqrt(np.diag(cov) * scale)
    a = float(np.exp(coef[0]))
    rms = float(np.sqrt(np.mean(resid**2))) if dof > 0 else float("nan")
    return PowerLawFit(a, float(coef[1]), a * float(err[0]), float(err[1]), int(len(ly)), rms)


#: central coverage of the bootstrap interval (a 68 % interval: the analogue of +- 1 sigma)
CI_COVERAGE = 0.68


def lam_min_bootstrap(
    lam: np.ndarray,
    mill: np.ndarray,
    counted: np.ndarray,
    *,
    n_boot: int = 400,
    level: float = 0.5,
    coverage: float = CI_COVERAGE,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """lam_min [...] and a bootstrap interval (lo, hi) [...] from per-replica outcomes [..., L, R].

    ``mill`` and ``counted`` are bool [..., L, R] over the lam grid [L] and R replicas (``counted``:
    the replica takes part, e.g. not UNRELAXED). The estimate is ``lam_min_from_fractions`` of the
    mill fractions. The interval includes both the replicas and the grid spacing. Each bootstrap
    sample redraws the R replicas of every lam point independently, with replacement (different
    lam are independent runs), and takes the grid bracket [lam_k-1, lam_k] in which its mill
    fraction first reaches ``level``. The interval runs from the lower ``(1 - coverage)/2``
    quantile of the brackets' lower ends to the upper quantile of their upper ends, so it is never
    narrower than one grid spacing. Samples without a crossing on the grid count as below the
    grid (lam_0, if the first point already mills) or above it (+inf). NaN where the full data
    has no crossing.
    """
    lam = np.asarray(lam, dtype=np.float64)
    mill = np.asarray(mill, dtype=bool)
    counted = np.asarray(counted, dtype=bool)
    L, R = mill.shape[-2:]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = (mill & counted).sum(-1) / counted.sum(-1)
    value, _ = lam_min_from_fractions(lam, frac, n_replicas=R, level=level)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, R, size=(n_boot,) + mill.shape)  # [B, ..., L, R]
    m = np.take_along_axis(np.broadcast_to(mill & counted, idx.shape), idx, -1).sum(-1)
    c = np.take_along_axis(np.broadcast_to(counted, idx.shape), idx, -1).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = m / c  # [B, ..., L]
    above = np.nan_to_num(f, nan=-1.0) >= level
    k = np.argmax(above, -1)
    found = above.any(-1)
    lo_end = np.where(found, lam[np.maximum(k - 1, 0)], np.inf)
    hi_end = np.where(found, lam[k], np.inf)
    q = 0.5 * (1.0 - coverage)
    with np.errstate(invalid="ignore"):  # quantiles between two +inf ends
        lo = np.quantile(lo_end, q, axis=0, method="lower")
        hi = np.quantile(hi_end, 1.0 - q, axis=0, method="higher")
    ok = np.isfinite(value)
    return value, np.where(ok, np.minimum(lo, value), np.nan), np.where(ok, np.maximum(hi, value), np.nan)
