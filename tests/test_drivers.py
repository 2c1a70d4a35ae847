"""Several drivers, one store (issue 11, item 4), with real processes on real stores.

Two ``python -m sweepengine run`` started together on a new path agree on one store (its creation
is atomic; the loser adopts the winner's) and both exit 0; drivers joining a half-filled store
claim only units nobody holds. The store's writes log (one line per unit written, with the
writer's pid and token) shows every unit computed exactly once, and the store equals a
single-driver run. Claims of dead drivers expire: same host, pid gone; any host, heartbeat old.
"""

from __future__ import annotations

import collections
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import xarray as xr

from sweepengine.campaign import load_campaign
from sweepengine.claims import Claims, claims_dir, read_writes
from sweepengine.runner import open_or_create, run_campaign
from sweepengine.status import format_status
from sweepengine.store import StoreExists, create_campaign
from tests.test_resume import assert_same_store

ROOT = Path(__file__).resolve().parent.parent
CAMPAIGN = Path(__file__).parent / "data" / "campaigns" / "drivers.toml"  # 12 units of 1 cell
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    run_campaign(load_campaign(CAMPAIGN), path, progress=False, log=lambda s: None)
    return path


def _start(path: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sweepengine", "run", str(CAMPAIGN), "--store", str(path), "--no-progress"]
    return subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run_together(path: Path, n: int = 2) -> list[tuple[int, str, str]]:
    procs = [_start(path) for _ in range(n)]
    outputs = [p.communicate(timeout=600) for p in procs]
    return [(p.returncode, out, err) for p, (out, err) in zip(procs, outputs, strict=True)]


def _writes_per_unit(path: Path) -> collections.Counter:
    return collections.Counter(w["unit"] for w in read_writes(path))


def test_two_drivers_started_together_on_a_new_path(reference, tmp_path):
    path = tmp_path / "new.zarr"
    results = _run_together(path)
    for rc, _out, err in results:
        assert rc == 0, err
    n_units = int(xr.open_zarr(reference).unit_done.size)
    writes = _writes_per_unit(path)
    assert writes == collections.Counter(range(n_units)), writes  # every unit written exactly once
    writers = collections.Counter(w["token"] for w in read_writes(path))
    print(f"units per driver: {sorted(writers.values())}")
    assert_same_store(path, reference)
    assert not list(claims_dir(path).glob("unit-*.json")) and not list(tmp_path.glob(".new.zarr.creating*"))


def test_drivers_joining_a_half_filled_store_being_filled(reference, tmp_path):
    path = tmp_path / "half.zarr"
    first = run_campaign(load_campaign(CAMPAIGN), path, progress=False, max_units=5, log=lambda s: None)
    assert first.units_written == 5
    # a resumes the half-filled store and b joins it at once: started together, so that b is not
    # late for a store that a fills in about two seconds (waiting for a's first write made b
    # arrive after a had finished once early exit got faster: "campaign already complete")
    a = _start(path)
    b = _start(path)
    (_, err_a), (_, err_b) = a.communicate(timeout=600), b.communicate(timeout=600)
    assert a.returncode == 0, err_a
    assert b.returncode == 0, err_b
    assert "7 of 12 units pending" in err_a and " of 12 units pending" in err_b  # logged (stderr)
    assert _writes_per_unit(path) == collections.Counter(range(12))
    by_pid = collections.Counter(w["pid"] for w in read_writes(path))
    print(f"units written: in-process {by_pid[os.getpid()]}, a {by_pid[a.pid]}, b {by_pid[b.pid]}")
    assert_same_store(path, reference)


def _dead_pid() -> int:
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(proc.stdout)


def _claim_file(path: Path, unit: int, pid: int, host: str, age: float = 0.0) -> Path:
    folder = claims_dir(path)
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / f"unit-{unit}.json"
    f.write_text(json.dumps({"pid": pid, "host": host, "token": "x" * 32, "unit": unit, "time": time.time() - age}))
    os.utime(f, (time.time() - age, time.time() - age))
    return f


def test_claims_of_dead_drivers_expire_and_live_ones_are_respected(reference, tmp_path):
    spec = load_campaign(CAMPAIGN)
    path = tmp_path / "claimed.zarr"
    open_or_create(spec, path, "cpu", "CPU")
    here = socket.gethostname()
    dead = _dead_pid()
    _claim_file(path, 0, dead, here)  # this host, process gone
    _claim_file(path, 1, 1, "elsewhere", age=3600.0)  # another host, heartbeat an hour old
    live = _claim_file(path, 2, 1, "elsewhere")  # another host, fresh heartbeat: respected
    proc = _start(path)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert "1 pending units are being computed by other drivers" in err  # logged (stderr)
    assert f"taking over 1 unit claimed by pid {dead} on {here}, which is no longer running" in err
    assert "taking over 1 unit claimed by pid 1 on elsewhere, whose heartbeat stopped 60 min ago" in err
    writes = _writes_per_unit(path)
    assert writes == collections.Counter(u for u in range(12) if u != 2)
    assert not bool(xr.open_zarr(path).unit_done.values[2]) and live.exists()
    running = format_status(path)
    assert "being computed now: 1 units by 1 driver(s) (pid 1 on elsewhere)" in running
    assert "ETA: about " in running or "ETA: any moment" in running, running
    # the other host's driver dies: its heartbeat stops, the claim expires, the unit is taken
    old = time.time() - 3600.0
    os.utime(live, (old, old))
    status = format_status(path)
    assert "being computed now" not in status
    assert "1 stale claim of a stopped driver (pid 1 on elsewhere, no heartbeat for 60 min)" in status
    assert "of computing left (no driver running now)" in status
    again = _start(path)
    out, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    assert "taking over 1 unit claimed by pid 1 on elsewhere, whose heartbeat stopped 60 min ago" in err
    assert _writes_per_unit(path) == collections.Counter(range(12))
    assert_same_store(path, reference)


def test_claims_are_exclusive_and_break_only_when_expired(tmp_path):
    store = tmp_path / "s.zarr"
    store.mkdir()
    a, b = Claims(store), Claims(store)
    try:
        assert a.try_claim(3) and not b.try_claim(3) and not a.try_claim(3)
        assert b.holder(3)["token"] == a.token and b.others_active() == 1
        a.release(3)
        assert b.try_claim(3) and b.holder(3)["token"] == b.token
        _claim_file(store, 4, _dead_pid(), socket.gethostname())
        assert a.try_claim(4) and a.holder(4)["token"] == a.token
    finally:
        a.close()
        b.close()
    assert not list(claims_dir(store).glob("unit-*"))


def test_a_driver_dying_while_it_writes_a_claim_leaves_no_claim(tmp_path, monkeypatch):
    """Death in the middle of writing a claim (simulated: the content's serialisation raises) leaves
    no claim file: another driver takes the unit at once. Claims were once created empty (O_EXCL)
    and then filled; one killed in between stayed as an empty claim with no pid to find dead, held
    the unit until its heartbeat went stale (120 s), and a resume ended with that unit missing."""
    import json
    import types

    import sweepengine.claims as claims_module

    def dying(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing the claim")

    store = tmp_path / "s.zarr"
    store.mkdir()
    a, b = Claims(store), Claims(store)
    try:
        fake = types.SimpleNamespace(dump=dying, dumps=dying, loads=json.loads)
        monkeypatch.setattr(claims_module, "json", fake)
        with pytest.raises(KeyboardInterrupt):
            a.try_claim(5)
        monkeypatch.undo()
        assert not list(claims_dir(store).glob("unit-*"))
        assert b.try_claim(5) and b.holder(5)["token"] == b.token
    finally:
        a.close()
        b.close()


def test_concurrent_creation_agrees_on_one_store(tmp_path):
    spec = load_campaign(CAMPAIGN)
    path = tmp_path / "race.zarr"
    barrier = threading.Barrier(4)
    errors: list[BaseException] = []

    def create() -> None:
        try:
            barrier.wait()
            open_or_create(spec, path, "cpu", "CPU")
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=create) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert int(xr.open_zarr(path).unit_done.size) == 12
    assert not list(tmp_path.glob(".race.zarr.creating*"))
    with pytest.raises(StoreExists):
        create_campaign(path, grid={}, unit_chunks={}, times=[], cell_seed=[], attrs={})
