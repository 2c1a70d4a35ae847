"""Lazy Dask analysis of a campaign store: outcomes, fractions, lam_min, theory, collapse, gamma(r).

docs/physics.md §3-§5. Input: the campaign Dataset of ``sweepengine.store.open_campaign`` (dims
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
    outcome_fractions,
    window_statistics,
)
from sweepengine.analysis.mixing import slope_over_time
from sweepengine.features import INDEX, flock_radius
from sweepengine.outcomes import lam_min_counts

OUTCOME_NAMES = [o.name.lower() for o in Outcome]
#: outcome code of a cell whose work unit has not been computed (``analyze(..., partial)``): kept
#: outside the classifier's ``Outcome`` codes (all >= 0), so that it can never read as one of them
#: and any outcome the classifier adds later cannot collide with it
NOT_RUN = -1


class IncompleteStore(ValueError):
    """The store's campaign has cells not computed yet (analyse them with ``partial=True``)."""


#: CF long_name and units of the analysis variables not set where they are made (``_attrs``);
#: coordinates get the store's table (``sweepengine.store.VARIABLE_ATTRS``)
ANALYSIS_ATTRS: dict[str, dict[str, str]] = {
    "done": {"long_name": "cell computed (its work unit is finished)", "units": "1"},
    "kind": {"long_name": "outcome of outcome_fraction", "units": "1"},
}


#: collision angles up to this (rad) count as "small theta": the paper's theory applies there, and the
#: headline lam_min (``lam_min_best``: the collapse, the comparison with theory) is taken over them
SMALL_THETA = 0.1
#: gamma(r) slopes are computed only for stores with at least this many snapshots per cell
MIN_GAMMA_SNAPSHOTS = 8


def _grid_dims(ds: xr.Dataset) -> list[str]:
    return [d for d in ds["diverged"].dims]


def _param_dims(ds: xr.Dataset) -> list[str]:
    """Grid dims that are model parameters besides theta, lam and seed (C, l, alpha, N, ...)."""
    return [d for d in _grid_dims(ds) if d not in ("theta", "lam", "seed")]


def _attrs(da: xr.DataArray, units: str, long_name: str) -> xr.DataArray:
    """``da`` with CF-style ``units`` and ``long_name`` attributes."""
    da.attrs.update(units=units, long_name=long_name)
    return da


def _cell_stats(series: np.ndarray, times: np.ndarray, thresholds: ClassifierThresholds) -> np.ndarray:
    s = window_statistics(series, times, thresholds)
    ax = np.asarray(series[..., INDEX["com_a_x"]], dtype=np.float64)
    bx = np.asarray(series[..., INDEX["com_b_x"]], dtype=np.float64)
    excursion = np.max(ax - 0.5 * (ax + bx), axis=-1)  # largest x of swarm A relative to the midpoint
    return np.stack([s["polarization"], s["angular_momentum"], excursion], -1).astype(np.float32)


def _snapshot_radii(x0: np.ndarray, n_a: np.ndarray, n_b: np.ndarray) -> np.ndarray:
    """[..., 2] equivalent radii of swarms A, B from positions x0 [..., agent, 2]."""
    agent = np.arange(x0.shape[-2])
    n_a = np.asarray(n_a)[..., None]
    in_b = (agent >= n_a) & (agent < n_a + np.asarray(n_b)[..., None])
    a = np.where((agent < n_a)[..., None], x0, np.nan)
    b = np.where(in_b[..., None], x0, np.nan)
    return np.stack([flock_radius(a), flock_radius(b)], -1).astype(np.float32)


def _radii_source(ds: xr.Dataset) -> str | None:
    """Where ``cell_radii`` takes the flock radii from: "flock_radius" (a finite value recorded by
    the engine), else "snapshot" (the t = 0 snapshot), else None."""
    if "flock_radius" in ds and bool(np.isfinite(ds["flock_radius"]).any()):
        return "flock_radius"
    return "snapshot" if "snapshot_x" in ds else None


