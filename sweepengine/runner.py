"""Run a campaign into its store: create or resume, batch pending units, write results.

Data flow (architecture.md): CampaignSpec -> grid cells -> work units (= store chunks) -> tasks
(pending units of one padded agent count M, up to ``systems_per_batch`` cells) -> ``CollisionBatch``
-> ``engine.simulate`` on a worker -> arrays back to the driver -> one chunk write per unit, then
its ``unit_done`` flag. A batch's units are written side by side on ``WRITE_THREADS`` threads (each
unit its own chunks, so the writes are independent; Zstd encoding releases the GIL): the last
batch's write is the one the device cannot hide. The engine is deterministic per system whatever
the batch, so on CPU a resumed or parallel run gives the same store values as an uninterrupted
in-process one.

A driver computes only units it has claimed (``sweepengine.claims``), claimed lazily as tasks are
handed to the scheduler, so several drivers fill one store between them. Progress is counted in
pair evaluations (``sweepengine.progress``); in process the engine runs each batch's time loop in
segments of about a second, which moves the bar inside a batch and lets Ctrl-C (``stop``) end the
run within a segment, keeping every unit already written.
"""

from __future__ import annotations

import contextlib
import datetime
import functools
import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sweepengine.campaign import CampaignSpec
from sweepengine.claims import Claims
from sweepengine.features import FEATURE_NAMES, INDEX
from sweepengine.geometry import GEOMETRY_CONVENTION, overlap_warning, overlapping_start
from sweepengine.grid import Grid, batch_kwargs, cell_seeds, make_grid
from sweepengine.progress import (
    Progress,
    ProgressCallback,
    cell_costs,
    format_duration,
    interrupt_guard,
    relaxation_pair_evaluations,
    time_loop_pair_evaluations,
    unit_costs,
)
from sweepengine.provenance import code_version, package_version, source_digest
from sweepengine.scheduling import Cancelled, Pipelined
from sweepengine.seeds import ENGINE_SEED_RULE, engine_seeds
from sweepengine.specs import CollisionBatch, history_bytes_per_system
from sweepengine.store import (
    CampaignWriter,
    StoreError,
    StoreExists,
    check_creatable,
    create_campaign,
    is_campaign,
    read_attrs,
)

#: assumed CPU throughput for --dry-run estimates: directed pair-force evaluations per second per
#: process (``progress.time_loop_pair_evaluations`` + ``relaxation_pair_evaluations``); measured: the
#: quickstart, 1.1e9 evaluations, in 33 s on one core of a 2-core CPU machine (before early exit,
#: which makes a sweep with scatter cells faster than this predicts)
CPU_PAIR_RATE = 3.5e7


@dataclass(frozen=True)
class Task:
    """Units run as one engine batch: ``kwargs`` for CollisionBatch over their cells, in order."""

    units: tuple[int, ...]
    counts: tuple[int, ...]
    region_shapes: tuple[tuple[int, ...], ...]
    kwargs: dict


@dataclass(frozen=True)
class RunReport:
    """What a run did: units and cells written now, cells done in the store, wall seconds."""

    units_written: int
    cells_written: int
    cells_done: int
    cells_total: int
    seconds: float
    already_complete: bool
    interrupted: bool = False
    held_elsewhere: int = 0  # pending units other live drivers were computing when this run ended


def compute_task(
    task: Task,
    progress: Callable[[float], None] | None = None,
    stop: threading.Event | None = None,
    segment_seconds: float = 1.0,
) -> dict[str, np.ndarray | float]:
    """Simulate one task (runs on a worker; imports the engine here, never at module import).

    progress(fraction) is called after every engine segment of about ``segment_seconds`` (in
    process only); once ``stop`` is set the task gives up at the next segment (``Cancelled``).
    Without either, the time loop is one kernel launch.
    """
    from sweepengine.engine import simulate

    started = time.time()
    batch = CollisionBatch(**task.kwargs)
    on_segment = None
    if progress is not None or stop is not None:

        def on_segment(done: int, total: int) -> None:
            if stop is not None and stop.is_set():
                raise Cancelled(f"units {task.units}")
            if progress is not None:
                progress(done / max(total, 1))

    if stop is not None and stop.is_set():
        raise Cancelled(f"units {task.units}")
    result = simulate(batch, on_segment=on_segment, segment_seconds=segment_seconds)
    out = {
        "final": result.final,
        "series": result.features,
        "diverged": result.diverged,
        "relax_residual": result.relax_residual,
        "exit_time": result.exit_time,
        "exit_kind": result.exit_kind,
        "flock_radius": result.flock_radius,
        "started": started,
        "finished": time.time(),
        "seconds": dict(result.seconds),  # the batch's phases (engine.BatchResult.seconds)
    }
    if batch.snapshot_systems:
        out["snapshot_x"] = result.snapshot_x
        out["snapshot_v"] = result.snapshot_v
    return out


