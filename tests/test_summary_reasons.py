"""Why the analysis summary has no lam_min or no theory, on small real CPU stores.

``sweepengine analyze`` prints, for a parameter cell without lam_min, the reason instead of bare
NaN: below the grid (the mill fraction is >= 1/2 at the smallest lam already), above the grid (it
stays below 1/2 up to the largest lam), not determined (a partial store), or no counted replica. A
store with no finished cell says that no finished cell has flock radii yet (it does have a
flock_radius variable). The stores: N = 10 per swarm, one small angle, two lam (one pair above
the transition at lam ~ 0.7, one below it), 2 replicas; a few seconds each on one core.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analysis_fixtures import SMALL_CAMPAIGN, make_store

from sweepengine.analysis import pipeline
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