def cell_radii(ds: xr.Dataset) -> xr.DataArray | None:
    """The relaxed flocks' equivalent radii [grid..., swarm] of every cell: the store's ``flock_radius``
    (recorded by the engine), else ``features.flock_radius`` of the t = 0 snapshot (NaN in cells not
    run yet, whose unwritten snapshots would read as radius 0); None if neither."""
    from sweepengine.store import cells_done

    source = _radii_source(ds)
    if source is None:
        return None
    if source == "flock_radius":
        return ds["flock_radius"]
    n_b = ds["N_B"] if "N_B" in ds.dims else ds["N"]
    return xr.apply_ufunc(
        _snapshot_radii, ds["snapshot_x"].isel(snap_time=0), ds["N"], n_b,
        input_core_dims=[["agent", "xy"], [], []], output_core_dims=[["swarm"]], dask="parallelized",
        output_dtypes=[np.float32], dask_gufunc_kwargs={"output_sizes": {"swarm": 2}},
    ).where(cells_done(ds))  # fmt: skip


def _classify(series, radius, residual, times, thresholds, use_radius):
    r = radius if use_radius else None
    return classify(series, times, thresholds, flock_radius=r, relax_residual=residual)


def _flags(series, radius, residual, times, thresholds, use_radius):
    r = radius if use_radius else None
    return flags(series, times, thresholds, flock_radius=r, relax_residual=residual)