def device_info(device: str) -> tuple[str, str]:
    """(resolved device, its name) where the engine runs; ValueError if the device is not there."""
    from sweepengine.engine import device_name, resolve_device

    resolved = resolve_device(device)
    return resolved, device_name(resolved)


def store_attrs(spec: CampaignSpec, device: str, device_name: str) -> dict:
    """The metadata a new store gets (store contract)."""
    return {
        "campaign": spec.canonical,
        "campaign_hash": spec.campaign_hash,
        "campaign_name": spec.name,
        "campaign_source": spec.source,
        "geometry": GEOMETRY_CONVENTION,
        "engine_seed": ENGINE_SEED_RULE,
        "fixed": spec.fixed,
        "code_version": code_version(),
        "source_digest": source_digest(),
        "sweepengine_version": package_version("sweepengine"),
        "warp_version": package_version("warp-lang"),
        "device": device,
        "device_name": device_name,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "feature_names": list(FEATURE_NAMES),
    }


def _device_kind(device: str) -> str:
    return "cpu" if device == "cpu" else "cuda"


def check_store(spec: CampaignSpec, path: str | Path) -> dict | None:
    """Attributes of the existing store at ``path`` if it may take ``spec``'s results, None if absent.

    Raises StoreError for a path that is not a campaign store, a store of another campaign, or a
    store made on another kind of device (CPU and GPU results are never mixed). Changes nothing.
    """
    path = Path(path)
    if not path.exists():
        check_creatable(path)
        return None
    if not is_campaign(path):
        raise StoreError(f"{path}: exists and is not a sweepengine campaign store; refusing to touch it")
    attrs = read_attrs(path)
    if attrs["campaign_hash"] != spec.campaign_hash:
        raise StoreError(
            f"{path}: made from a different campaign (store {attrs['campaign_hash'][:12]}, "
            f"this campaign {spec.campaign_hash[:12]}); refusing to mix results - use another --store"
        )
    if _device_kind(attrs["device"]) != _device_kind(spec.device):
        raise StoreError(
            f"{path}: made on device {attrs['device']}, this run asks for {spec.device}; refusing to mix results"
        )
    return attrs


def open_or_create(spec: CampaignSpec, path: str | Path, device: str, device_name: str) -> tuple[CampaignWriter, Grid]:
    """The writer of the store at ``path`` for ``spec``: created if absent, else checked (``check_store``)."""
    path = Path(path)
    attrs = check_store(spec.with_device(device), path)
    if attrs is not None:
        grid = make_grid(spec, chunks=attrs["unit_chunks"])
    else:
        grid = make_grid(spec)
        n_saves = spec.T / spec.save_interval
        times = np.arange(round(n_saves) + 1) * spec.save_interval
        snap_times, n_agents = None, None
        if spec.snapshot_interval is not None:
            n_snap = round(spec.T / spec.snapshot_interval) + 1
            snap_times = np.arange(n_snap) * spec.snapshot_interval
            n_agents = max(spec.axes["N"]) + max(spec.axes.get("N_B", spec.axes["N"]))
        try:
            create_campaign(
                path,
                grid=spec.coords(),
                unit_chunks=dict(zip(grid.axes, grid.chunks, strict=True)),
                times=times,
                cell_seed=cell_seeds(spec),
                attrs=store_attrs(spec, device, device_name),
                snap_times=snap_times,
                n_agents=n_agents,
            )
        except StoreExists:  # another driver created it first: use theirs if it is this campaign's
            attrs = check_store(spec.with_device(device), path)
            grid = make_grid(spec, chunks=attrs["unit_chunks"])
    return CampaignWriter(path), grid


def pack_units(spec: CampaignSpec, grid: Grid, units: list[int]) -> list[list[int]]:
    """``units`` in engine batches: one (N, N_B) each, up to systems_per_batch cells per batch."""
    axis = {a: k for k, a in enumerate(grid.axes)}
    groups: dict[tuple[int, ...], list[int]] = {}
    for u in units:
        region = grid.unit_region(u)
        key = tuple(region[axis[a]].start for a in ("N", "N_B") if a in axis)
        groups.setdefault(key, []).append(u)
    batches = []
    for members in groups.values():
        batch: list[int] = []
        size = 0
        for u in members:
            n = int(np.prod([r.stop - r.start for r in grid.unit_region(u)]))
            if batch and size + n > spec.systems_per_batch:
                batches.append(batch)
                batch, size = [], 0
            batch.append(u)
            size += n
        if batch:
            batches.append(batch)
    return batches


