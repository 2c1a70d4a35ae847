"""Claims of stopped drivers in ``sweepengine status`` and on resume, with real processes.

A driver killed with SIGKILL leaves its claims behind. ``status`` must not count them as being
computed now (its pid is gone, or a zombie its parent has not reaped yet) but as stale claims the
next run takes over, and must leave them in place (it only reads). The next run takes them over
with one log line per dead holder, not one per unit, and completes the store.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import xarray as xr

from sweepengine.campaign import load_campaign
from sweepengine.claims import claims_dir, describe_claims
from sweepengine.runner import run_campaign
from sweepengine.status import format_status
from tests.test_resume import assert_same_store

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
# kill.toml with 24 units of one cell, 4 units a task: a driver holds the claims of several units
BASE = Path(__file__).parent / "data" / "campaigns" / "kill.toml"
HOST = socket.gethostname()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    text = BASE.read_text()
    text = text.replace("systems_per_batch = 2", "systems_per_batch = 4").replace(
        "cells_per_unit = 2", "cells_per_unit = 1"
    )
    path = tmp_path_factory.mktemp("campaign") / "claims.toml"
    path.write_text(text.replace('name = "kill"', 'name = "claims"'))
    return path


@pytest.fixture(scope="module")
def reference(campaign, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    run_campaign(load_campaign(campaign), path, progress=False, log=lambda s: None)
    return path


def _run(campaign: Path, path: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sweepengine", "run", str(campaign), "--store", str(path), "--no-progress"]
    return subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)


def _done(path: Path) -> set[int]:
    return {int(u) for u, d in enumerate(xr.open_zarr(path).unit_done.values) if d}


def _claim_files(path: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(claims_dir(path).glob("unit-*"))}


def _claimed_units(path: Path) -> set[int]:
    return {int(p.stem.split("-")[1]) for p in claims_dir(path).glob("unit-*.json")}


def _takeover_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if "taking over" in line or "expired; taking it" in line]


def _claim_file(path: Path, unit: int, pid: int, token: str) -> None:
    """A claim as ``Claims.try_claim`` writes it."""
    f = claims_dir(path) / f"unit-{unit}.json"
    f.write_text(json.dumps({"pid": pid, "host": HOST, "token": token, "unit": unit, "time": time.time()}))


def _zombie() -> subprocess.Popen:
    """A child killed and not reaped: its pid still answers ``kill(pid, 0)``."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    proc.send_signal(signal.SIGKILL)
    deadline = time.time() + 30
    while Path(f"/proc/{proc.pid}/stat").read_text().rpartition(")")[2].split()[0] != "Z":
        assert time.time() < deadline, "the killed child did not become a zombie"
        time.sleep(0.01)
    os.kill(proc.pid, 0)  # no error: only /proc tells it is dead
    return proc


