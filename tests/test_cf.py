"""The store as an xarray / CF citizen (issue 11, item 3), after a real ``sweepengine analyze``.

Plain ``xr.open_zarr(store, group="analysis")`` and ``xr.open_datatree(store, engine="zarr")``
see the analysis with default arguments; every variable and coordinate of both groups has
``long_name`` and ``units``; ``outcome`` and ``flags`` carry CF flag attributes; both groups write
to netCDF (the scipy engine: netCDF3, the only netCDF writer installed); ``open_results`` gives a
tidy table of cells, parameters and outcomes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import sweepengine
from sweepengine.analysis.classify import FLAG_NAMES, Outcome
from sweepengine.analysis.pipeline import NOT_RUN
from sweepengine.campaign import load_campaign
from sweepengine.features import FEATURE_ATTRS, FEATURE_NAMES
from sweepengine.results import netcdf_ready
from sweepengine.runner import run_campaign

ROOT = Path(__file__).resolve().parent.parent
TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cf") / "tiny.zarr"
    run_campaign(load_campaign(TINY), path, progress=False, log=lambda s: None)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-m", "sweepengine", "analyze", str(path)], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return path


def _groups(path: Path) -> dict[str, xr.Dataset]:
    return {"root": xr.open_zarr(path), "analysis": xr.open_zarr(path, group="analysis")}


def test_plain_xarray_sees_the_analysis_with_default_arguments(analysed):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no fallback from consolidated metadata
        an = xr.open_zarr(analysed, group="analysis")
    assert {"outcome", "flags", "done", "outcome_fraction", "lam_min"} <= set(an.data_vars)
    tree = xr.open_datatree(analysed, engine="zarr")
    assert "analysis" in tree.children and "outcome" in tree["analysis"].data_vars
    assert "final" in tree.data_vars  # the raw results stay at the root


def test_every_variable_and_coordinate_has_long_name_and_units(analysed):
    assert tuple(FEATURE_ATTRS) == FEATURE_NAMES
    for group, ds in _groups(analysed).items():
        for name, var in ds.variables.items():
            for key in ("long_name", "units"):
                value = var.attrs.get(key)
                assert isinstance(value, str) and value, f"{group}/{name}: no {key}"


def test_outcome_and_flags_carry_cf_flag_attributes(analysed):
    an = xr.open_zarr(analysed, group="analysis")
    values = [int(v) for v in an["outcome"].attrs["flag_values"]]
    meanings = an["outcome"].attrs["flag_meanings"].split()
    assert values == [NOT_RUN] + [int(o) for o in Outcome]
    assert meanings == ["not_run"] + [o.name.lower() for o in Outcome]
    assert set(np.unique(an["outcome"].values)) <= set(values)
    masks = [int(v) for v in an["flags"].attrs["flag_masks"]]
    assert masks == list(FLAG_NAMES) and an["flags"].attrs["flag_meanings"].split() == list(FLAG_NAMES.values())


def test_both_groups_write_to_netcdf(analysed, tmp_path):
    groups = _groups(analysed)
    groups["analysis"].to_netcdf(tmp_path / "analysis.nc", engine="scipy")  # as it is
    netcdf_ready(groups["root"]).to_netcdf(tmp_path / "root.nc", engine="scipy")
    back = xr.open_dataset(tmp_path / "analysis.nc", engine="scipy")
    np.testing.assert_array_equal(back["outcome"].values, groups["analysis"]["outcome"].values)
    assert back["outcome"].attrs["flag_meanings"] == groups["analysis"]["outcome"].attrs["flag_meanings"]
    raw = xr.open_dataset(tmp_path / "root.nc", engine="scipy")
    np.testing.assert_array_equal(raw["final"].values, groups["root"]["final"].values)
    seeds = np.vectorize(lambda s: int(s, 16), otypes=[object])(raw["cell_seed"].values).astype(np.uint64)
    np.testing.assert_array_equal(seeds, groups["root"]["cell_seed"].values)
    assert raw.attrs["unit_chunks"] and raw["lam"].attrs["long_name"]


def test_open_results_is_a_tidy_table_of_cells_parameters_and_outcomes(analysed, tmp_path):
    results = sweepengine.open_results(analysed)
    table = results.to_dataframe()  # the README's one-liner
    assert len(table) == 12 and table.index.names == ["theta", "lam", "C", "l", "alpha", "N", "seed"]
    assert {"outcome", "outcome_name", "done", "diverged", "final_polarization"} <= set(table.columns)
    assert set(table["outcome_name"]) <= {o.name.lower() for o in Outcome} and table["done"].all()
    an = xr.open_zarr(analysed, group="analysis")
    np.testing.assert_array_equal(results["outcome"].values, an["outcome"].values)
    for name, var in results.variables.items():
        assert var.attrs.get("long_name") and var.attrs.get("units"), name
    results.to_netcdf(tmp_path / "results.nc", engine="scipy")  # as it is


def test_open_results_without_analysis_has_no_outcomes(tmp_path):
    path = tmp_path / "raw.zarr"
    run_campaign(load_campaign(TINY), path, progress=False, max_units=1, log=lambda s: None)
    results = sweepengine.open_results(path)
    assert "outcome" not in results and int(results["done"].sum()) == 2
