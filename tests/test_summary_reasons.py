"""Why the analysis summary has no lam_min or no theory, on small real CPU stores.

``sweepengine analyze`` prints, for a parameter cell without lam_min, the reason instead of bare
NaN: below the grid (the mill fraction is >= 1/2 at the smallest lam already), above the grid (it
stays below 1/2 up to the largest lam), not determined (a partial store), or no counted replica. A
store with no finished cell says that no finished cell has flock radii yet (it does have a
flock_radius variable). The stores: N = 10 per swarm, one small angle, two lam (one pair above
the transition at lam ~ 0.7, one below it), 2 replicas; a few seconds each on one core.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analysis_fixtures import SMALL_CAMPAIGN, make_store

from sweepengine.analysis import fits, pipeline
from sweepengine.campaign import parse_campaign
from sweepengine.runner import open_or_create

ROOT = Path(__file__).resolve().parent.parent
CELL = "C=1.111 l=0.75 alpha=1 N=10"


def _campaign(lam: str) -> str:
    text = SMALL_CAMPAIGN
    for old, new in (
        ("theta = [0.05, 0.15]", "theta = [0.05]"),
        ("lam = [0.3, 0.5, 0.7, 1.0, 1.5, 2.5]", f"lam = {lam}"),
        ("C = [1.1111111111111112, 1.3]", "C = [1.1111111111111112]"),
        ("N = [5, 10]", "N = [10]"),
    ):
        assert old in text
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("reasons")
    empty = folder / "empty.zarr"
    open_or_create(parse_campaign(_campaign("[1.0, 1.5]"), source="empty.toml"), empty, "cpu", "CPU")
    return {
        "below": make_store(folder / "below.zarr", _campaign("[1.0, 1.5]")),
        "above": make_store(folder / "above.zarr", _campaign("[0.2, 0.3]")),
        "empty": empty,
    }


def _cell_line(text: str) -> str:
    (line,) = [ln for ln in text.splitlines() if ln.strip().startswith(CELL)]
    return line


def test_lam_min_below_the_grid_says_so(stores):
    an = pipeline.run(stores["below"])
    mill = an["outcome_fraction"].sel(kind="mill").squeeze().values  # [lam]
    assert mill[0] >= 0.5  # the premise: replicas mill at the smallest lam already
    assert np.isnan(float(an["lam_min_best"].squeeze())) and np.isnan(float(an["lam_min_all"].squeeze()))
    line = _cell_line(pipeline.summary(an))
    reason = "below the grid (mill fraction >= 1/2 at lam = 1, the smallest)"
    assert f"theta<=0.1: {reason}; min over theta: {reason}" in line, line
    assert "nan [" not in line and "@ nan" not in line


def test_lam_min_above_the_grid_says_so(stores):
    an = pipeline.run(stores["above"])
    mill = an["outcome_fraction"].sel(kind="mill").squeeze().values
    assert np.all(mill < 0.5)  # the premise: no lam of the grid mills half the replicas
    line = _cell_line(pipeline.summary(an))
    reason = "above the grid (mill fraction < 1/2 up to lam = 0.3, the largest)"
    assert f"theta<=0.1: {reason}; min over theta: {reason}" in line, line
    assert "nan [" not in line and "@ nan" not in line


def test_partial_analysis_of_a_store_with_no_finished_cell_says_what_is_missing(stores):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sweepengine", "analyze", str(stores["empty"]), "--partial"]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "not run 4 (of 4 cells)" in res.stdout
    assert "theory radius: no finished cell has flock radii yet (0 of 4 cells done): no theory" in res.stdout
    assert "neither flock_radius nor snapshots" not in res.stdout  # the store has a flock_radius variable
    line = _cell_line(res.stdout)
    assert "theta<=0.1: no counted replica" in line and "min over theta: no counted replica" in line, line


def test_reasons_of_partly_counted_grids():
    lam = np.array([0.2, 1.0, 8.0])
    nan = np.nan
    reason = pipeline.no_lam_min_reason
    assert reason(lam, np.array([[0.0, 0.0, 0.0], [0.5, 1.0, 1.0]])).startswith("below the grid")  # at one theta
    above = "above the grid (mill fraction < 1/2 up to lam = 8, the largest)"
    assert reason(lam, np.array([[0.0, 0.25, 0.4]])) == above
    # a crossing just above a lam without a counted replica, or no mill where counted: not determined
    assert reason(lam, np.array([[nan, 0.5, 1.0]])) == (
        "not determined (mill fraction >= 1/2 at lam = 1; no counted replica at lam = 0.2)"
    )
    assert reason(lam, np.array([[0.0, 0.0, nan]])).startswith("not determined (mill fraction < 1/2 wherever counted")
    assert reason(lam, np.full((2, 3), nan)).startswith("no counted replica")


def test_the_collapse_of_a_delay_store_is_taken_at_tau_0():
    """The constant-density theory has no delay, so the collapse spread and fit use tau = 0 only.
    Built: two C, two N, tau in {0, 2}; at tau = 0, N lam / v^2 depends on C/l alone (a perfect
    collapse, spread 0), at tau = 2 the N = 20 cells need twice the coupling (spread 1/3 if pooled)."""
    import xarray as xr

    C, N, tau = np.array([1.0, 1.3]), np.array([10, 20]), np.array([0.0, 2.0])
    beta, alpha, l = 5.0, 1.0, 0.75  # noqa: E741
    x = C / l - 1.0
    y = 2.0 * x**1.5  # the collapsed N lam / v^2 at tau = 0
    lam = y[:, None, None] / N[None, :, None] * (alpha / beta) * np.ones((1, 1, 2))
    lam[:, 1, 1] *= 2.0  # tau = 2, N = 20
    dims = ("C", "l", "alpha", "N", "tau")
    shape = (2, 1, 1, 2, 2)
    coords = {"C": C, "l": [l], "alpha": [alpha], "N": N, "tau": tau}
    var = lambda a: xr.DataArray(np.asarray(a, dtype=np.float64).reshape(shape), dims=dims, coords=coords)  # noqa: E731
    out = xr.Dataset({"lam_min_best": var(lam), "lam_min_best_err": var(0.01 * lam), "lam_min_best_lo": var(0.9 * lam),
                      "lam_min_best_hi": var(1.1 * lam), "lam_min_theory": var(lam)})  # fmt: skip
    pipeline.add_collapse(out, beta)
    assert out.attrs["collapse_spread"] == pytest.approx(0.0, abs=1e-12)
    fit = json.loads(out.attrs["collapse_fit"])
    assert fit["b"] == pytest.approx(1.5) and fit["n_points"] == 4  # 2 C x 2 N at tau = 0
    assert "over tau = 0 only" in out.attrs["collapse_note"]
    pooled = fits.collapse_spread(out["collapse_x"].values, out["collapse_y"].values)
    assert pooled > 0.1  # what mixing in tau = 2 gave before
    assert out["collapse_y"].sel(tau=2.0).notnull().all()  # the delayed points are kept, only left out of the fit