def make_tasks(spec: CampaignSpec, grid: Grid, units: list[int], seeds: np.ndarray) -> list[Task]:
    """One task per engine batch of ``units`` (``pack_units``)."""
    flat_seeds = seeds.reshape(-1)
    fast_math = spec.fast_math is not None and "fast_math" in CollisionBatch.__dataclass_fields__
    tasks = []
    for batch in pack_units(spec, grid, units):
        cells = [grid.unit_cells(v) for v in batch]
        flat = np.concatenate(cells)
        kwargs = batch_kwargs(spec, flat, flat_seeds[flat])
        if spec.snapshot_interval is not None:
            kwargs["snapshot_systems"] = tuple(range(len(flat)))
        if fast_math:
            kwargs["fast_math"] = spec.fast_math
        shapes = tuple(tuple(r.stop - r.start for r in grid.unit_region(v)) for v in batch)
        tasks.append(Task(tuple(batch), tuple(len(c) for c in cells), shapes, kwargs))
    return tasks


def split_result(task: Task, result: dict) -> list[tuple[int, dict[str, np.ndarray]]]:
    """Per-unit arrays shaped [region..., extra...] from a task's result."""
    out = []
    start = 0
    for unit, count, shape in zip(task.units, task.counts, task.region_shapes, strict=True):
        part = {}
        for name, value in result.items():
            if isinstance(value, np.ndarray):
                chunk = value[start : start + count]
                part[name] = chunk.reshape(shape + chunk.shape[1:])
        out.append((unit, part))
        start += count
    return out


#: threads that write one batch's units side by side (``run_campaign``)
WRITE_THREADS = max(1, min(8, os.cpu_count() or 1))


