"""Analysis of a search store (``sweepengine.search``): lam_min per cell, theory and collapse.

The search gives, per cell (a point of the campaign's axes other than lam: ``theta, C, l, alpha,
N, ...``), lam_min with its final bracket and a replica confidence interval, or no crossing in
[low, high] (``captures_at_low`` / ``scatters_at_high``: NaN and ``lam_min_found`` False, never
clipped to the range; docs/search.md), or none determined (``unrelaxed``: no replica's flocks
relaxed). This module sets that beside the constant-density theory and the scaling collapse
with the grid pipeline's own functions (``pipeline.theory_from_radii``,
``pipeline.add_theta_extremes``, ``pipeline.add_collapse``; docs/physics.md §3-§4), so a search
store's ``analysis`` group has the variables the ``lam_min_curve`` and ``collapse`` figures read
from a grid store's. ``run`` writes it through ``sweepengine.store.write_analysis`` (which
refreshes the consolidated metadata: plain ``xr.open_zarr(store, group="analysis")`` sees it).

Variables (cell dims ``theta, params...``; param dims without theta):

- ``lam_min, lam_min_lo, lam_min_hi`` [cells...]: the final bracket's geometric midpoint and ends
  (where the mill fraction over replicas crosses 1/2, the grid analysis' rule); ``lam_min_err`` its half-width;
  ``lam_min_ci_lo, lam_min_ci_hi`` the replica confidence interval (level: attribute ``ci_level``);
  ``lam_min_found`` [cells...] bool; ``status`` [cells...] int8 (CF flag_values / flag_meanings:
  ``sweepengine.search.STATUS``); ``collisions`` [cells...]; ``flock_radius`` [cells..., swarm].
- ``lam_min_best*``, ``lam_min_all*`` [params...]: smallest lam_min over small / all theta.
- ``lam_min_theory, orbit_radius_theory`` [params...], ``theory_radius, theory_density``
  [params..., swarm]: the theory from the flocks the search relaxed (mean over theta, replicas).
- ``collapse_x`` (C/l - 1), ``collapse_y`` (N lam_min_best / v^2), ``collapse_y_err, _lo, _hi,
  _theory`` [params...]; attributes ``collapse_spread``, ``collapse_fit``.

Lengths in units of l_a, lam dimensionless, theta in rad.
"""

from __future__ import annotations

import json
import os
import warnings
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from sweepengine.analysis import pipeline

if TYPE_CHECKING:
    from sweepengine.search import SearchReport, SearchSpec

#: ``attrs["store_kind"]`` of a search analysis: the figures that need a dense lam grid skip it
STORE_KIND = "search"


def _var(values: np.ndarray, dims: tuple[str, ...], units: str, long_name: str) -> xr.DataArray:
    return xr.DataArray(values, dims=dims, attrs={"units": units, "long_name": long_name})


def analyze(path: str | os.PathLike, max_theta: float = pipeline.SMALL_THETA) -> xr.Dataset:
    """The analysis Dataset of the search store at ``path`` (in memory; nothing written)."""
    from sweepengine import search

    return analysis_dataset(*search.stored_result(path), max_theta=max_theta)


