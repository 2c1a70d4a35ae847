"""The runner's independence from how it runs: workers, batching and unit layout.

``--workers 2`` (a real Dask LocalCluster of two processes) gives the same store as the
in-process run; so do other ``systems_per_batch`` / ``cells_per_unit`` choices (a different unit
layout, same cells and seeds), because the engine is deterministic per system on CPU.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sweepengine.campaign import load_campaign, parse_campaign
from sweepengine.cli import VERBS, build_parser, main
from sweepengine.grid import cell_seeds, make_grid
from sweepengine.runner import estimate, make_tasks, run_campaign

DATA = Path(__file__).parent / "data" / "campaigns"
TINY = DATA / "tiny.toml"
#: the tiny campaign as one batch of twelve one-cell units
ONE_BATCH_OF_UNITS = ("systems_per_batch = 4\ncells_per_unit = 2", "systems_per_batch = 12\ncells_per_unit = 1")
RESULTS = ("final", "series", "diverged", "relax_residual", "exit_time", "cell_seed")


def assert_same_cells(a: Path, b: Path) -> None:
    x, y = xr.open_zarr(a), xr.open_zarr(b)
    for name in RESULTS:
        u, v = x[name].values, y[name].values
        assert np.array_equal(u, v, equal_nan=u.dtype.kind == "f"), f"{name}: {np.sum(u != v)} values differ"
    for name in x.coords:
        assert np.array_equal(x[name].values, y[name].values), name


@pytest.fixture(scope="module")
def in_process(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("inproc") / "a.zarr"
    assert main(["run", str(TINY), "--store", str(path), "--no-progress"]) == 0
    return path


def test_two_dask_workers_give_the_same_store(in_process, tmp_path, capsys):
    path = tmp_path / "dask.zarr"
    assert main(["run", str(TINY), "--store", str(path), "--workers", "2", "--no-progress"]) == 0
    assert "LocalCluster, 2 worker processes" in capsys.readouterr().err  # logged
    assert_same_cells(path, in_process)
    x, y = xr.open_zarr(path), xr.open_zarr(in_process)
    assert bool(x.unit_done.all()) and x.unit_done.size == y.unit_done.size
    assert {k: v for k, v in x.attrs.items() if k != "created"} == {k: v for k, v in y.attrs.items() if k != "created"}


@pytest.mark.parametrize("layout", ["systems_per_batch = 1", "systems_per_batch = 12\ncells_per_unit = 12"])
def test_batching_and_unit_layout_do_not_change_cells(in_process, tmp_path, layout):
    text = TINY.read_text().replace("systems_per_batch = 4\ncells_per_unit = 2", layout)
    spec = parse_campaign(text)
    assert spec.campaign_hash == load_campaign(TINY).campaign_hash
    path = tmp_path / "other.zarr"
    run_campaign(spec, path, progress=False, log=lambda s: None)
    assert_same_cells(path, in_process)


def test_a_campaign_logs_its_batches_phases(tmp_path):
    """The run's last lines: the wall time, and the seconds of its batches' phases summed (flock
    relaxation, integration, store writes); with systems_per_batch = 1 every cell is a batch."""
    import re

    text = TINY.read_text().replace("systems_per_batch = 4\ncells_per_unit = 2", "systems_per_batch = 1")
    lines: list[str] = []
    run_campaign(parse_campaign(text), tmp_path / "p.zarr", progress=False, log=lines.append)
    (line,) = [s for s in lines if "summed over its batches" in s]
    got = dict(re.findall(r"(flocks|integrate|store writes) ([\d.]+(?:e-?\d+)?)", line))
    assert set(got) == {"flocks", "integrate", "store writes"} and float(got["integrate"]) > 0
    wall = float(re.search(r"in ([\d.]+) s;", next(s for s in lines if " wrote " in s)).group(1))
    # in process one batch computes at a time (beside the writes of the one before): each sum fits the wall
    assert float(got["flocks"]) + float(got["integrate"]) <= wall + 0.05 and float(got["store writes"]) <= wall + 0.05


def test_tasks_hold_one_agent_count_and_respect_the_batch_size():
    text = TINY.read_text().replace("N = 5", "N = [5, 6]").replace("systems_per_batch = 4", "systems_per_batch = 5")
    spec = parse_campaign(text)
    grid = make_grid(spec)
    seeds = np.zeros(spec.shape, dtype=np.uint64)
    tasks = make_tasks(spec, grid, list(range(grid.n_units)), seeds)
    assert sorted(u for t in tasks for u in t.units) == list(range(grid.n_units))
    for t in tasks:
        assert sum(t.counts) <= 5 and len(set(t.kwargs["n_a"])) == 1


def test_resume_keeps_the_store_layout_of_its_creation(tmp_path):
    spec = load_campaign(TINY)
    path = tmp_path / "s.zarr"
    run_campaign(spec, path, progress=False, max_units=1, log=lambda s: None)
    relaid = parse_campaign(TINY.read_text().replace("cells_per_unit = 2", "cells_per_unit = 12"))
    run_campaign(relaid, path, progress=False, log=lambda s: None)
    ds = xr.open_zarr(path)
    assert ds.unit_done.size == 6 and bool(ds.unit_done.all()) and ds.attrs["unit_chunks"]["lam"] == 1


def test_estimate_counts_the_work():
    spec = load_campaign(TINY)
    e = estimate(spec)
    n_steps, M = 400, 10
    expected = 12 * (4 * n_steps * M * (M - 1) + 500 * 2 * 5 * 4)
    assert e["cells"] == 12 and e["units"] == 6 and e["pair_evals"] == pytest.approx(expected)
    assert e["store_bytes"] >= 12 * 21 * 17 * 4


def test_verbs_table_is_extensible():
    assert [v.name for v in VERBS][:2] == ["run", "status"]
    args = build_parser().parse_args(["run", "--store", "x.zarr", "--workers", "3"])
    assert args.workers == 3 and args.campaign is None
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", "--store", "x.zarr", "--workers", "2", "--scheduler", "tcp://h:1"])
    assert exc.value.code == 2


def test_scheduler_address_joins_an_existing_cluster(in_process, tmp_path, capsys):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        path = tmp_path / "remote.zarr"
        rc = main(["run", str(TINY), "--store", str(path), "--scheduler", cluster.scheduler_address, "--no-progress"])
        assert rc == 0
        assert f"Dask scheduler {cluster.scheduler_address} (1 workers)" in capsys.readouterr().err  # logged
    assert_same_cells(path, in_process)


def test_fast_math_is_part_of_the_physics_and_reaches_the_engine():
    from sweepengine.specs import CollisionBatch

    plain = load_campaign(TINY)
    fast = parse_campaign(TINY.read_text().replace("[run]", "[run]\nfast_math = true"))
    assert fast.campaign_hash != plain.campaign_hash and "fast_math = true" in fast.canonical
    grid = make_grid(fast)
    (task,) = make_tasks(fast, grid, [0], np.zeros(fast.shape, dtype=np.uint64))
    if "fast_math" in CollisionBatch.__dataclass_fields__:
        assert task.kwargs["fast_math"] is True
        assert CollisionBatch(**task.kwargs).fast_math is True
    else:  # the engine has no fast-math build: nothing is passed
        assert "fast_math" not in task.kwargs
    (task,) = make_tasks(plain, make_grid(plain), [0], np.zeros(plain.shape, dtype=np.uint64))
    assert "fast_math" not in task.kwargs


def test_early_exit_is_on_by_default_reaches_the_engine_and_is_stored(in_process):
    from sweepengine.campaign import CampaignError
    from sweepengine.specs import CollisionBatch

    plain = load_campaign(TINY)
    off = parse_campaign(TINY.read_text().replace("[run]", "[run]\nearly_exit = false"))
    on = parse_campaign(TINY.read_text().replace("[run]", "[run]\nearly_exit = true"))
    assert plain.early_exit and on.early_exit and not off.early_exit
    # on is the default and adds nothing to the identity; off is other numbers, so another store
    assert on.campaign_hash == plain.campaign_hash and "early_exit" not in plain.canonical
    assert off.campaign_hash != plain.campaign_hash and "early_exit = false" in off.canonical
    assert parse_campaign(off.canonical).early_exit is False
    # ... but the same collisions: the cells' seeds leave early_exit out
    np.testing.assert_array_equal(cell_seeds(off), cell_seeds(plain))
    for spec in (plain, off):
        (task,) = make_tasks(spec, make_grid(spec), [0], np.zeros(spec.shape, dtype=np.uint64))
        assert CollisionBatch(**task.kwargs).early_exit is spec.early_exit
    with pytest.raises(CampaignError, match=r"\[run\]\.early_exit: must be true or false"):
        parse_campaign(TINY.read_text().replace("[run]", "[run]\nearly_exit = 1"))
    exit_time = xr.open_zarr(in_process).exit_time
    assert exit_time.dims == xr.open_zarr(in_process).diverged.dims
    t = exit_time.values
    assert np.all(np.isnan(t) | ((t > 0) & (t < plain.T)))


@pytest.mark.cuda
def test_campaign_on_cuda(tmp_path):
    """On a GPU: the tiny campaign into a store, resumed with other batching, same cells."""
    from conftest import warp_devices

    if "cuda:0" not in warp_devices():
        pytest.skip("Warp sees no cuda:0 device")
    spec = load_campaign(TINY).with_device("cuda:0")
    one = tmp_path / "gpu.zarr"
    report = run_campaign(spec, one, progress=False, log=print)
    assert report.cells_done == 12
    ds = xr.open_zarr(one)
    assert ds.attrs["device"] == "cuda:0" and ds.attrs["device_name"] != "CPU"
    assert bool(ds.unit_done.all()) and np.isfinite(ds.final.values).all() and not ds.diverged.values.any()
    # stopped after two units, resumed with one system per batch: the engine is per-system deterministic
    other = parse_campaign(TINY.read_text().replace("systems_per_batch = 4", "systems_per_batch = 1"))
    two = tmp_path / "gpu2.zarr"
    run_campaign(spec, two, progress=False, max_units=2, log=print)
    run_campaign(other.with_device("cuda:0"), two, progress=False, log=print)
    assert_same_cells(two, one)


def test_dask_scheduler_keeps_a_bounded_window_of_tasks():
    from sweepengine.scheduling import DaskScheduler

    with DaskScheduler.local(1) as scheduler:
        scheduler.in_flight = 1  # one task in flight: every later task is submitted during iteration
        out = dict(scheduler.map_unordered(abs, range(-9, 1)))
    assert out == {k: abs(k) for k in range(-9, 1)}


def test_a_batchs_units_written_side_by_side_equal_one_at_a_time(in_process, tmp_path, monkeypatch):
    """Units of one batch are written on several threads (runner.WRITE_THREADS): the store is the
    one-thread store cell for cell, and every unit is marked done."""
    import sweepengine.runner as runner

    spec = parse_campaign(TINY.read_text().replace(ONE_BATCH_OF_UNITS[0], ONE_BATCH_OF_UNITS[1]))
    stores = {}
    for threads in (1, 4):
        monkeypatch.setattr(runner, "WRITE_THREADS", threads)
        stores[threads] = tmp_path / f"threads{threads}.zarr"
        run_campaign(spec, stores[threads], progress=False, log=lambda s: None)
        assert bool(xr.open_zarr(stores[threads]).unit_done.all())
    assert_same_cells(stores[4], stores[1])
    assert_same_cells(stores[4], in_process)


def test_a_failed_unit_write_stops_the_run_and_keeps_the_units_written(in_process, tmp_path, monkeypatch):
    """One unit's write fails while its batch's other units are written beside it: the run raises
    the write's error, the units that were written stay done, and a rerun completes the store."""
    from sweepengine.store import CampaignWriter

    spec = parse_campaign(TINY.read_text().replace(ONE_BATCH_OF_UNITS[0], ONE_BATCH_OF_UNITS[1]))
    path = tmp_path / "failed.zarr"
    write_unit = CampaignWriter.write_unit

    def failing(self, unit, *args, **kwargs):
        if unit == 5:
            raise OSError("disk full (injected)")
        return write_unit(self, unit, *args, **kwargs)

    monkeypatch.setattr(CampaignWriter, "write_unit", failing)
    with pytest.raises(OSError, match="injected"):
        run_campaign(spec, path, progress=False, log=lambda s: None)
    done = xr.open_zarr(path).unit_done.values
    assert not done[5] and done.sum() >= 1, done  # the failed unit pending, the others of its batch kept
    monkeypatch.setattr(CampaignWriter, "write_unit", write_unit)
    lines: list[str] = []
    run_campaign(spec, path, progress=False, log=lines.append)
    assert any(f"{int((~done).sum())} of {done.size} units pending" in s for s in lines), lines
    assert bool(xr.open_zarr(path).unit_done.all())
    assert_same_cells(path, in_process)