def run_campaign(
    spec: CampaignSpec,
    store: str | Path,
    *,
    scheduler=None,
    progress: bool = True,
    max_units: int | None = None,
    log: Callable[[str], None] = print,
    on_progress: ProgressCallback | None = None,
    stop: threading.Event | None = None,
    segment_seconds: float = 1.0,
) -> RunReport:
    """Run (or resume) ``spec`` into ``store``; see the module docstring.

    scheduler: a ``Pipelined`` (default: in-process, the next batch computes while this one is
    written), ``InProcess`` or ``DaskScheduler`` (the device is resolved on a worker);
    max_units: stop after writing that many units (the rest stay pending for a later run);
    log: where one-line messages go; on_progress(done, total): pair evaluations (``progress``),
    called as in-process batches advance (every engine segment of about ``segment_seconds``)
    and as results are written; stop: set it to stop early (as the first Ctrl-C does in the main
    thread): batches not started are cancelled, the running one gives up at its next segment, what
    is computed is written; the report says ``interrupted``.

    Units are claimed before they are computed (``sweepengine.claims``), so several drivers, on
    one machine or many, fill one store without computing a unit twice.
    """
    t0 = time.time()
    scheduler = scheduler or Pipelined()
    device, name = scheduler.call(device_info, spec.device)
    spec = spec.with_device(device)
    if max(spec.axes.get("tau", (0.0,))) > 0:  # refuse a history that cannot fit, before anything runs
        from sweepengine.engine import check_history_fits

        n_max = max(spec.axes["N"]) + max(spec.axes.get("N_B", spec.axes["N"]))
        scheduler.call(check_history_fits, max(spec.axes["tau"]), spec.dt, n_max, device)
    writer, grid = open_or_create(spec, store, device, name)
    claims = Claims(store)
    writer.clean_partials(older_than=60.0 if claims.others_active() else 0.0)
    done = writer.done()
    claims.tidy(np.flatnonzero(done).tolist())
    unit_cells = np.asarray(writer.array("unit_cells")[:])
    cells_done = int(unit_cells[done].sum())
    pending = [int(u) for u in np.flatnonzero(~done)]
    if not pending:
        claims.close()
        log(f"{store}: campaign already complete ({grid.n_cells} cells); nothing to do")
        return RunReport(0, 0, cells_done, grid.n_cells, time.time() - t0, True)
    seeds = engine_seeds(writer.array("cell_seed")[:], writer.attrs.get("engine_seed"))
    costs = unit_costs(cell_costs(spec.coords(), grid.axes, round(spec.T / spec.dt)), grid.chunks)
    log(
        f"{store}: {len(pending)} of {grid.n_units} units pending ({grid.n_cells - cells_done} of {grid.n_cells} "
        f"cells) on {device}, {scheduler.description}"
    )
    stop = stop if stop is not None else threading.Event()
    bar = Progress(costs.sum(), costs[done].sum(), grid.n_cells, cells_done, bar=progress, on_progress=on_progress)
    in_process = getattr(scheduler, "supports_stop", False)
    fn = compute_task
    if in_process:  # progress inside a batch, and a way to abandon it
        fn = functools.partial(_compute_reporting, bar=bar, stop=stop, segment_seconds=segment_seconds)
    tasks = _claimed_tasks(spec, grid, pending, seeds, writer, claims, max_units, stop)
    units_written = cells_written = overlapping = 0
    phases = {"flocks": 0.0, "integrate": 0.0, "store writes": 0.0}  # summed over batches
    try:
        # in process, the first Ctrl-C asks the compute thread to stop (see Pipelined); on Dask it
        # stays a KeyboardInterrupt (closing the client cancels the cluster's work)
        with (
            interrupt_guard(stop) if in_process else contextlib.nullcontext(),
            ThreadPoolExecutor(WRITE_THREADS, thread_name_prefix="sweepengine-write") as pool,
        ):
            results = scheduler.map_unordered(fn, _started(tasks, bar, costs), **({"stop": stop} if in_process else {}))
            for task, result in results:
                for name, value in result.get("seconds", {}).items():
                    phases[name] = phases.get(name, 0.0) + value
                t_write = time.perf_counter()
                parts = split_result(task, result)
                when = {"started": result["started"], "finished": result["finished"]}
                writes = [pool.submit(writer.write_unit, u, grid.unit_region(u), a, **when) for u, a in parts]
                for (unit, _), done_writing in zip(parts, writes, strict=True):
                    done_writing.result()  # in unit order; a failed write raises here
                    claims.record_write(unit)
                    claims.release(unit)
                    units_written += 1
                    cells_written += int(unit_cells[unit])
                phases["store writes"] += time.perf_counter() - t_write
                bar.finish(task.units, sum(task.counts))
                overlapping += int(
                    overlapping_start(result["series"][:, 0, INDEX["separation"]], result["flock_radius"]).sum()
                )
    finally:
        bar.close()
        claims.close()  # releases the claims of units not written (cancelled, abandoned, failed)
    interrupted = stop.is_set()
    cells_done = int(unit_cells[writer.done()].sum())  # other drivers' units included
    held = 0 if interrupted else _held_elsewhere(writer, claims)
    seconds = time.time() - t0
    state = "complete" if cells_done == grid.n_cells else f"{cells_done}/{grid.n_cells} cells done"
    summed = ", ".join(f"{name} {t:.3g}" for name, t in phases.items())  # a small campaign's too
    log(f"{store}: wrote {units_written} units ({cells_written} cells) in {seconds:.1f} s; {state}")
    if units_written:  # the phases of batches that ran side by side, or beside writes, overlap
        log(f"{store}: seconds summed over its batches (they may overlap): {summed}")
    if overlapping:
        logging.getLogger("sweepengine").warning(overlap_warning(store, overlapping, cells_written))
    if held:
        log(f"{store}: {held} pending units are being computed by other drivers (sweepengine status {store})")
    return RunReport(units_written, cells_written, cells_done, grid.n_cells, seconds, False, interrupted, held)


def _compute_reporting(task: Task, *, bar: Progress, stop: threading.Event, segment_seconds: float) -> dict:
    """``compute_task`` in process, reporting each segment to ``bar``."""
    try:
        return compute_task(task, lambda f: bar.advance(task.units, f), stop, segment_seconds)
    except BaseException:
        bar.abandon(task.units)
        raise


def _started(tasks: Iterator[Task], bar: Progress, costs: np.ndarray) -> Iterator[Task]:
    for task in tasks:
        bar.start(task.units, float(costs[list(task.units)].sum()))
        yield task


def _claimed_tasks(
    spec: CampaignSpec,
    grid: Grid,
    pending: list[int],
    seeds: np.ndarray,
    writer: CampaignWriter,
    claims: Claims,
    max_units: int | None,
    stop: threading.Event,
) -> Iterator[Task]:
    """Tasks of pending units this driver has claimed, claimed lazily as the scheduler asks.

    Units are taken in ``make_tasks``' grouping (one agent count per task, up to
    systems_per_batch cells); a unit another live driver holds is skipped, and one finished since
    the first read of the completion record is released again.
    """
    taken = 0
    for planned in make_tasks(spec, grid, pending, seeds):
        mine = []
        for u in planned.units:
            if stop.is_set() or (max_units is not None and taken >= max_units):
                break
            if not claims.try_claim(u):
                continue
            if bool(writer.array("unit_done")[u]):
                claims.release(u)
                continue
            mine.append(u)
            taken += 1
        if mine:
            yield from make_tasks(spec, grid, mine, seeds)
        if stop.is_set() or (max_units is not None and taken >= max_units):
            return


