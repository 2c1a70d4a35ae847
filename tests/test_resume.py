"""Resume: a campaign stopped at any point and run again gives the uninterrupted run's store.

The kill test runs ``python -m sweepengine run`` in a real subprocess, SIGKILLs it at random
moments (once during start-up, then at random points after some units were written), resumes, and
compares every result variable and coordinate with an uninterrupted in-process run.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sweepengine.campaign import load_campaign
from sweepengine.cli import main
from sweepengine.runner import run_campaign
from sweepengine.status import format_status

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data" / "campaigns"
TIMING = {"unit_started", "unit_finished"}


def assert_same_store(a: Path, b: Path) -> None:
    """Every variable and coordinate equal (NaN == NaN), attrs equal but for the creation time."""
    x, y = xr.open_zarr(a).load(), xr.open_zarr(b).load()
    assert set(x.variables) == set(y.variables)
    for name in x.variables:
        if name in TIMING:
            continue
        u, v = x[name].values, y[name].values
        assert u.dtype == v.dtype and u.shape == v.shape, name
        same = np.array_equal(u, v, equal_nan=u.dtype.kind == "f")
        assert same, f"{name}: {np.sum(u != v)} of {u.size} values differ"  # NaN != NaN counts too
    drop = {"created"}
    assert {k: v for k, v in x.attrs.items() if k not in drop} == {k: v for k, v in y.attrs.items() if k not in drop}
    assert np.isfinite(x.unit_finished.values).all() and np.isfinite(y.unit_finished.values).all()


def tree_hash(path: Path) -> dict[str, str]:
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest() for p in path.rglob("*") if p.is_file()
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    spec = load_campaign(DATA / "tiny.toml")
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    run_campaign(spec, path, progress=False, log=lambda s: None)
    return spec, path


def test_stop_and_resume_in_process(reference, tmp_path, capsys):
    spec, ref = reference
    path = tmp_path / "part.zarr"
    first = run_campaign(spec, path, progress=False, max_units=2, log=lambda s: None)
    assert (first.units_written, first.cells_done, first.cells_total) == (2, 4, 12)
    status = format_status(path)
    assert "cells done: 4 / 12" in status and "ETA:" in status and "throughput" in status
    assert main(["status", str(path)]) == 0 and "units 2 / 6" in capsys.readouterr().out
    second = run_campaign(spec, path, progress=False, log=lambda s: None)
    assert (second.units_written, second.cells_written, second.cells_done) == (4, 8, 12)
    assert_same_store(path, ref)
    assert "ETA: done" in format_status(path)


def test_rerunning_a_finished_campaign_does_nothing(reference, capsys):
    _, ref = reference
    before = tree_hash(ref)
    assert main(["run", str(DATA / "tiny.toml"), "--store", str(ref), "--no-progress"]) == 0
    assert "already complete" in capsys.readouterr().err  # logged
    assert tree_hash(ref) == before


def test_a_stale_partial_file_and_half_created_store_are_harmless(reference, tmp_path):
    spec, ref = reference
    path = tmp_path / "s.zarr"
    # what a kill during creation leaves: the staging folder, never the store itself
    staging = tmp_path / ".s.zarr.creating"
    staging.mkdir()
    (staging / "zarr.json").write_text("{")
    run_campaign(spec, path, progress=False, max_units=1, log=lambda s: None)
    assert not staging.exists()
    # what a kill during a chunk write leaves: a temporary file beside the chunk
    stray = path / "final" / "c" / "junk.partial"
    stray.parent.mkdir(parents=True, exist_ok=True)
    stray.write_bytes(b"half a chunk")
    run_campaign(spec, path, progress=False, log=lambda s: None)
    assert not stray.exists()
    assert_same_store(path, ref)


def _units_done(path: Path) -> int:
    try:
        return int(xr.open_zarr(path).unit_done.values.sum())
    except Exception:  # not created yet
        return 0


def test_sigkill_at_random_moments_then_resume(tmp_path):
    campaign = DATA / "kill.toml"
    spec = load_campaign(campaign)
    ref = tmp_path / "ref.zarr"
    run_campaign(spec, ref, progress=False, log=lambda s: None)
    n_units = int(xr.open_zarr(ref).unit_done.size)
    path = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "sweepengine", "run", str(campaign), "--store", str(path), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    seed = int(time.time())
    rng = np.random.default_rng(seed)
    killed_at = []
    targets = [None, *sorted(rng.choice(np.arange(1, n_units - 1), size=3, replace=False))]
    for target in targets:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if target is None:
            time.sleep(rng.uniform(0.2, 2.0))  # somewhere in start-up / store creation / first units
        else:
            deadline = time.time() + 120
            while proc.poll() is None and _units_done(path) < target and time.time() < deadline:
                time.sleep(0.02)
            time.sleep(rng.uniform(0.0, 0.25))  # then a random moment inside the next unit(s)
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            killed_at.append(_units_done(path))
    final = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert final.returncode == 0, final.stderr
    assert any(0 < k < n_units for k in killed_at), f"no kill landed mid-run (seed {seed}): {killed_at}"
    assert_same_store(path, ref)
    assert not list(path.rglob("*.partial"))
