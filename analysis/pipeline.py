"""Lazy Dask analysis of a campaign store: outcomes, fractions, lam_min, theory, collapse, gamma(r).

Physics notes §3-§5. Input: the campaign Dataset of ``sweepengine.store.open_campaign`` (dims
``theta, lam, C, l, alpha, N, [N_B], [alpha_B], seed, time, feature``; dask-backed). Per cell, the
classifier (``sweepengine.analysis.classify.classify``, the same function replay uses) maps over the stored
``series`` chunk by chunk (``xarray.apply_ufunc(..., dask="parallelized")``): nothing is loaded
whole. Reductions over seeds give outcome fractions; only those small arrays are computed to
find lam_min (``sweepengine.analysis.fits``), which is set beside the constant-density theory
(``sweepengine.analysis.theory``) and the collapse N lam_min / v^2 against C/l - 1. With snapshots, gamma(r)
slopes (``sweepengine.analysis.mixing``) are computed per cell over its late snapshots. ``write`` stores the
result through ``sweepengine.store.write_analysis`` into a separate group: the raw results are
never touched.
"""

from __future__ import annotations

import json
import os

import numpy as np
import xarray as xr

from sweepengine.analysis import fits, theory
from sweepengine.analysis.classify import (
    DEFAULT_THRESHOLDS,
    FLAG_NAMES,
    ClassifierThresholds,
    Outcome,
    classify,
    flags,
    window_statistics,
)
from sweepengine.analysis.mixing import slope_over_time
from sweepengine.features import INDEX

OUTCOME_NAMES = [o.name.lower() for o in Outcome]
#: outcome code of a cell whose work unit has not been computed (``analyze(..., partial)``): kept
#: outside the classifier's ``Outcome`` codes (all >= 0), so that it can never read as one of them
#: and any outcome the classifier adds later cannot collide with it
NOT_RUN = -1


class IncompleteStore(ValueError):
    """The store's campaign has cells not computed yet (analyse them with ``partial=True``)."""


#: CF long_name and units of the analysis variables (set by ``analyze``; coordinates get the
#: store's table, ``sweepengine.store.VARIABLE_ATTRS``); a new analysis variable needs its entry
ANALYSIS_ATTRS: dict[str, dict[str, str]] = {
    "outcome": {"long_name": "outcome of the collision (classifier; not_run: cell not computed)", "units": "1"},
    "flags": {"long_name": "suspect-result bit field (classifier)", "units": "1"},
    "done": {"long_name": "cell computed (its work unit is finished)", "units": "1"},
    "polarization_late": {"long_name": "mean polarization over the late window", "units": "1"},
    "angular_momentum_late": {"long_name": "mean |normalised angular momentum| over the late window", "units": "1"},
    "excursion": {
        "long_name": "largest x of swarm A's centre of mass relative to the midpoint of the two",
        "units": "1",
        "comment": "units of l_a",
    },
    "outcome_fraction": {"long_name": "fraction of the replicas (that ran) ending in each outcome", "units": "1"},
    "kind": {"long_name": "outcome of outcome_fraction", "units": "1"},
    "lam_min": {"long_name": "critical coupling lambda_min (mill fraction reaches 1/2)", "units": "1"},
    "lam_min_err": {"long_name": "uncertainty of lam_min", "units": "1"},
    "lam_min_best": {"long_name": "smallest lam_min over the small collision angles", "units": "1"},
    "lam_min_best_err": {"long_name": "uncertainty of lam_min_best", "units": "1"},
    "lam_min_best_theta": {"long_name": "collision angle of lam_min_best", "units": "rad"},
    "lam_min_theory": {"long_name": "lambda_min of the constant-density theory", "units": "1"},
    "orbit_radius_theory": {"long_name": "mill orbit radius d*/2 of the theory", "units": "1", "comment": "l_a"},
    "flock_radius": {"long_name": "flock radius used by the theory", "units": "1", "comment": "units of l_a"},
    "collapse_x": {"long_name": "collapse abscissa C/l - 1", "units": "1"},
    "collapse_y": {"long_name": "collapse ordinate N lam_min / v^2", "units": "1"},
    "collapse_y_err": {"long_name": "uncertainty of collapse_y", "units": "1"},
    "collapse_y_theory": {"long_name": "collapse ordinate of the theory", "units": "1"},
    "gamma_slope": {"long_name": "late-window slope mu of gamma(r)", "units": "1"},
    "gamma_slope_err": {"long_name": "spread of the gamma(r) slope over the late snapshots", "units": "1"},
}

