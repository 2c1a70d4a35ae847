"""Time a Fig.-4-sized campaign end to end, store writes included (the campaign-level benchmark of bench/README.md).

    python bench/fig4_timing.py --device cuda:0 --out bench/results/fig4-h100.json      # one GPU
    python bench/fig4_timing.py --gpus 1 --out ...;  python bench/fig4_timing.py --gpus 2 --out ...
    python bench/fig4_timing.py --smoke --device cpu --out /tmp/fig4-smoke.json          # CPU check

Runs ``campaigns/fig4_timing.toml`` (64 theta x 64 lam x 4 seeds, N = 100 per swarm, T = 400,
dt = 0.02, RK4: 16384 collisions, 5.3e13 directed pair-force evaluations) through
``sweepengine.runner.run_campaign`` into a fresh Zarr store. The device is kept busy while results
are written: in-process, a ``Pipelined`` scheduler computes batch k+1 on a worker thread while the
driver writes batch k; with ``--gpus G`` a Dask cluster of G worker processes, one GPU each
(``CUDA_VISIBLE_DEVICES``), computes while the driver writes. Kernel compilation is done before
the clock starts (a one-system warm-up per worker) and reported separately. The JSON holds the
wall time, the device-busy fraction (union of batch compute intervals / wall), the driver's
write time, and the environment. ``--smoke`` shrinks the grid (N = 5, 2 x 2 x 1 cells, T = 2) to
check the script on a CPU.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from sweepengine.campaign import parse_campaign
from sweepengine.runner import run_campaign
from sweepengine.scheduling import DaskScheduler, InProcess, Pipelined

REPO = Path(__file__).resolve().parent.parent  # campaigns/ (the package itself comes installed)


class TimedDask:
    """A ``DaskScheduler`` that records batch compute intervals and the driver's write time."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.description = inner.description
        self.intervals: list[tuple[float, float]] = []
        self.write_seconds = 0.0

    def map_unordered(self, fn, tasks):
        for task, result in self.inner.map_unordered(fn, tasks):
            self.intervals.append((result["started"], result["finished"]))
            t0 = time.time()
            yield task, result
            self.write_seconds += time.time() - t0

    def __getattr__(self, name):  # everything else (call, close, client, ...) is the inner scheduler's
        return getattr(self.inner, name)


def warm_up(device: str, N: int) -> float:
    """Compile the relax and integrate kernels for N-agent swarms (one tiny collision)."""
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    t0 = time.time()
    kw = dict(alpha_a=1.0, alpha_b=1.0, lam_a=0.1, lam_b=0.1, beta=5.0, C=10 / 9, l=0.75, theta=0.1, D=25.0)
    simulate(CollisionBatch(n_a=N, n_b=N, seed=0, T=0.04, dt=0.02, save_interval=0.02, device=device, **kw))
    return time.time() - t0


def union_seconds(intervals: list[tuple[float, float]]) -> float:
    total, end = 0.0, -float("inf")
    for a, b in sorted(intervals):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


def campaign_text(smoke: bool, device: str, fast_math: bool = False) -> str:
    text = (REPO / "campaigns" / "fig4_timing.toml").read_text()
    text = re.sub(r'device = "[^"]*"', f'device = "{device}"', text)
    if fast_math:
        text = text.replace("[run]\n", "[run]\nfast_math = true\n")
    if smoke:
        text = re.sub(r"num = 64", "num = 2", text)
        text = re.sub(r"seeds = 4", "seeds = 1", text)
        text = re.sub(r"N = \[100\]", "N = [5]", text)
        text = re.sub(r"T = 400.0", "T = 2.0", text)
        text = re.sub(r"systems_per_batch = \d+", "systems_per_batch = 2", text)
        text = re.sub(r"cells_per_unit = 256", "cells_per_unit = 1", text)
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--gpus", type=int, help="run on a Dask cluster of this many GPU workers")
    p.add_argument("--sequential", action="store_true", help="no overlap (InProcess), for comparison")
    p.add_argument("--smoke", action="store_true", help="tiny grid (CPU check of the script)")
    p.add_argument("--fast-math", action="store_true", help="run the campaign with [run] fast_math = true")
    p.add_argument("--store", type=Path, help="store path (default: a temporary directory, removed after)")
    p.add_argument("--out", type=Path, required=True, help="JSON to write")
    a = p.parse_args(argv)
    if a.gpus is not None and a.gpus < 1:
        p.error(f"--gpus must be >= 1, got {a.gpus}")
    spec = parse_campaign(campaign_text(a.smoke, a.device, a.fast_math), "fig4_timing.toml")
    N = int(spec.axes["N"][0])
    tmp = None
    if a.store is None:
        tmp = tempfile.mkdtemp(prefix="fig4-")
        store = Path(tmp) / "fig4.zarr"
    else:
        store = a.store
        if store.exists():
            p.error(f"--store {store} exists; give a fresh path (timing includes creating it)")
    from sweepengine.engine import device_name, resolve_device

    if a.gpus:
        sched = TimedDask(DaskScheduler.local_gpus(a.gpus))
        warm = sched.inner.client.run(warm_up, "cuda:0" if a.device.startswith("cuda") else a.device, N)
        warm_s = max(warm.values())
        device = a.device
    else:
        device = resolve_device(a.device)
        warm_s = warm_up(device, N)
        sched = InProcess() if a.sequential else Pipelined()
        if a.sequential:
            sched.intervals, sched.write_seconds = [], None
    try:
        t0 = time.time()
        report = run_campaign(spec, store, scheduler=sched, progress=False)
        wall = time.time() - t0
    finally:
        sched.close()
    busy = union_seconds(sched.intervals) if sched.intervals else None
    steps = round(spec.T / spec.dt)
    M = 2 * N
    out = {
        "campaign": "campaigns/fig4_timing.toml" + (" (--smoke)" if a.smoke else ""),
        "cells": report.cells_written,
        "complete": report.cells_done == report.cells_total,
        "device": device,
        "device_name": device_name(resolve_device(a.device)) if not a.gpus else f"{a.gpus} x GPU",
        "scheduler": sched.description,
        "fast_math": bool(a.fast_math),
        "wall_s": wall,
        "compile_warmup_s": warm_s,
        "device_busy_s": busy,
        "device_busy_fraction": busy / wall if busy else None,
        "driver_write_s": sched.write_seconds,
        "pairs_per_s": 4.0 * report.cells_written * steps * M * (M - 1) / wall,
        "store_bytes": sum(f.stat().st_size for f in store.rglob("*") if f.is_file()),
        "timestamp_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
