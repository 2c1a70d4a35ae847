"""A campaign's results as one tidy Dataset of cells, parameters and outcomes (public API).

``open_results(store)`` gives, over the grid dims, the cell parameters (the coordinates),
``done`` and ``diverged``, the final feature record as one variable per feature
(``final_polarization``, ...), and, when ``sweepengine analyze`` has written the analysis group,
the per-cell ``outcome`` (with ``outcome_name``), ``flags`` and late-window statistics. Every
variable has CF ``long_name`` / ``units``; the Dataset writes to netCDF as it is (netCDF3
included; the engine seeds stay in the store). A pandas
table, one row per cell:

    sweepengine.open_results("q.zarr").to_dataframe()

``netcdf_ready(ds)`` makes any store Dataset (either group, as opened by xarray) writable by
every netCDF engine, netCDF3 included: dict, list and None attributes become JSON strings and
uint64 values (the cell seeds) 16-digit hex strings. Core layer: reads the store only through
``sweepengine.store``.
"""

from __future__ import annotations

import json
import os

import numpy as np
import xarray as xr

from sweepengine.features import FEATURE_ATTRS, FEATURE_NAMES
from sweepengine.store import StoreError, cells_done, open_analysis, open_campaign

#: per-cell analysis variables carried into ``open_results`` when present
ANALYSIS_CELL_VARIABLES = ("outcome", "flags", "polarization_late", "angular_momentum_late", "excursion")


def open_results(store: str | os.PathLike, group: str = "analysis") -> xr.Dataset:
    """Cells, parameters and outcomes of the campaign store ``store`` (module docstring), loaded.

    group: the analysis group to take outcomes from (absent: no outcome variables).
    """
    ds = open_campaign(store)
    axes = [str(a) for a in ds.attrs["grid_axes"]]
    done = cells_done(ds)
    out = xr.Dataset(coords={a: ds[a] for a in axes})
    out["done"] = done.assign_attrs(long_name="cell computed (its work unit is finished)", units="1")
    out["diverged"] = ds["diverged"].where(done, False)
    final = ds["final"].load()
    for name in FEATURE_NAMES:
        long_name, quantity = FEATURE_ATTRS[name]
        out[f"final_{name}"] = final.sel(feature=name, drop=True).assign_attrs(
            long_name=f"{long_name} at t = T", units="1", comment=f"{quantity}, dimensionless model units"
        )
    try:
        an = open_analysis(store, group=group)
    except StoreError:
        an = None
    if an is not None:
        for name in ANALYSIS_CELL_VARIABLES:
            if name in an and set(an[name].dims) == set(axes):
                out[name] = an[name].transpose(*axes)
        if "outcome" in out:
            codes = [int(v) for v in np.atleast_1d(out["outcome"].attrs.get("flag_values", []))]
            meanings = str(out["outcome"].attrs.get("flag_meanings", "")).split()
            lookup = dict(zip(codes, meanings, strict=False))
            names = np.vectorize(lambda c: lookup.get(int(c), "unknown"), otypes=[object])(out["outcome"].values)
            out["outcome_name"] = (axes, names.astype(str))
            out["outcome_name"].attrs = {"long_name": "outcome of the collision, by name", "units": "1"}
    out.attrs = {
        "campaign_name": str(ds.attrs.get("campaign_name") or ""),
        "campaign_hash": str(ds.attrs["campaign_hash"]),
        "source": os.fspath(store),
        "Conventions": "CF-1.10",
    }
    return out.load()


def _attr(value):
    if value is None or isinstance(value, (dict, bool)):
        return json.dumps(value)
    if isinstance(value, (list, tuple)) and not all(isinstance(v, (int, float)) for v in value):
        return json.dumps(list(value))
    return value


def netcdf_ready(ds: xr.Dataset) -> xr.Dataset:
    """A copy of ``ds`` that every xarray netCDF engine writes (module docstring)."""
    out = ds.copy()
    out.attrs = {k: _attr(v) for k, v in ds.attrs.items()}
    for name in list(out.variables):
        var = out[name]
        attrs = {k: _attr(v) for k, v in var.attrs.items()}
        if var.dtype == np.uint64:
            hexed = np.vectorize(lambda x: f"{int(x):016x}", otypes=[object])(var.values).astype("U16")
            out[name] = (var.dims, hexed)
            attrs["comment"] = "uint64 written as 16 hexadecimal digits (netCDF3 has no 64-bit integers)"
        out[name].attrs = attrs
        out[name].encoding = {}
    return out
