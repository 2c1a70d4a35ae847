"""Delay and noise analysis: outcome/polarization maps over (tau, lam) and (D_xi, lam), mill escapes.

docs/delay-noise.md §6. The classifier and lam_min are used unchanged: ``tau`` and ``noise`` are
parameter dims like C or N, so ``pipeline.classify_dataset`` already gives outcome fractions and
late polarizations per (..., tau, noise) cell, and ``pipeline.lam_min_dataset`` lam_min per tau
and noise level. This module adds

- ``parameter_maps``: outcome fractions and mean late polarization on a (axis, lam) plane, the
  other parameters fixed (first value, or the value given);
- ``mill_intervals`` / ``escape_statistics``: the switching statistics under noise. A replica is
  *in a mill* at save point k when, over the trailing window of ``window`` save points, the mean
  |L| exceeds ``mill_angular_momentum`` and the mean polarization stays below the classifier's
  ``flock_polarization`` and the swarms are bound (separation < ``scatter_separation``). It has
  *left the mill's basin* (``escaped_state``) when, over the same trailing window, the mean
  polarization reaches ``flock_polarization`` (one translating flock) or the mean separation
  reaches ``scatter_separation`` (the swarms fly apart): the classifier's flock and scatter.
  Replicas in a mill at a start time past the collision's transient are followed; one *escapes*
  at the first later point where it has left the basin. A spell of the merged swarms with low
  |L| and low P (rotation lost for a while, not translating) is not an escape: at N = 10 most
  such spells turn back into a mill (docs/delay-noise.md §6). Per noise level: the fraction of
  the followed replicas that escape within the run (Wilson 95 % interval) and the mean time to
  escape, estimated for a constant escape rate (exponential waiting times, right-censored at the
  end of the run): mean = total time at risk / escapes, with the exact chi-square 95 % interval
  (time-censored Poisson process).

The figures (``tau_map``, ``noise_map``, ``escape`` of ``sweepengine plot``) are drawn by
``plots_delay``; this module imports no matplotlib.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy import stats as st

from sweepengine.analysis.classify import DEFAULT_THRESHOLDS, ClassifierThresholds
from sweepengine.features import INDEX

MILL_ANGULAR_MOMENTUM = 0.5
WINDOW = 10


def parameter_maps(cells: xr.Dataset, axis: str, at: dict | None = None) -> xr.Dataset:
    """Outcome fractions [axis, lam, kind] and mean late polarization [axis, lam] on one plane.

    ``cells`` is ``pipeline.classify_dataset``'s result; every other parameter dim is fixed at
    ``at[dim]`` (by value) or its first value. Computed (small arrays).
    """
    if axis not in cells.dims:
        raise ValueError(f"the campaign has no {axis!r} axis (dims: {', '.join(cells.dims)})")
    at = dict(at or {})
    fixed = {d: at.get(d, cells[d].values[0]) for d in cells["outcome_fraction"].dims if d not in (axis, "lam", "kind")}
    frac = cells["outcome_fraction"].sel(fixed).transpose(axis, "lam", "kind")
    pol = cells["polarization_late"].sel(fixed).mean("seed").transpose(axis, "lam")
    out = xr.Dataset({"outcome_fraction": frac, "polarization": pol}).compute()
    out.attrs["fixed"] = {k: float(v) for k, v in fixed.items()}
    return out


def _trailing(series: np.ndarray, window: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Trailing means over ``window`` save points of |L|, P and the separation [..., K], and where
    they are defined: a full window, and a run that stayed finite."""
    s = np.asarray(series, dtype=np.float64)

    def trailing_mean(a: np.ndarray) -> np.ndarray:
        c = np.cumsum(np.nan_to_num(a, nan=0.0), axis=-1)
        c = np.concatenate([np.zeros(c.shape[:-1] + (1,)), c], axis=-1)
        k = np.arange(a.shape[-1])
        lo = np.maximum(k + 1 - window, 0)
        return (c[..., k + 1] - c[..., lo]) / (k + 1 - lo)

    means = {
        "L": trailing_mean(np.abs(s[..., INDEX["angular_momentum"]])),
        "P": trailing_mean(s[..., INDEX["polarization"]]),
        "sep": trailing_mean(s[..., INDEX["separation"]]),
    }
    full = np.arange(s.shape[-2]) >= window - 1
    ok = np.all(s[..., INDEX["finite"]] != 0, axis=-1, keepdims=True)
    return means, full & ok


def in_mill(
    series: np.ndarray,
    window: int = WINDOW,
    mill_angular_momentum: float = MILL_ANGULAR_MOMENTUM,
    thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS,
) -> np.ndarray:
    """Bool [..., K]: the trailing ``window`` save points look like a mill (see the module doc)."""
    m, defined = _trailing(series, window)
    return (
        defined
        & (m["L"] > mill_angular_momentum)
        & (m["P"] < thresholds.flock_polarization)
        & (m["sep"] < thresholds.scatter_separation)
    )


