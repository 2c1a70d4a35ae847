"""The host's share of the Fig.-4 λ_min search: everything but the kernel, on a CPU.

    python bench/search_host.py --out bench/results/search-host-cpu.json

On an H200 the search (64 θ, rel_tol 1 %, 4 replicas: 4 rounds of 512 collisions) spends
4 × 1.11 s integrating (the tiles pair loop), and the host adds 0.5–0.85 s around it, depending
on the machine (bench/README.md, "Blosc store, rebalancing, the packed loop measured"): the
theory's seed before round 0, each round's flocks, plan and classification, and the last
round's store write (the others overlap the next round's integration). This script measures
that share where no GPU is needed: ``search.run_search`` as ``bench/early_exit.py`` runs it
(theory seed, the store on disk, the real classifier, the search's own planner), with the
kernel's launch (``kernels.collide.integrate``) replaced by a stand-in that waits
``--integrate-seconds`` (the GPU's round, during which the host waits as it does on a GPU) and
returns real feature records: 64 simulated collisions of two N = 10 swarms, repeated to the
round's size as ``bench/round_write.py`` builds them, so that the store compresses what it
would. Outcomes are the classifier's on those records, replaced by a coupling threshold
(``--lam-min``: mill above, scatter below) so that the search narrows as on the GPU; the
classifier's time is kept.

The first search relaxes every replica's flocks on the CPU (~1 min, at N = 100), which the GPU
does in 0.03 s a round; the timed searches after it find them in the engine's flock memo as a
search's later rounds do, so round 0's flock time here is the memo's, not the GPU's. Records:
each search's wall time, ``host`` = wall - rounds × integrate-seconds, and each round's log line.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sweepengine.bench import write_results

REPO = Path(__file__).resolve().parent.parent


def stand_in(records: np.ndarray, seconds: float, lam_seen: list):
    """A ``kernels.collide.integrate`` that waits ``seconds`` and returns ``records`` [S, K, F]."""

    def integrate(x0, v0, alpha, lam, n_a, n_b, *args, n_saves: int, **kwargs) -> dict:
        S, M = x0.shape[:2]
        lam_seen[:] = [lam[:, 0].copy()]
        time.sleep(seconds)
        if records.shape[1] != n_saves:
            raise ValueError(f"records have {records.shape[1]} save points, the batch {n_saves}")
        copies = -(-S // records.shape[0])
        return {"features": np.concatenate([records] * copies)[:S].copy(), "x": x0.copy(), "v": v0.copy(),
                "snap_x": np.zeros((0, 1, M, 2), np.float32), "snap_v": np.zeros((0, 1, M, 2), np.float32),
                "exit_index": np.full(S, -1), "exit_kind": np.zeros(S, np.int64)}  # fmt: skip

    return integrate


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--repeats", type=int, default=3, help="timed searches after the warm-up")
    p.add_argument("--integrate-seconds", type=float, default=1.11, help="a round's GPU time to stand in")
    p.add_argument("--lam-min", type=float, default=0.102, help="the stand-in's threshold (Fig.-4 cell, H200)")
    a = p.parse_args(argv)
    sys.path.insert(0, str(REPO / "bench"))
    from early_exit import fig4_text, search_text
    from round_write import real_round

    import sweepengine.engine as engine
    from sweepengine.analysis.classify import classify
    from sweepengine.analysis.theory import symmetric_threshold
    from sweepengine.outcomes import Outcome
    from sweepengine.search import load_search, run_search, theory_seeds

    records = real_round(512)["series"][1]
    # the records are shifted copies (round_write), some starting merged: the search's overlap
    # warning speaks of them, not of the search
    logging.getLogger("sweepengine").setLevel(logging.ERROR)
    lam_seen: list = []
    engine._kernels().integrate = stand_in(records, a.integrate_seconds, lam_seen)

    def outcomes(series, times, **kwargs):
        classify(series, times, **kwargs)  # timed as in a search; its answer is the stand-in's
        return np.where(lam_seen[0] > a.lam_min, int(Outcome.MILL), int(Outcome.SCATTER))

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "search.toml"
        dense = fig4_text(False, "cpu", True, True, "tiles")
        path.write_text(search_text(dense, rel_tol=0.01, replicas=4, points=2))  # k = 2, the H200's choice
        spec = load_search(path)
        for run in range(a.repeats + 1):
            store = Path(tmp) / "search.zarr"
            shutil.rmtree(store, ignore_errors=True)
            log: list = []
            t0 = time.perf_counter()
            seed = theory_seeds(spec, symmetric_threshold)
            report = run_search(spec, store, outcomes, seed_bracket=seed,
                                log=lambda s, t0=t0, log=log: log.append([time.perf_counter() - t0, s]))  # fmt: skip
            wall = time.perf_counter() - t0
            row = {"run": "warm-up (relaxes the flocks)" if run == 0 else f"timed {run}", "seconds": wall,
                   "rounds": report.rounds, "collisions": report.collisions,
                   "host_seconds": wall - report.rounds * a.integrate_seconds, "round_log": log}  # fmt: skip
            print(f"{row['run']}: {wall:.3f} s, host {row['host_seconds']:.3f} s, {report.rounds} rounds")
            rows.append(row)
    timed = [r["host_seconds"] for r in rows[1:]]
    rows.append({"integrate_seconds": a.integrate_seconds, "host_seconds_min": min(timed),
                 "host_seconds_median": float(np.median(timed))})  # fmt: skip
    write_results(a.out, "search_host", rows, "cpu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