def analysis_dataset(
    spec: SearchSpec, report: SearchReport, radii: np.ndarray, max_theta: float = pipeline.SMALL_THETA
) -> xr.Dataset:
    """The analysis Dataset (module doc) of the search ``spec`` from its ``report`` and the cells'
    flock radii [cells..., 2] (l_a), as ``search.stored_result`` gives them."""
    from sweepengine import search
    from sweepengine.store import VARIABLE_ATTRS, with_cf_attrs

    dims = spec.cell_axes
    found = np.isfinite(report.lam_min)
    level = f"{100 * report.ci_level:.1f} %"
    codes = {name: k for k, name in enumerate(search.STATUS)}
    status = np.vectorize(codes.__getitem__, otypes=[np.int8])(report.status)
    what = "mill fraction 1/2"
    lm = xr.Dataset(
        {
            "lam_min": _var(report.lam_min, dims, "1", f"lam_min ({what}; search bracket midpoint)"),
            "lam_min_lo": _var(report.lam_lo, dims, "1", "lam_min search bracket, lower end"),
            "lam_min_hi": _var(report.lam_hi, dims, "1", "lam_min search bracket, upper end"),
            "lam_min_err": _var(
                np.where(found, 0.5 * (report.lam_hi - report.lam_lo), np.nan), dims, "1", "half-width of the bracket"
            ),
            "lam_min_ci_lo": _var(report.ci_lo, dims, "1", f"lam_min {level} replica confidence interval, lower end"),
            "lam_min_ci_hi": _var(report.ci_hi, dims, "1", f"lam_min {level} replica confidence interval, upper end"),
            "lam_min_found": _var(found, dims, "1", f"the bracket [low, high] held the {what} crossing"),
            "status": _var(status, dims, "1", "search status of the cell"),
            "collisions": _var(report.collisions_per_cell, dims, "1", "collisions simulated for the cell"),
            "flock_radius": _var(
                radii, dims + ("swarm",), "l_a", "equivalent disk radius of the cell's relaxed flocks (replica mean)"
            ),
        },
        coords={a: np.asarray(spec.base.axes[a]) for a in dims} | {"swarm": ["A", "B"]},
    )
    lm["status"].attrs |= {"flag_values": np.arange(len(search.STATUS), dtype=np.int8)}
    lm["status"].attrs |= {"flag_meanings": " ".join(search.STATUS)}
    pipeline.add_theta_extremes(lm, max_theta)
    params = [d for d in dims if d != "theta"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a parameter cell without radii: NaN
        mean = lm["flock_radius"].mean("theta").transpose(*params, "swarm").values
    if np.isfinite(mean).any():
        how = (
            "equivalent disks R = sqrt(2 <r^2>) of the relaxed flocks actually simulated "
            "(flock_radius recorded with each collision of the search; mean over theta and replicas)"
        )
        radius = mean
    else:
        how, radius = "no flock radii in the search store (rounds stored before they were recorded): no theory", None
    th = pipeline.theory_from_radii({d: lm[d].values for d in params}, radius, spec.base.beta, how)
    out = xr.merge([lm, th], combine_attrs="override")  # each variable keeps its own attrs
    pipeline.add_collapse(out, spec.base.beta, interval="search bracket")
    out.attrs |= {
        "store_kind": STORE_KIND,
        "rounds": report.rounds,
        "low": spec.low,
        "high": spec.high,
        "rel_tol": spec.rel_tol,
        "replicas": spec.replicas,
        "ci_level": report.ci_level,
        "small_theta_max": max_theta,
        "theory_radius": how,
        "lam_min_label": "mill fraction 1/2",
        "lam_min_bars": f"bars: search bracket, band: {level} replica CI",
        "collapse_spread": out.attrs.get("collapse_spread", float("nan")),
        "collapse_fit": out.attrs.get("collapse_fit", json.dumps(None)),
    }
    return with_cf_attrs(out, VARIABLE_ATTRS | pipeline.ANALYSIS_ATTRS)


def run(path: str | os.PathLike, group: str = "analysis") -> str:
    """``sweepengine analyze`` of a search store: write ``analyze(path)`` to ``group``; returns the summary."""
    from sweepengine import search
    from sweepengine.search_text import format_report
    from sweepengine.store import write_analysis

    spec, report, radii = search.stored_result(path)
    an = analysis_dataset(spec, report, radii)
    write_analysis(path, an, group=group)
    return "\n".join([f"{path}: analysis written to group {group!r}", format_report(spec, report), summary(an)])


def summary(an: xr.Dataset) -> str:
    """Per parameter cell: the small-theta lam_min against the theory, the collapse point; the fit."""
    params = [d for d in an["lam_min_theory"].dims]
    small = float(an.attrs.get("small_theta_max", pipeline.SMALL_THETA))
    meanings = str(an["status"].attrs.get("flag_meanings", "")).split()  # older analyses lack "unrelaxed"
    unrelaxed = an["status"].values == (meanings.index("unrelaxed") if "unrelaxed" in meanings else -1)
    missing = int((~an["lam_min_found"].values & ~unrelaxed).sum())
    lines = [f"cells without a crossing in [{an.attrs['low']:g}, {an.attrs['high']:g}]: {missing} (NaN, not clipped)"]
    if unrelaxed.any():
        lines.append(f"cells left out, no replica's flocks relaxed: {int(unrelaxed.sum())} (NaN)")
    for idx in np.ndindex(*[an.sizes[d] for d in params]):
        sel = {d: an[d].values[i] for d, i in zip(params, idx, strict=True)}
        th = float(an["lam_min_theory"].sel(sel).values)
        where = " ".join(f"{k}={v:g}" for k, v in sel.items())
        if "lam_min_best" in an:
            best = float(an["lam_min_best"].sel(sel).values)
            x, y = (float(an[k].sel(sel).values) for k in ("collapse_x", "collapse_y"))
            lines.append(
                f"  {where}: lam_min at theta <= {small:g} {best:.4g} (theory {th:.4g}); "
                f"collapse C/l - 1 = {x:.4g}, N lam_min / v^2 = {y:.4g}"
            )
        else:
            lines.append(f"  {where}: no theta <= {small:g} (theory {th:.4g}); no collapse point")
    lines.append(f"theory radius: {an.attrs['theory_radius']}")
    if "collapse_x" in an:
        lines.append(f"collapse spread {an.attrs.get('collapse_spread')}, fit {an.attrs.get('collapse_fit')}")
    return "\n".join(lines)