def classify_dataset(ds: xr.Dataset, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> xr.Dataset:
    """Lazy per-cell results [grid...]: outcome (int8 ``Outcome``), flags (uint8 ``FLAG_*``),
    polarization_late, angular_momentum_late (mean |L|), excursion (the largest x reached by the
    rightward-moving swarm A's centre of mass relative to the midpoint of the two centres of mass,
    over the whole run: paper Fig. 5b; length), and per-parameter-cell fractions over seeds
    ``outcome_fraction [grid - seed, kind]`` (kind = the ``Outcome`` names; over the counted
    replicas, UNRELAXED ones left out). The classifier gets each cell's flock radii
    (``cell_radii``) and relaxation residuals where the store has them.
    """
    times = np.asarray(ds["time"].values, dtype=np.float64)
    series = ds["series"]
    if series.chunks is not None:
        series = series.chunk({"time": -1, "feature": -1})
    nan2 = xr.full_like(ds["diverged"], np.nan, dtype=np.float32).expand_dims(swarm=2, axis=-1)
    radius = cell_radii(ds)
    use_radius = radius is not None
    radius = nan2 if radius is None else radius
    residual = ds["relax_residual"] if "relax_residual" in ds else nan2
    radius, residual = (a.chunk({"swarm": -1}) if a.chunks is not None else a for a in (radius, residual))
    core = [["time", "feature"], ["swarm"], ["swarm"]]
    kw = {"times": times, "thresholds": thresholds, "use_radius": use_radius}
    outcome = xr.apply_ufunc(
        _classify, series, radius, residual, input_core_dims=core, kwargs=kw, dask="parallelized",
        output_dtypes=[np.int8],
    )  # fmt: skip
    flag = xr.apply_ufunc(
        _flags, series, radius, residual, input_core_dims=core, kwargs=kw, dask="parallelized",
        output_dtypes=[np.uint8],
    )  # fmt: skip
    stats = xr.apply_ufunc(
        _cell_stats, series, input_core_dims=[core[0]], output_core_dims=[["stat"]],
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
    if outcome.chunks is not None:  # a unit may hold part of a cell's replicas (cells_per_unit < seeds)
        outcome = outcome.chunk({"seed": -1})
    fractions = xr.apply_ufunc(
        outcome_fractions, outcome, input_core_dims=[["seed"]], output_core_dims=[["kind"]], dask="parallelized",
        output_dtypes=[np.float64], dask_gufunc_kwargs={"output_sizes": {"kind": len(Outcome)}},
    )  # fmt: skip
    codes = ", ".join(f"{int(o)} {o.name.lower()}" for o in Outcome)
    bits = ", ".join(f"{b} {n}" for b, n in FLAG_NAMES.items())
    out = xr.Dataset(
        {
            "outcome": _attrs(outcome, "1", f"collision outcome code ({NOT_RUN} not_run, {codes})"),
            "flags": _attrs(flag, "1", f"suspect-cell bit mask ({bits})"),
            "done": done,
            "polarization_late": _attrs(stats.isel(stat=0), "1", "mean polarization over the late window"),
            "angular_momentum_late": _attrs(
                stats.isel(stat=1), "1", "mean absolute normalised angular momentum over the late window"
            ),
            "excursion": _attrs(
                stats.isel(stat=2), "l_a", "largest x of swarm A's centre of mass relative to the two centres' midpoint"
            ),
            "outcome_fraction": _attrs(
                fractions.astype(np.float32), "1", "fraction of counted replicas (unrelaxed left out) per outcome"
            ),
        }
    )
    out = out.assign_coords(kind=OUTCOME_NAMES)
    out.attrs["thresholds"] = json.dumps(thresholds.__dict__)
    out.attrs["outcome_codes"] = json.dumps({"not_run": NOT_RUN} | {o.name.lower(): int(o) for o in Outcome})
    return out


def _no_radii(ds: xr.Dataset) -> str:
    """Why a store gives the theory no flock radii: no cell finished yet, none of the finished ones
    holds a radius, or the store records none."""
    from sweepengine.store import cells_done

    done = cells_done(ds)
    k, n = int(done.sum()), int(done.size)
    if k == 0:
        return f"no finished cell has flock radii yet (0 of {n} cells done): no theory"
    if "flock_radius" in ds or "snapshot_x" in ds:
        return f"no finite flock radius in the {k} finished cells (of {n}): no theory"
    return "no flock radii in the store (neither flock_radius nor snapshots): no theory"


def parameter_radii(ds: xr.Dataset) -> tuple[np.ndarray | None, list[str], str]:
    """Mean flock radius [params..., 2] (swarms A, B) over each parameter cell's theta, lam and seeds,
    the param dims, and a sentence saying where it came from (None and why when the store has no radii:
    ``_no_radii``)."""
    dims = _param_dims(ds)
    radius = cell_radii(ds)
    if radius is None:
        return None, dims, _no_radii(ds)
    how = "flock_radius recorded by the engine" if _radii_source(ds) == "flock_radius" else "the t = 0 snapshot"
    mean = radius.mean([d for d in ("theta", "lam", "seed") if d in radius.dims]).transpose(*dims, ...)
    values = np.asarray(mean.values, dtype=np.float64)
    if not np.isfinite(values).any():  # e.g. the t = 0 snapshots of cells not run yet
        return None, dims, _no_radii(ds)
    what = "equivalent disks R = sqrt(2 <r^2>) of the relaxed flocks actually simulated"
    return values, dims, f"{what} (from {how}; mean over theta, lam, seeds)"


def theory_dataset(ds: xr.Dataset) -> xr.Dataset:
    """Constant-density predictions per parameter cell from the flocks simulated there: lam_min_theory,
    orbit_radius_theory, and the theory's inputs theory_radius, theory_density [params..., swarm]."""
    radii, dims, how = parameter_radii(ds)
    beta = float(ds.attrs.get("fixed", {}).get("beta", 5.0))
    return theory_from_radii({d: ds[d].values for d in dims}, radii, beta, how)


def theory_from_radii(coords: dict[str, np.ndarray], radii: np.ndarray | None, beta: float, how: str) -> xr.Dataset:
    """The constant-density theory per parameter cell (``theory_dataset``'s variables, [params...]).

    coords: param dim -> values, in dim order (N, alpha, C, l and, where present, N_B, alpha_B
    give each cell's parameters); radii [params..., 2] the mean equivalent disk radii (l_a) of the
    cell's simulated flocks A, B, or None (then every prediction is NaN); beta the friction
    coefficient; how: where the radii came from (attribute ``theory_radius``). Grid stores
    (``theory_dataset``) and search stores (``search_pipeline``) both come here.
    """
    dims = list(coords)
    shape = tuple(len(coords[d]) for d in dims)
    lam_t = np.full(shape, np.nan)
    orbit = np.full(shape, np.nan)
    radius = np.full(shape + (2,), np.nan) if radii is None else radii
    density = np.full(shape + (2,), np.nan)
    for idx in np.ndindex(*shape):
        sel = {d: coords[d][i] for d, i in zip(dims, idx, strict=True)}
        N1 = int(sel["N"])
        N2 = int(sel.get("N_B", N1))
        a1 = float(sel["alpha"])
        a2 = float(sel.get("alpha_B", a1))
        R, R_b = radius[idx]
        if not (np.isfinite(R) and np.isfinite(R_b) and R > 0 and R_b > 0):
            continue
        density[idx] = theory.disk_density(N1, R), theory.disk_density(N2, R_b)
        try:
            if N1 == N2 and a1 == a2:
                t = theory.symmetric_threshold(N1, a1, beta, float(sel["C"]), float(sel["l"]), R=0.5 * (R + R_b))
            else:
                t = theory.asymmetric_threshold(
                    N1, N2, a1, a2, beta, float(sel["C"]), float(sel["l"]), R1=R, R2=R_b, require_rotation=False
                )
        except (ValueError, RuntimeError):
            continue
        lam_t[idx], orbit[idx] = t.lam_min, t.orbit_radius
    out = xr.Dataset(
        {
            "lam_min_theory": _attrs(xr.DataArray(lam_t, dims=dims), "1", "constant-density theory lam_min"),
            "orbit_radius_theory": _attrs(xr.DataArray(orbit, dims=dims), "l_a", "theory orbit radius d*/2 at lam_min"),
            "theory_radius": _attrs(
                xr.DataArray(radius, dims=dims + ["swarm"]), "l_a", "equivalent disk radius of the simulated flocks"
            ),
            "theory_density": _attrs(
                xr.DataArray(density, dims=dims + ["swarm"]), "l_a-2", "agents per unit area of the theory's disk"
            ),
        },
        coords=dict(coords) | {"swarm": ["A", "B"]},
    )
    out.attrs["theory_radius"] = how
    return out


def _extreme_over_theta(lm: xr.Dataset, mask: np.ndarray) -> dict[str, tuple]:
    """Minimum of lam_min over the theta where ``mask``, with its interval and theta [params...]."""
    sub = lm.isel(theta=np.flatnonzero(mask))
    axis = sub["lam_min"].dims.index("theta")
    best, _, k = fits.minimise_over(sub["lam_min"].values, sub["lam_min"].values, axis=axis)
    take = lambda name: np.take_along_axis(sub[name].values, np.expand_dims(k, axis), axis).squeeze(axis)  # noqa: E731
    rest = [d for d in sub["lam_min"].dims if d != "theta"]
    found = np.isfinite(best)
    return {
        "": (rest, best),
        "_lo": (rest, np.where(found, take("lam_min_lo"), np.nan)),
        "_hi": (rest, np.where(found, take("lam_min_hi"), np.nan)),
        "_err": (rest, np.where(found, take("lam_min_err"), np.nan)),
        "_theta": (rest, np.where(found, sub["theta"].values[k], np.nan)),
    }


def lam_min_dataset(cells: xr.Dataset, ds: xr.Dataset, max_theta: float = SMALL_THETA) -> xr.Dataset:
    """lam_min(theta) [theta, params...] with its bootstrap interval, and two summaries per parameter cell.

    ``lam_min`` is where the mill fraction over replicas first reaches 1/2 (``fits``), with
    ``lam_min_lo``/``lam_min_hi`` the 68 % bootstrap interval over replicas that includes the grid
    spacing (``fits.lam_min_bootstrap``) and ``lam_min_err`` the older analytic estimate.
    ``lam_min_best*`` is the smallest lam_min over theta <= ``max_theta`` (the small angles where
    the theory applies) with the theta it came from; ``lam_min_all*`` the smallest over every theta.
    """
    outcome = cells["outcome"]
    order = [d for d in outcome.dims if d not in ("lam", "seed")] + ["lam", "seed"]
    oc = np.asarray(outcome.transpose(*order).values)
    lam = np.asarray(ds["lam"].values, dtype=np.float64)
    mill, counted = lam_min_counts(oc)
    value, lo, hi = fits.lam_min_bootstrap(lam, mill, counted)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = mill.sum(-1) / counted.sum(-1)
    _, err = fits.lam_min_from_fractions(lam, frac, n_replicas=oc.shape[-1])
    dims = order[:-2]
    coords = {d: ds[d].values for d in dims}
    lm = xr.Dataset(
        {
            "lam_min": _attrs(xr.DataArray(value, dims=dims, coords=coords), "1", "lam_min (mill fraction 1/2)"),
            "lam_min_lo": _attrs(xr.DataArray(lo, dims=dims, coords=coords), "1", "lam_min 68 % interval, lower end"),
            "lam_min_hi": _attrs(xr.DataArray(hi, dims=dims, coords=coords), "1", "lam_min 68 % interval, upper end"),
            "lam_min_err": _attrs(
                xr.DataArray(err, dims=dims, coords=coords), "1", "lam_min uncertainty (grid and binomial)"
            ),
        }
    )
    return add_theta_extremes(lm, max_theta)


def add_theta_extremes(lm: xr.Dataset, max_theta: float = SMALL_THETA) -> xr.Dataset:
    """``lm`` with the summaries of lam_min over theta per parameter cell [params...]:
    ``lam_min_best`` (smallest lam_min over theta <= ``max_theta``) and ``lam_min_all`` (over every
    theta), each with ``_lo``, ``_hi``, ``_err`` and ``_theta`` (rad) of the cell it came from.

    ``lm`` holds lam_min, lam_min_lo, lam_min_hi, lam_min_err [theta, params...] (NaN where a
    cell has no lam_min: it never wins); grid stores (``lam_min_dataset``) and search stores
    (``search_pipeline``) both come here.
    """
    theta = lm["theta"].values
    for name, mask, words in (
        ("lam_min_best", theta <= max_theta, f"smallest lam_min over theta <= {max_theta:g}"),
        ("lam_min_all", np.ones(len(theta), bool), "smallest lam_min over all theta"),
    ):
        if not mask.any():
            continue
        for suffix, (rest, values) in _extreme_over_theta(lm, mask).items():
            unit = "rad" if suffix == "_theta" else "1"
            long = {"": words, "_theta": f"theta of the {words}"}.get(suffix, f"{words}: {suffix[1:]}")
            lm[name + suffix] = _attrs(xr.DataArray(values, dims=rest), unit, long)
    lm.attrs["small_theta_max"] = max_theta
    return lm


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
    add_collapse(out, beta)
    if "snapshot_x" in ds and ds.sizes["snap_time"] >= MIN_GAMMA_SNAPSHOTS:
        mu, mu_err = _gamma_slopes(ds)
        out["gamma_slope"] = _attrs(mu, "1", "late-window slope of log gamma(r) against log r")
        out["gamma_slope_err"] = _attrs(mu_err, "1", "spread of the gamma(r) slope over late snapshots")
    return _cf_attrs(out)


def add_collapse(out: xr.Dataset, beta: float, interval: str = "68 % interval") -> xr.Dataset:
    """``out`` with the scaling collapse of its small-theta lam_min (in place; nothing without
    ``lam_min_best``): collapse_x = C/l - 1 and collapse_y = N lam_min_best / v^2 (v^2 = alpha/beta,
    ``fits.collapse``) [params...], collapse_y_err, _lo, _hi from lam_min_best's, collapse_y_theory
    from lam_min_theory, and the attributes collapse_spread and collapse_fit (JSON power law or
    null). ``interval`` names what lam_min_best_lo/_hi are (in the long names)."""
    if "lam_min_best" not in out:
        return out
    best = out["lam_min_best"]
    C, l, N, alpha = (xr.broadcast(out[k], best)[0].transpose(*best.dims) for k in ("C", "l", "N", "alpha"))
    x, y = fits.collapse(best.values, N.values, alpha.values, beta, C.values, l.values)
    dims = best.dims
    xb = _attrs(xr.DataArray(x, dims=dims, coords=best.coords), "1", "repulsion at contact C/l - 1")
    yb = _attrs(xr.DataArray(y, dims=dims, coords=best.coords), "1", "N lam_min / v^2 (small theta)")
    out["collapse_x"] = xb
    out["collapse_y"] = yb
    scale = out["N"] * beta / out["alpha"]
    out["collapse_y_err"] = _attrs(out["lam_min_best_err"] * scale, "1", "uncertainty of N lam_min / v^2")
    out["collapse_y_lo"] = _attrs(out["lam_min_best_lo"] * scale, "1", f"N lam_min / v^2, {interval} low")
    out["collapse_y_hi"] = _attrs(out["lam_min_best_hi"] * scale, "1", f"N lam_min / v^2, {interval} high")
    out["collapse_y_theory"] = _attrs(out["lam_min_theory"] * scale, "1", "theory N lam_min / v^2")
    # the theory (so the collapse) has no delay or noise: spread and fit over tau = noise = 0 only
    plain = [d for d in ("tau", "noise") if d in dims]
    keep = xr.ones_like(xb, dtype=bool)
    for d in plain:
        keep = keep & (out[d] == 0.0)
    xs, ys = xb.where(keep), yb.where(keep)  # NaN elsewhere: left out of spread and fit
    notes = [f"spread and fit over {' and '.join(f'{d} = 0' for d in plain)} only (the theory's case)"] if plain else []
    out.attrs["collapse_spread"] = fits.collapse_spread(xs.values, ys.values)
    if not np.isfinite(out.attrs["collapse_spread"]):
        notes.append("no spread: it needs two finite lam_min at one C/l (several N or alpha)")
    try:
        fit = fits.fit_power_law(xs.values, ys.values)
        out.attrs["collapse_fit"] = json.dumps(fit.__dict__)
        if fit.n_points <= 2:
            notes.append("fit through two points: no error estimate (a_err, b_err NaN)")
    except ValueError as exc:
        out.attrs["collapse_fit"] = json.dumps(None)
        notes.append(f"no power-law fit: {exc}")
    out.attrs["collapse_note"] = "; ".join(notes)  # why a value above is NaN / null ("" when none is)
    return out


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


def _label(sel: dict) -> str:
    return " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sel.items())


def no_lam_min_reason(lam: np.ndarray, mill_fraction: np.ndarray, level: float = 0.5) -> str:
    """Why a minimum of lam_min over some theta is NaN, from the mill fractions [T, L] of those theta
    over the lam grid [L] (``outcome_fraction`` of mill: over the counted replicas, NaN where none).

    Below the grid if the fraction is already >= 1/2 at the smallest lam at one theta (lam_min lies
    below it: the search's ``captures_at_low``); above the grid if it stays below 1/2 over the whole
    grid, every (theta, lam) counted (the search's ``scatters_at_high``); not determined where it
    reaches 1/2 just above, or stays below 1/2 around, a (theta, lam) with no counted replica (a
    partial store); or no counted replica at all.
    """
    lam = np.asarray(lam, dtype=np.float64)
    f = np.asarray(mill_fraction, dtype=np.float64).reshape(-1, len(lam))
    counted = np.isfinite(f)
    if not counted.any():
        return "no counted replica (no finished cell, or every flock unrelaxed)"
    reached = np.nan_to_num(f, nan=-1.0) >= level
    if reached[:, 0].any():
        return f"below the grid (mill fraction >= 1/2 at lam = {lam[0]:g}, the smallest)"
    if reached.any():
        k = int(np.argmax(reached[reached.any(-1)][0]))
        return f"not determined (mill fraction >= 1/2 at lam = {lam[k]:g}; no counted replica at lam = {lam[k - 1]:g})"
    if counted.all():
        return f"above the grid (mill fraction < 1/2 up to lam = {lam[-1]:g}, the largest)"
    top = float(lam[counted.any(0)].max())
    missing = f"{int((~counted).sum())} of {counted.size} (theta, lam) with no counted replica"
    return f"not determined (mill fraction < 1/2 wherever counted, up to lam = {top:g}; {missing})"


def summary(an) -> str:
    """A few lines: outcome counts, flags, per parameter cell lam_min at small theta and over all theta
    (each with its theta and 68 % interval, or why there is none: ``no_lam_min_reason``) against the
    theory, and the collapse fit."""
    oc = np.asarray(an["outcome"].values)
    counts = [f"{o.name.lower()} {int((oc == o).sum())}" for o in Outcome]
    if (oc == NOT_RUN).any():
        counts.append(f"not run {int((oc == NOT_RUN).sum())} (of {oc.size} cells)")
    lines = ["outcomes: " + ", ".join(counts)]
    fl = np.asarray(an["flags"].values)
    lines.append(
        "flagged cells: " + ", ".join(f"{name} {int((fl & bit != 0).sum())}" for bit, name in FLAG_NAMES.items())
    )
    small = float(an.attrs.get("small_theta_max", SMALL_THETA))
    ref = an["lam_min_all"] if "lam_min_all" in an else None
    if ref is not None:
        lines.append("lam_min (mill fraction 1/2; [68 % bootstrap interval incl. grid spacing] @ theta):")
        lam, theta = np.asarray(an["lam"].values), np.asarray(an["theta"].values)
        mill = an["outcome_fraction"].sel(kind="mill").transpose(*ref.dims, "theta", "lam").values
        for idx in np.ndindex(*ref.shape):
            sel = {d: ref[d].values[i] for d, i in zip(ref.dims, idx, strict=True)}
            th = float(an["lam_min_theory"].sel(sel).values)
            parts = []
            for name, words, mask in (
                ("lam_min_best", f"theta<={small:g}", theta <= small),
                ("lam_min_all", "min over theta", np.ones(len(theta), bool)),
            ):
                if name not in an:
                    parts.append(f"{words}: none")
                    continue
                v = {k: float(an[name + k].sel(sel).values) for k in ("", "_lo", "_hi", "_theta")}
                if np.isfinite(v[""]):
                    parts.append(f"{words}: {v['']:.4g} [{v['_lo']:.4g}, {v['_hi']:.4g}] @ {v['_theta']:.3g}")
                else:
                    parts.append(f"{words}: {no_lam_min_reason(lam, mill[idx][mask])}")
            ratio = ""
            if "lam_min_best" in an:
                b = float(an["lam_min_best"].sel(sel).values)
                ratio = f", small-theta / theory {b / th:.3g}" if np.isfinite(b) and np.isfinite(th) else ""
            lines.append(f"  {_label(sel)}: " + "; ".join(parts) + f" (theory {th:.4g}{ratio})")
        lines.append(f"theory radius: {an.attrs.get('theory_radius', '')}")
        note = an.attrs.get("collapse_note", "")
        lines.append(
            f"collapse spread {an.attrs.get('collapse_spread')}, fit {an.attrs.get('collapse_fit')}"
            + (f" ({note})" if note else "")
        )
    return "\n".join(lines)
