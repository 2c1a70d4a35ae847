"""``sweepengine plot`` exit status (issue 11, item 6), through the real CLI process.

On a store without snapshots (like the quickstart's), the snapshot figures are skipped with a
warning and the command succeeds; only a figure asked for by name that cannot be drawn fails.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sweepengine.analysis import pipeline
from sweepengine.campaign import load_campaign
from sweepengine.runner import run_campaign

ROOT = Path(__file__).resolve().parent.parent
TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"  # no snapshots


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("plot") / "tiny.zarr"
    run_campaign(load_campaign(TINY), path, progress=False, log=lambda s: None)
    pipeline.run(path)
    return path


def _plot(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sweepengine", "plot", *args]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


def test_figures_skipped_for_missing_data_are_reported_not_failures(store, tmp_path):
    res = _plot(str(store), "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "sweepengine: warning: snapshots: skipped (the store has no snapshots" in res.stderr
    assert "sweepengine: warning: gamma: skipped" in res.stderr
    assert "error" not in res.stderr
    assert (tmp_path / "polarization.png").exists() and (tmp_path / "outcome_map.pdf").exists()


def test_a_figure_asked_for_by_name_that_cannot_be_drawn_fails(store, tmp_path):
    res = _plot(str(store), "--out", str(tmp_path), "--figure", "polarization", "--figure", "snapshots")
    assert res.returncode == 1
    assert "sweepengine: error: --figure snapshots: cannot be drawn (the store has no snapshots" in res.stderr
    assert (tmp_path / "polarization.png").exists()
    ok = _plot(str(store), "--out", str(tmp_path), "--figure", "polarization")
    assert ok.returncode == 0 and "warning" not in ok.stderr
