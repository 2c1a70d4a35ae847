"""A search store through ``sweepengine analyze`` and ``plot`` (issue 13, item 1): lam_min per cell
with its interval and theory in the store's analysis group, the collapse fed from it, figures.

Real CPU search stores (N = 10, T = 60): one whose range holds the crossing (three angles, about
10 s on one core), one whose range [0.01, 0.02] lies below it (one round, about 3 s).
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from test_search import SEARCH as BASE_SEARCH

from sweepengine.analysis.theory import symmetric_threshold
from sweepengine.cli import main
from sweepengine.search import STATUS, parse_search
from sweepengine.store import read_attrs, read_search_rounds

# the search tests' campaign (tests/test_search.py) over three angles, to T = 60
SEARCH = (
    BASE_SEARCH.replace('name = "search-test"', 'name = "search-analysis-test"')
    .replace("theta = [0.1]", "theta = [0.05, 0.1, 0.3]")
    .replace("T = 100.0", "T = 60.0")
)
BETA, ALPHA, N, C, L = 5.0, 1.0, 10, 1.1111111111111112, 0.75


def _make(folder: Path, text: str) -> Path:
    campaign = folder / "search.toml"
    campaign.write_text(text)
    store = folder / "s.zarr"
    assert main(["run", str(campaign), "--store", str(store)]) == 0
    return store


@pytest.fixture(scope="module")
def analysed(tmp_path_factory) -> Path:
    store = _make(tmp_path_factory.mktemp("search-analysis"), SEARCH)
    assert main(["analyze", str(store)]) == 0
    return store


@pytest.fixture(scope="module")
def missed(tmp_path_factory) -> Path:
    """The same cell with a range below its crossing: every lam scatters (theory ~0.7 for N = 10)."""
    text = SEARCH.replace("low = 0.1, high = 3.0", "low = 0.01, high = 0.02").replace("[0.05, 0.1, 0.3]", "[0.1]")
    return _make(tmp_path_factory.mktemp("search-missed"), text)


def _open(store: Path) -> xr.Dataset:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no fallback from consolidated metadata
        return xr.open_zarr(store, group="analysis")  # default arguments, as for a grid store


def test_analyze_writes_lam_min_per_cell_with_interval_and_theory(analysed):
    an = _open(analysed)
    assert an.attrs["store_kind"] == "search"
    assert an["lam_min"].dims == ("theta", "C", "l", "alpha", "N")
    for name, var in an.variables.items():
        for key in ("long_name", "units"):
            assert isinstance(var.attrs.get(key), str) and var.attrs[key], f"{name}: no {key}"
    lam, lo, hi = (an[k].values.ravel() for k in ("lam_min", "lam_min_lo", "lam_min_hi"))
    assert an["lam_min_found"].values.all() and np.all((lo < lam) & (lam < hi))
    np.testing.assert_allclose(lam, np.sqrt(lo * hi))  # the bracket's geometric midpoint
    assert np.all((hi - lo) / np.sqrt(lo * hi) <= 0.1)
    ci_lo, ci_hi = an["lam_min_ci_lo"].values.ravel(), an["lam_min_ci_hi"].values.ravel()
    ok = np.isfinite(ci_lo)
    assert ok.any() and np.all((ci_lo[ok] <= lo[ok]) & (hi[ok] <= ci_hi[ok]))
    assert an["status"].attrs["flag_meanings"].split() == list(STATUS)
    assert set(an["status"].values.ravel()) == {STATUS.index("converged")}
    # the theory from the flocks the search relaxed: each (cell, replica) once, mean over theta
    spec = parse_search(read_attrs(analysed)["campaign"])
    rounds = read_search_rounds(analysed)
    per_cell = []
    for cell in range(spec.n_cells):
        radii = {}
        for ds in rounds:
            for c, r, rad in zip(ds["cell"].values, ds["replica"].values, ds["flock_radius"].values, strict=True):
                if c == cell:
                    radii.setdefault(int(r), rad.astype(np.float64))
        per_cell.append(np.mean(list(radii.values()), axis=0))
    R = np.mean(per_cell, axis=0)  # [2]: swarms A, B
    np.testing.assert_allclose(an["theory_radius"].values.reshape(2), R, rtol=1e-6)
    expected = symmetric_threshold(N, ALPHA, BETA, C, L, R=0.5 * (R[0] + R[1])).lam_min
    assert float(an["lam_min_theory"].values.squeeze()) == pytest.approx(expected, rel=1e-6)


def test_collapse_is_N_lam_min_over_v2_of_the_stored_small_theta_lam_min(analysed):
    an = _open(analysed)
    lam = an["lam_min"].squeeze().values  # [theta]
    theta = an["theta"].values
    best = np.min(lam[theta <= 0.1])  # the grid pipeline's small angles (pipeline.SMALL_THETA)
    y = float(an["collapse_y"].values.squeeze())
    assert y == pytest.approx(N * best / (ALPHA / BETA), rel=1e-12)
    assert float(an["collapse_x"].values.squeeze()) == pytest.approx(C / L - 1, rel=1e-12)
    theory = float(an["lam_min_theory"].values.squeeze())
    assert float(an["collapse_y_theory"].values.squeeze()) == pytest.approx(N * theory * BETA / ALPHA)
    assert float(an["lam_min_best_theta"].values.squeeze()) in theta[theta <= 0.1]


def test_plot_draws_the_search_figures_and_skips_the_dense_grid_ones(analysed, tmp_path, capsys):
    capsys.readouterr()
    assert main(["plot", str(analysed), "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    for name in ("lam_min_curve", "collapse"):
        assert (tmp_path / f"{name}.png").stat().st_size > 0 and (tmp_path / f"{name}.pdf").exists()
    assert "sweepengine: warning: outcome_map: skipped (needs a dense lam grid" in err and "error" not in err
    assert not (tmp_path / "outcome_map.png").exists()
    assert main(["plot", str(analysed), "--out", str(tmp_path), "--figure", "outcome_map"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["sweepengine: error: --figure outcome_map: cannot be drawn (needs a dense lam grid; "
                   "a search store has lam_min per cell only)"]  # fmt: skip


def test_a_range_without_the_crossing_is_reported_not_found_not_clipped(missed, tmp_path, capsys):
    capsys.readouterr()
    assert main(["analyze", str(missed)]) == 0
    assert "cells without a crossing in [0.01, 0.02]: 1" in capsys.readouterr().out
    an = _open(missed)
    assert not an["lam_min_found"].values.any()
    assert np.isnan(an["lam_min"].values).all()  # not 0.02, the range's end
    assert int(an["status"].values.squeeze()) == STATUS.index("scatters_at_high")
    assert np.isnan(an["lam_min_best"].values).all() and np.isnan(an["collapse_y"].values).all()
    assert np.isfinite(an["lam_min_theory"].values).all()  # the theory does not need a crossing
    # no lam_min: the figures say so instead of drawing a point at the range's end
    assert main(["plot", str(missed), "--out", str(tmp_path)]) == 0
    assert "lam_min_curve: skipped (no lam_min found" in capsys.readouterr().err
    assert not (tmp_path / "lam_min_curve.png").exists() and not (tmp_path / "collapse.png").exists()


def test_a_search_store_without_flock_radii_has_no_theory(missed, tmp_path):
    old = tmp_path / "old.zarr"
    shutil.copytree(missed, old)
    for round_dir in sorted((old / "rounds").glob("[0-9]*")):  # as rounds stored before radii were
        shutil.rmtree(round_dir / "flock_radius")
    assert main(["analyze", str(old)]) == 0
    an = _open(old)
    assert np.isnan(an["lam_min_theory"].values).all() and an.attrs["theory_radius"].startswith("no flock radii")