#: collision angles up to this (rad) count as "small theta" for lam_min
SMALL_THETA = 0.5
#: gamma(r) slopes are computed only for stores with at least this many snapshots per cell
MIN_GAMMA_SNAPSHOTS = 8


def _grid_dims(ds: xr.Dataset) -> list[str]:
    return [d for d in ds["diverged"].dims]


def _param_dims(ds: xr.Dataset) -> list[str]:
    """Grid dims that are model parameters besides theta, lam and seed (C, l, alpha, N, ...)."""
    return [d for d in _grid_dims(ds) if d not in ("theta", "lam", "seed")]


def _cell_stats(series: np.ndarray, times: np.ndarray, thresholds: ClassifierThresholds) -> np.ndarray:
    s = window_statistics(series, times, thresholds)
    ax = np.asarray(series[..., INDEX["com_a_x"]], dtype=np.float64)
    bx = np.asarray(series[..., INDEX["com_b_x"]], dtype=np.float64)
    excursion = np.max(ax - 0.5 * (ax + bx), axis=-1)  # largest x of swarm A relative to the midpoint
    return np.stack([s["polarization"], s["angular_momentum"], excursion], -1).astype(np.float32)


def classify_dataset(ds: xr.Dataset, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> xr.Dataset:
    """Lazy per-cell results [grid...]: outcome (int8 ``Outcome``), flags (uint8 ``FLAG_*``),
    polarization_late, angular_momentum_late (mean |L|), excursion (the largest x reached by the
    rightward-moving swarm A's centre of mass relative to the midpoint of the two centres of mass,
    over the whole run: paper Fig. 5b; length), and per-parameter-cell fractions over seeds
    ``outcome_fraction [grid - seed, kind]`` (kind = scatter, mill, flock, diverged).
    """
    times = np.asarray(ds["time"].values, dtype=np.float64)
    series = ds["series"]
    if series.chunks is not None:
        series = series.chunk({"time": -1, "feature": -1})
    core = [["time", "feature"]]
    outcome = xr.apply_ufunc(
        classify, series, input_core_dims=core, kwargs={"times": times, "thresholds": thresholds},
        dask="parallelized", output_dtypes=[np.int8],
    )  # fmt: skip
    flag = xr.apply_ufunc(
        flags, series, input_core_dims=core, kwargs={"times": times, "thresholds": thresholds},
        dask="parallelized", output_dtypes=[np.uint8],
    )  # fmt: skip
    stats = xr.apply_ufunc(
        _cell_stats, series, input_core_dims=core, output_core_dims=[["stat"]],
        kwargs={"times": times, "thresholds": thresholds}, dask="parallelized", output_dtypes=[np.float32],
        dask_gufunc_kwargs={"output_sizes": {"stat": 3}},
    )  # fmt: skip
    # cells not run yet (a partial store): outcome NOT_RUN, no flags, NaN statistics, and left
    # out of the fractions (over the seeds that ran; NaN where none did)
    from sweepengine.store import cells_done

    done = cells_done(ds)
    outcome = xr.where(done, outcome, np.int8(NOT_RUN)).astype(np.int8)
    flag = xr.where(done, flag, np.uint8(0)).astype(np.uint8)
    stats = stats.where(done)
    fractions = xr.concat([(outcome == k).where(done).mean("seed") for k in Outcome], dim="kind")
    fractions = fractions.transpose(..., "kind")
    out = xr.Dataset(
        {
            "outcome": outcome,
            "flags": flag,
            "done": done,
            "polarization_late": stats.isel(stat=0),
            "angular_momentum_late": stats.isel(stat=1),
            "excursion": stats.isel(stat=2),
            "outcome_fraction": fractions.astype(np.float32),
        }
    )
    out = out.assign_coords(kind=OUTCOME_NAMES)
    out.attrs["thresholds"] = json.dumps(thresholds.__dict__)
    out.attrs["outcome_codes"] = json.dumps({"not_run": NOT_RUN} | {o.name.lower(): int(o) for o in Outcome})
    return out


def _flock_radii(ds: xr.Dataset, sel: dict) -> tuple[float, float, str]:
    """Equivalent disk radii of swarms A and B from the t = 0 snapshot, else the nominal R_max."""
    n_a = int(sel.get("N", 10))
    n_b = int(sel.get("N_B", n_a))
    if "snapshot_x" in ds:
        first = {d: 0 for d in ("theta", "lam", "seed") if d in ds["snapshot_x"].dims}
        x0 = np.asarray(ds["snapshot_x"].sel(sel).isel(first).isel(snap_time=0).values)
        a, b = x0[:n_a], x0[n_a : n_a + n_b]
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            how = "equivalent disks of the stored relaxed flocks (t = 0 snapshot), R = sqrt(2 <r^2>)"
            return theory.equivalent_radius(a), theory.equivalent_radius(b), how
    how = "nominal R_max of docs/physics.md §2 (no snapshots stored; valid for C = 10/9, l = 0.75 only)"
    return float(theory.nominal_radius(n_a)), float(theory.nominal_radius(n_b)), how


def theory_dataset(ds: xr.Dataset) -> xr.Dataset:
    """Constant-density predictions per parameter cell: lam_min_theory, orbit_radius_theory, radius."""
    dims = _param_dims(ds)
    shape = tuple(ds.sizes[d] for d in dims)
    beta = float(ds.attrs.get("fixed", {}).get("beta", 5.0))
    lam_t = np.full(shape, np.nan)
    orbit = np.full(shape, np.nan)
    radius = np.full(shape, np.nan)
    how = ""
    for idx in np.ndindex(*shape):
        sel = {d: ds[d].values[i] for d, i in zip(dims, idx, strict=True)}
        R, R_b, how = _flock_radii(ds, sel)
        N1 = int(sel["N"])
        N2 = int(sel.get("N_B", N1))
        a1 = float(sel["alpha"])
        a2 = float(sel.get("alpha_B", a1))
        try:
            if N1 == N2 and a1 == a2:
                t = theory.symmetric_threshold(N1, a1, beta, float(sel["C"]), float(sel["l"]), R=R)
            else:
                t = theory.asymmetric_threshold(
                    N1, N2, a1, a2, beta, float(sel["C"]), float(sel["l"]), R1=R, R2=R_b, require_rotation=False
                )
        except (ValueError, RuntimeError):
            continue
        lam_t[idx], orbit[idx], radius[idx] = t.lam_min, t.orbit_radius, R
    coords = {d: ds[d].values for d in dims}
    out = xr.Dataset(
        {
            "lam_min_theory": (dims, lam_t),
            "orbit_radius_theory": (dims, orbit),
            "flock_radius": (dims, radius),
        },
        coords=coords,
    )
    out.attrs["theory_radius"] = how
    return out


def lam_min_dataset(cells: xr.Dataset, ds: xr.Dataset, max_theta: float = SMALL_THETA) -> xr.Dataset:
    """lam_min [theta, params...] from the (computed) mill fractions, and its minimum over small theta."""
    frac = cells["outcome_fraction"].sel(kind="mill").transpose(..., "lam").compute()
    lam = np.asarray(frac["lam"].values, dtype=np.float64)
    value, err = fits.lam_min_from_fractions(lam, frac.values, n_replicas=ds.sizes["seed"])
    dims = [d for d in frac.dims if d != "lam"]
    coords = {d: frac[d].values for d in dims}
    lm = xr.DataArray(value, dims=dims, coords=coords)
    le = xr.DataArray(err, dims=dims, coords=coords)
    small = lm["theta"].values <= max_theta
    out = xr.Dataset({"lam_min": lm, "lam_min_err": le})
    if small.any():
        sub, sub_err = lm.isel(theta=np.flatnonzero(small)), le.isel(theta=np.flatnonzero(small))
        axis = sub.dims.index("theta")
        best, best_err, k = fits.minimise_over(sub.values, sub_err.values, axis=axis)
        rest = [d for d in sub.dims if d != "theta"]
        out["lam_min_best"] = (rest, best)
        out["lam_min_best_err"] = (rest, best_err)
        out["lam_min_best_theta"] = (rest, np.where(np.isnan(best), np.nan, sub["theta"].values[k]))
    out.attrs["small_theta_max"] = max_theta
    return out


def analyze(
    ds: xr.Dataset, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS, max_theta: float = SMALL_THETA
) -> xr.Dataset:
    """The full analysis Dataset (per-cell variables stay lazy; lam_min and theory are small)."""
    cells = classify_dataset(ds, thresholds)
    lm = lam_min_dataset(cells, ds, max_theta)
    th = theory_dataset(ds)
    out = xr.merge([cells, lm, th], combine_attrs="override")
    out.attrs.update(cells.attrs)
    out.attrs["theory_radius"] = th.attrs["theory_radius"]
    out.attrs["small_theta_max"] = max_theta
    beta = float(ds.attrs.get("fixed", {}).get("beta", 5.0))
    if "lam_min_best" in out:
        best = out["lam_min_best"]
        C, l, N, alpha = (xr.broadcast(out[k], best)[0].transpose(*best.dims) for k in ("C", "l", "N", "alpha"))
        x, y = fits.collapse(best.values, N.values, alpha.values, beta, C.values, l.values)
        dims = best.dims
        xb = xr.DataArray(x, dims=dims, coords=best.coords)
        yb = xr.DataArray(y, dims=dims, coords=best.coords)
        out["collapse_x"] = xb
        out["collapse_y"] = yb
        out["collapse_y_err"] = out["lam_min_best_err"] * out["N"] * beta / out["alpha"]
        yt = out["lam_min_theory"] * out["N"] * beta / out["alpha"]
        out["collapse_y_theory"] = yt
        out.attrs["collapse_spread"] = fits.collapse_spread(xb.values, yb.values)
        try:
            fit = fits.fit_power_law(xb.values, yb.values)
            out.attrs["collapse_fit"] = json.dumps(fit.__dict__)
        except ValueError:
            out.attrs["collapse_fit"] = json.dumps(None)
    if "snapshot_x" in ds and ds.sizes["snap_time"] >= MIN_GAMMA_SNAPSHOTS:
        out["gamma_slope"], out["gamma_slope_err"] = _gamma_slopes(ds)
    return _cf_attrs(out)


def _cf_attrs(out: xr.Dataset) -> xr.Dataset:
    """Every variable and coordinate of ``out`` with long_name and units; CF flag attributes on
    ``outcome`` (flag_values / flag_meanings, NOT_RUN included) and ``flags`` (flag_masks)."""
    from sweepengine.store import VARIABLE_ATTRS, with_cf_attrs

    with_cf_attrs(out, VARIABLE_ATTRS | ANALYSIS_ATTRS)
    out["outcome"].attrs["flag_values"] = np.array([NOT_RUN] + [int(o) for o in Outcome], dtype=np.int8)
    out["outcome"].attrs["flag_meanings"] = " ".join(["not_run"] + OUTCOME_NAMES)
    out["flags"].attrs["flag_masks"] = np.array(list(FLAG_NAMES), dtype=np.uint8)
    out["flags"].attrs["flag_meanings"] = " ".join(FLAG_NAMES.values())
    return out


def _gamma_cell(x: np.ndarray, n_a: np.ndarray, n_b: np.ndarray) -> np.ndarray:
    """[..., 2] (mean slope, std over the late snapshots) for snapshots x [..., snap, agent, 2]."""
    flat = x.reshape((-1,) + x.shape[-3:])
    na = np.broadcast_to(n_a, x.shape[:-3]).reshape(-1)
    nb = np.broadcast_to(n_b, x.shape[:-3]).reshape(-1)
    out = np.full((flat.shape[0], 2), np.nan, dtype=np.float32)
    late = slice(flat.shape[1] - max(2, flat.shape[1] // 4), None)
    for i in range(flat.shape[0]):
        labels = np.full(flat.shape[2], -1)
        labels[: na[i]] = 0
        labels[na[i] : na[i] + nb[i]] = 1
        mu, err, _ = slope_over_time(flat[i, late], labels)
        out[i] = mu, err
    return out.reshape(x.shape[:-3] + (2,))


def _gamma_slopes(ds: xr.Dataset) -> tuple[xr.DataArray, xr.DataArray]:
    """Late-window gamma(r) slope mu and its spread over snapshots, per cell (lazy)."""
    snap = ds["snapshot_x"]
    if snap.chunks is not None:
        snap = snap.chunk({"snap_time": -1, "agent": -1, "xy": -1})
    n_b = ds["N_B"] if "N_B" in ds.dims else ds["N"]
    res = xr.apply_ufunc(
        _gamma_cell, snap, ds["N"], n_b, input_core_dims=[["snap_time", "agent", "xy"], [], []],
        output_core_dims=[["stat"]], dask="parallelized", output_dtypes=[np.float32],
        dask_gufunc_kwargs={"output_sizes": {"stat": 2}},
    )  # fmt: skip
    return res.isel(stat=0), res.isel(stat=1)


def write(path: str | os.PathLike, result: xr.Dataset, group: str = "analysis") -> None:
    """Store ``result`` in the analysis group of the campaign store at ``path`` (raw data untouched)."""
    from sweepengine.store import write_analysis

    clean = result.copy()
    for name in clean.variables:
        clean[name].encoding = {}
    write_analysis(path, clean, group=group)


def run(
    path: str | os.PathLike,
    thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS,
    group: str = "analysis",
    partial: bool = False,
):
    """Open the store, analyse it lazily, write the analysis group, and return the analysis Dataset.

    A store whose campaign is not finished is refused (``IncompleteStore``: ``k of n cells
    done``) unless ``partial``: then the finished cells are analysed and the rest get the outcome
    ``NOT_RUN`` (``done`` False, NaN statistics, left out of the fractions).
    """
    from sweepengine.store import cells_done, open_analysis, open_campaign

    ds = open_campaign(path)
    done = cells_done(ds)
    k, n = int(done.sum()), int(done.size)
    if k < n and not partial:
        raise IncompleteStore(
            f"{path}: {k} of {n} cells done; finish the run (sweepengine run ... --store {path}) "
            "or analyse the finished cells only with --partial"
        )
    write(path, analyze(ds, thresholds), group=group)
    return open_analysis(path, group=group)


def summary(an) -> str:
    """A few lines: outcome counts, lam_min per parameter cell against theory, collapse fit."""
    oc = np.asarray(an["outcome"].values)
    counts = [f"{o.name.lower()} {int((oc == o).sum())}" for o in Outcome]
    if (oc == NOT_RUN).any():
        counts.append(f"not run {int((oc == NOT_RUN).sum())} (of {oc.size} cells)")
    lines = ["outcomes: " + ", ".join(counts)]
    fl = np.asarray(an["flags"].values)
    lines.append(
        "flagged cells: " + ", ".join(f"{name} {int((fl & bit != 0).sum())}" for bit, name in FLAG_NAMES.items())
    )
    if "lam_min_best" in an:
        best = an["lam_min_best"]
        for idx in np.ndindex(*best.shape):
            sel = {d: best[d].values[i] for d, i in zip(best.dims, idx, strict=True)}
            label = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sel.items())
            lm, err = float(best.values[idx]), float(an["lam_min_best_err"].values[idx])
            th = float(an["lam_min_theory"].sel(sel).values)
            lines.append(f"lam_min {label}: {lm:.4g} +- {err:.2g} (theory {th:.4g})")
        lines.append(f"collapse spread {an.attrs.get('collapse_spread')}, fit {an.attrs.get('collapse_fit')}")
    return "\n".join(lines)