def _reaped_pid() -> int:
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(proc.stdout)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="zombies are told by /proc (Linux)")
def test_status_tells_stale_claims_from_live_ones_and_the_next_run_takes_them_over(campaign, reference, tmp_path):
    path = tmp_path / "claimed.zarr"
    run_campaign(load_campaign(campaign), path, progress=False, max_units=4, log=lambda s: None)
    done = _done(path)
    pending = sorted(set(range(24)) - done)
    zombie, dead, alive = (
        _zombie(),
        _reaped_pid(),
        subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"]),
    )
    try:
        for u in pending[:5]:
            _claim_file(path, u, zombie.pid, "z" * 32)
        for u in pending[5:8]:
            _claim_file(path, u, dead, "d" * 32)
        _claim_file(path, pending[8], alive.pid, "a" * 32)
        _claim_file(path, min(done), _reaped_pid(), "w" * 32)  # left on a written unit: not counted
        # a killed driver's draft and set-aside claim files (hours old), and a fresh draft
        folder, hour_ago = claims_dir(path), time.time() - 3600.0
        old = [folder / f".unit-{pending[9]}.json.{'o' * 32}", folder / f"unit-{pending[10]}.json.expired-{'x' * 32}"]
        fresh = folder / f".unit-{pending[11]}.json.{'f' * 32}"
        for f in [*old, fresh]:
            f.write_text("{}")
        for f in old:
            os.utime(f, (hour_ago, hour_ago))
        before = _claim_files(path)
        status = format_status(path)
        print(status)
        drivers = "; ".join(sorted(f"pid {p} on {HOST}, no longer running" for p in (zombie.pid, dead)))
        assert f"being computed now: 1 units by 1 driver(s) (pid {alive.pid} on {HOST})" in status
        assert f"8 stale claims of 2 stopped drivers ({drivers}): the next run takes them over" in status
        assert _claim_files(path) == before  # status only reads

        first = _run(campaign, path)
        assert first.returncode == 0, first.stderr
        assert sorted(_takeover_lines(first.stderr)) == sorted(
            [
                f"sweepengine: taking over 5 units claimed by pid {zombie.pid} on {HOST}, which is no longer running",
                f"sweepengine: taking over 3 units claimed by pid {dead} on {HOST}, which is no longer running",
            ]
        ), first.stderr
        assert "1 pending units are being computed by other drivers" in first.stderr
        assert _done(path) == set(range(24)) - {pending[8]}
        # the run tidied what stopped drivers left: the dead claim on a written unit, the old
        # drafts; the fresh draft (a driver may be linking it now) stays
        assert min(done) not in _claimed_units(path) and not any(f.exists() for f in old) and fresh.exists()
        assert describe_claims(path, done=_done(path)) == [
            f"being computed now: 1 units by 1 driver(s) (pid {alive.pid} on {HOST})"
        ]
    finally:
        alive.kill()
        alive.wait()
        zombie.wait()
    # the live driver stops too: its claim turns stale, and the next run takes it
    assert describe_claims(path, done=_done(path)) == [
        f"1 stale claim of a stopped driver (pid {alive.pid} on {HOST}, no longer running): the next run takes it over"
    ]
    second = _run(campaign, path)
    assert second.returncode == 0, second.stderr
    assert _takeover_lines(second.stderr) == [
        f"sweepengine: taking over 1 unit claimed by pid {alive.pid} on {HOST}, which is no longer running"
    ]
    assert "complete" in second.stderr and _done(path) == set(range(24))
    assert _claimed_units(path) == set()
    assert_same_store(path, reference)


def test_sigkilled_driver_claims_are_stale_in_status_and_taken_over_once(campaign, reference, tmp_path):
    path = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "sweepengine", "run", str(campaign), "--store", str(path), "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    writes = claims_dir(path) / "writes.log"
    deadline = time.time() + 300
    while proc.poll() is None and not writes.exists() and time.time() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the driver ended before it wrote a unit"
    proc.send_signal(signal.SIGKILL)  # after its first unit, while it holds the next task's claims
    proc.wait()
    done = _done(path)
    claimed = _claimed_units(path)
    assert claimed - done, f"no claim of a pending unit left (done {sorted(done)}, claimed {sorted(claimed)})"
    before = _claim_files(path)
    status = subprocess.run(
        [sys.executable, "-m", "sweepengine", "status", str(path)], cwd=ROOT, env=ENV, capture_output=True, text=True
    )
    assert status.returncode == 0, status.stderr
    print(status.stdout)
    n = len(claimed - done)
    stale = f"{n} stale claim{'s' if n != 1 else ''} of a stopped driver (pid {proc.pid} on {HOST}, no longer running)"
    assert "being computed now" not in status.stdout and stale in status.stdout
    assert _claim_files(path) == before  # status only reads

    resumed = _run(campaign, path)
    assert resumed.returncode == 0, resumed.stderr
    lines = _takeover_lines(resumed.stderr)
    assert len(lines) == 1, resumed.stderr  # one line for the dead driver, not one per unit
    match = re.fullmatch(
        rf"sweepengine: taking over (\d+) units? claimed by pid {proc.pid} on {re.escape(HOST)}, "
        r"which is no longer running",
        lines[0],
    )
    # claims left on units the driver had written (a batch's units are written side by side, so
    # several may be) are tidied silently; the line counts the pending units taken over
    assert match and int(match.group(1)) == len(claimed - done), (lines[0], sorted(claimed), sorted(done))
    assert "complete" in resumed.stderr and not _claimed_units(path)
    assert_same_store(path, reference)