def _held_elsewhere(writer: CampaignWriter, claims: Claims) -> int:
    done = writer.done()
    return sum(1 for u in np.flatnonzero(~done) if claims.holder(int(u)) is not None)


def estimate(spec: CampaignSpec) -> dict[str, float]:
    """Grid size, memory and a CPU time estimate of ``spec`` (for --dry-run).

    Time assumes ``CPU_PAIR_RATE`` directed pair-force evaluations per second per process: the
    time loop's ``time_loop_pair_evaluations`` (4 M(M-1) per step, M = N + N_B) and the relaxation's
    ``relaxation_pair_evaluations`` (n(n-1) per iteration per swarm, at most relax_iterations).
    """
    coords = spec.coords()
    n_a = coords["N"].astype(float)
    n_b = coords.get("N_B", coords["N"]).astype(float)
    # cells per (N, N_B) pair: the other axes multiply
    per_pair = spec.n_cells / (len(n_a) * len(n_b) if "N_B" in coords else len(n_a))
    na, nb = np.meshgrid(n_a, n_b, indexing="ij") if "N_B" in coords else (n_a, n_a)
    M = na + nb
    n_steps = round(spec.T / spec.dt)
    K = round(spec.T / spec.save_interval) + 1
    F = len(FEATURE_NAMES)
    loop = per_pair * float(np.sum(time_loop_pair_evaluations(M, n_steps)))
    relax = per_pair * float(
        np.sum(
            relaxation_pair_evaluations(na, spec.relax_iterations)
            + relaxation_pair_evaluations(nb, spec.relax_iterations)
        )
    )
    pair_evals = loop + relax
    cell_bytes = 4 * F * (K + 1) + 1 + 2 * 4 + 8
    if spec.snapshot_interval is not None:
        cell_bytes += 2 * (round(spec.T / spec.snapshot_interval) + 1) * int(M.max()) * 2 * 4
    batch = min(spec.systems_per_batch, spec.n_cells)
    history = history_bytes_per_system(max(spec.axes.get("tau", (0.0,))), spec.dt, int(M.max()))  # delay
    grid = make_grid(spec)
    return {
        "cells": spec.n_cells,
        "units": grid.n_units,
        "batches": len(pack_units(spec, grid, list(range(grid.n_units)))),
        "store_bytes": spec.n_cells * cell_bytes,
        "batch_bytes": batch * (cell_bytes + 4 * 4 * int(M.max()) * 2 * 6 + history),
        "pair_evals": pair_evals,
        "loop_pair_evals": loop,
        "cpu_seconds": pair_evals / CPU_PAIR_RATE,
    }


def format_estimate(spec: CampaignSpec, workers: int = 1) -> str:
    """Human-readable ``estimate`` (the --dry-run output)."""
    e = estimate(spec)
    busy = max(1, min(workers, e["batches"]))  # a batch is one task: more workers than batches idle
    shape = " x ".join(f"{a}={n}" for a, n in zip(spec.grid_axes, spec.shape, strict=True))
    return "\n".join(
        [
            f"campaign {spec.name or '(unnamed)'}  hash {spec.campaign_hash[:12]}",
            f"grid: {shape} = {e['cells']} cells in {e['units']} units, {e['batches']} engine batch(es)",
            f"time steps per system: {round(spec.T / spec.dt)} (dt={spec.dt:g}, T={spec.T:g}); "
            f"saves: {round(spec.T / spec.save_interval) + 1}",
            f"store size: {_bytes(e['store_bytes'])} uncompressed; engine batch of {spec.systems_per_batch}: "
            f"about {_bytes(e['batch_bytes'])}",
            f"work: {e['pair_evals']:.3g} directed pair-force evaluations ({e['loop_pair_evals']:.3g} in the "
            f"time loop, the measure of `status`); at an assumed {CPU_PAIR_RATE:.2g}/s per CPU process: at most "
            f"about {format_duration(e['cpu_seconds'] / busy)} on {max(1, workers)} CPU process(es)"
            + (f", of which only {busy} can have a batch to run" if busy < workers else "")
            + " (early exit shortens it; GPU: measure with a short run)",
        ]
    )


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} TiB"
