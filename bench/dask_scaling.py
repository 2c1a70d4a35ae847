"""CPU scaling of the Dask path: the same campaign on 1 and on 2 Dask worker processes.

    python bench/dask_scaling.py --out bench/results/dask-cpu-2workers.json [--workers 1 2]

Runs a CPU-sized campaign (N = 10 per swarm, 4 theta x 8 lam x 2 seeds = 64 collisions, T = 200,
dt = 0.02, 8 batches of 8) through ``sweepengine.runner.run_campaign`` into fresh Zarr stores, on a
Dask cluster of 1 and then of k single-threaded worker processes (each pinned to its own core
by the OS; Warp runs a CPU launch on one core). Cluster start-up and kernel loading happen
before the clock starts; the timed run includes creating the store and writing every unit. The
speed-up is wall(1 worker) / wall(k workers); the machine's load average is recorded with it,
since other processes on the same cores lower it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))  # fig4_timing beside this script; the package comes installed

from fig4_timing import TimedDask, union_seconds, warm_up  # noqa: E402

from sweepengine.campaign import parse_campaign  # noqa: E402
from sweepengine.runner import run_campaign  # noqa: E402
from sweepengine.scheduling import DaskScheduler  # noqa: E402

CAMPAIGN = """
name = "dask_cpu_scaling"
[grid]
theta = [0.1, 0.2, 0.3, 0.4]
lam = {start = 0.2, stop = 8.0, num = 8, log = true}
C = [1.1111111111111112]
l = [0.75]
alpha = [1.0]
N = [10]
seeds = 2
[fixed]
beta = 5.0
D = 25.0
T = 200.0
dt = 0.02
save_interval = 1.0
[run]
device = "cpu"
systems_per_batch = 8
cells_per_unit = 8
"""


def timed_run(n_workers: int, T: float) -> dict:
    spec = parse_campaign(CAMPAIGN.replace("T = 200.0", f"T = {T!r}"), "dask_scaling.toml")
    sched = TimedDask(DaskScheduler.local(n_workers))
    try:
        sched.inner.client.run(warm_up, "cpu", 10)
        with tempfile.TemporaryDirectory() as tmp:
            load0 = os.getloadavg()
            t0 = time.time()
            report = run_campaign(spec, Path(tmp) / "s.zarr", scheduler=sched, progress=False)
            wall = time.time() - t0
    finally:
        sched.close()
    return {
        "workers": n_workers,
        "cells": report.cells_written,
        "wall_s": wall,
        "busy_s": union_seconds(sched.intervals),
        "compute_s_sum": sum(b - a for a, b in sched.intervals),
        "driver_write_s": sched.write_seconds,
        "loadavg_before": load0,
        "loadavg_after": os.getloadavg(),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--T", type=float, default=200.0, help="collision duration (model time)")
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    runs = [timed_run(k, a.T) for k in a.workers]
    base = runs[0]["wall_s"]
    for r in runs:
        r["speedup_vs_first"] = base / r["wall_s"]
    out = {"cpu_count": os.cpu_count(), "runs": runs, "timestamp_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ")}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