def escaped_state(
    series: np.ndarray, window: int = WINDOW, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> np.ndarray:
    """Bool [..., K]: the trailing ``window`` save points have left the mill's basin, as one
    translating flock (mean P >= flock_polarization) or apart (mean separation >=
    scatter_separation); see the module doc."""
    m, defined = _trailing(series, window)
    return defined & ((m["P"] >= thresholds.flock_polarization) | (m["sep"] >= thresholds.scatter_separation))


def mill_intervals(
    mill: np.ndarray, gone: np.ndarray, times: np.ndarray, start: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(milling [...] bool, escaped [...] bool, time in the mill [...]) from ``in_mill`` and
    ``escaped_state`` [..., K].

    A replica is followed when it is in a mill at the first save point at or after ``start`` (past
    the collision's transient); it escapes at the first later save point where it has left the
    mill's basin (``gone``). Time in the mill: from ``start`` to the escape, or to the end of the
    run (censored); 0 where the replica was not milling at ``start``.
    """
    mill = np.asarray(mill, dtype=bool)
    times = np.asarray(times, dtype=np.float64)
    k0 = int(np.searchsorted(times, start - 1e-9 * max(1.0, abs(start))))
    if k0 >= times.size - 1:
        raise ValueError(f"start={start!r} leaves no save point to escape in (run ends at {times[-1]!r})")
    milling = mill[..., k0]
    left = (np.arange(mill.shape[-1]) > k0) & np.asarray(gone, dtype=bool)
    escaped = milling & left.any(-1)
    k1 = np.where(escaped, np.argmax(left, axis=-1), mill.shape[-1] - 1)
    duration = np.where(milling, times[k1] - times[k0], 0.0)
    return milling, escaped, duration


def escape_statistics(
    ds: xr.Dataset,
    axis: str = "noise",
    start: float | None = None,
    window: int = WINDOW,
    mill_angular_momentum: float = MILL_ANGULAR_MOMENTUM,
    thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS,
) -> xr.Dataset:
    """Escape-from-mill statistics of a campaign store's Dataset, per value of ``axis`` (and lam).

    Replicas in a mill at ``start`` (default: a quarter of the run, past the collision) are followed
    to the end of the run. Pools every other parameter dim and the seeds. A store's lazy (dask)
    series is reduced one chunk of cells at a time, never loaded whole. Returns, over dims
    (axis, lam): milling (replicas in a mill at ``start``), escaped, escape_fraction with
    escape_fraction_lo/hi (Wilson 95 %), and mean_escape_time with mean_escape_time_lo/hi
    (exponential, censored at the end of the run).
    """
    times = np.asarray(ds["time"].values, dtype=np.float64)
    series = ds["series"].transpose(..., "time", "feature")
    start = times[0] + 0.25 * (times[-1] - times[0]) if start is None else float(start)
    none = np.zeros((1, times.size), bool)
    mill_intervals(none, none, times, start)  # a bad start fails here, before any work
    dims = series.dims[:-2]
    keep = [d for d in (axis, "lam") if d in dims]
    if axis not in keep:
        raise ValueError(f"the campaign has no {axis!r} axis (dims: {', '.join(dims)})")
    if series.chunks is not None:  # a store's lazy series: one block of cells at a time, whole runs
        series = series.chunk({"time": -1, "feature": -1})

    def intervals(block: np.ndarray) -> np.ndarray:
        """[..., K, F] records -> [..., 3]: (followed, escaped, time in the mill) per replica."""
        entered, escaped, duration = mill_intervals(
            in_mill(block, window, mill_angular_momentum, thresholds),
            escaped_state(block, window, thresholds),
            times,
            start,
        )
        return np.stack([entered, escaped, duration], axis=-1).astype(np.float64)

    per_run = xr.apply_ufunc(
        intervals,
        series,
        input_core_dims=[["time", "feature"]],
        output_core_dims=[["stat"]],
        dask="parallelized",
        output_dtypes=[np.float64],
        dask_gufunc_kwargs={"output_sizes": {"stat": 3}},
    )
    totals = per_run.sum([d for d in dims if d not in keep]).transpose(*keep, "stat").values
    n = totals[..., 0].round().astype(np.int64)
    k = totals[..., 1].round().astype(np.int64)
    exposure = totals[..., 2]
    frac, lo, hi = wilson(k, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.where(k > 0, exposure / k, np.inf)
        mean_lo = 2 * exposure / st.chi2.ppf(0.975, 2 * k + 2)
        mean_hi = np.where(k > 0, 2 * exposure / st.chi2.ppf(0.025, np.maximum(2 * k, 1)), np.inf)
    coords = {d: ds[d].values for d in keep}
    arr = lambda a: xr.DataArray(a, dims=keep, coords=coords)  # noqa: E731
    out = xr.Dataset(
        {
            "milling": arr(n),
            "escaped": arr(k),
            "escape_fraction": arr(frac),
            "escape_fraction_lo": arr(lo),
            "escape_fraction_hi": arr(hi),
            "mean_escape_time": arr(mean),
            "mean_escape_time_lo": arr(mean_lo),
            "mean_escape_time_hi": arr(mean_hi),
        }
    )
    out.attrs.update(window=window, mill_angular_momentum=mill_angular_momentum, start=start)
    out.attrs["run_time"] = float(times[-1])
    return out


def wilson(k: np.ndarray, n: np.ndarray, z: float = 1.959964) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fraction k/n and its Wilson score interval (NaN where n = 0), inside [0, 1]: at k = 0 and
    k = n the bound is 0 or 1 exactly, which float round-off would otherwise print as -0.00."""
    k = np.asarray(k, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lo = np.where(k == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    hi = np.where(k == n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return p, np.where(n > 0, lo, np.nan), np.where(n > 0, hi, np.nan)
