"""Ctrl-C (issue 11, item 1): a real SIGINT to a real ``python -m sweepengine run``.

The driver exits with status 130 within 5 s of the signal, although its engine batches take
seconds each: the batch queued behind the running one is cancelled, the running one gives up at
its next engine segment, the units written stay, and the message says how to resume. Running the
same command again completes the store, equal to an uninterrupted run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import xarray as xr

from sweepengine.campaign import load_campaign
from sweepengine.claims import claims_dir
from sweepengine.runner import run_campaign
from tests.test_resume import assert_same_store

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGN = Path(__file__).parent / "data" / "campaigns" / "sigint.toml"


def _units_done(path: Path) -> int:
    try:
        return int(xr.open_zarr(path).unit_done.values.sum())
    except Exception:  # not created yet
        return 0


def test_sigint_exits_within_5_s_keeps_finished_units_and_resumes(tmp_path, record_property):
    ref = tmp_path / "ref.zarr"
    run_campaign(load_campaign(CAMPAIGN), ref, progress=False, log=lambda s: None)
    n_units = int(xr.open_zarr(ref).unit_done.size)
    assert n_units == 6

    path = tmp_path / "ctrl-c.zarr"
    cmd = [sys.executable, "-m", "sweepengine", "run", str(CAMPAIGN), "--store", str(path), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while proc.poll() is None and _units_done(path) < 2 and time.time() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    time.sleep(0.5)  # inside the second batch (the third is queued)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    seconds = time.monotonic() - sent
    record_property("sigint_to_exit_seconds", round(seconds, 2))
    print(f"SIGINT to exit: {seconds:.2f} s")
    assert proc.returncode == 130, err
    assert seconds < 5.0, f"exit took {seconds:.2f} s after SIGINT"
    assert "interrupted" in err and f"to resume, run: sweepengine run {CAMPAIGN} --store {path}" in err
    done = _units_done(path)
    assert 2 <= done < n_units  # the written units stay; the queued batch was never computed
    assert not list(claims_dir(path).glob("unit-*.json"))  # its claims were given back

    again = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{n_units - done} of {n_units} units pending" in again.stderr  # logged
    assert_same_store(path, ref)
