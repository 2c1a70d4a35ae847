"""``sweepengine plot`` exit status (issue 11, item 6), through the real CLI process.

On a store without snapshots (like the quickstart's), the snapshot figures are skipped with a
warning and the command succeeds; only a figure asked for by name that cannot be drawn fails.
The same for the delay/noise figures (issue 15): tau_map, noise_map and escape are skipped on a
store without a tau / noise axis of more than one value, and fail only when asked for by name.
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
from sweepengine.store import open_campaign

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
    for name, axis in (("tau_map", "tau"), ("noise_map", "noise"), ("escape", "noise")):
        assert f"sweepengine: warning: {name}: skipped (the store has no {axis} axis with more than one value)" in (
            res.stderr
        )
        assert not (tmp_path / f"{name}.png").exists()


def test_a_figure_asked_for_by_name_that_cannot_be_drawn_fails(store, tmp_path):
    res = _plot(str(store), "--out", str(tmp_path), "--figure", "polarization", "--figure", "snapshots")
    assert res.returncode == 1
    assert "sweepengine: error: --figure snapshots: cannot be drawn (the store has no snapshots" in res.stderr
    assert (tmp_path / "polarization.png").exists()
    ok = _plot(str(store), "--out", str(tmp_path), "--figure", "polarization")
    assert ok.returncode == 0 and "warning" not in ok.stderr


@pytest.fixture(scope="module")
def delay_store(tmp_path_factory) -> Path:
    """tiny.toml with a delayed link between the swarms: tau = 0 and 1, no noise axis; one cell per
    unit, so the store's chunks split a cell's replicas (the analysis must rechunk them)."""
    folder = tmp_path_factory.mktemp("plot_delay")
    text = (
        TINY.read_text().replace("N = 5", "N = 5\ntau = [0.0, 1.0]").replace("cells_per_unit = 2", "cells_per_unit = 1")
    )
    (folder / "delay.toml").write_text(
        text.replace("relax_iterations = 500", 'relax_iterations = 500\ndelay_scope = "inter"')
    )
    path = folder / "delay.zarr"
    run_campaign(load_campaign(folder / "delay.toml"), path, progress=False, log=lambda s: None)
    assert len(open_campaign(path)["series"].chunks[-3]) > 1  # the seed dim is split across chunks
    pipeline.run(path)
    return path


def test_tau_map_is_drawn_from_a_store_with_a_tau_axis(delay_store, tmp_path):
    import matplotlib.image as mpimg

    res = _plot(str(delay_store), "--out", str(tmp_path), "--figure", "tau_map")
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr and "error" not in res.stderr
    assert (tmp_path / "tau_map.pdf").read_bytes()[:4] == b"%PDF"
    assert mpimg.imread(tmp_path / "tau_map.png")[..., :3].std() > 0.05  # not blank


def test_escape_asked_for_on_a_store_without_a_noise_axis_fails_with_one_line(delay_store, tmp_path):
    res = _plot(str(delay_store), "--out", str(tmp_path), "--figure", "escape")
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [
        "sweepengine: error: --figure escape: cannot be drawn (the store has no noise axis with more than one value)"
    ]
    assert not (tmp_path / "escape.png").exists()
