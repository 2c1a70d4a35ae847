"""The store write of one λ_min search round: its per-collision series in chunks against one chunk.

    python bench/round_write.py --out bench/results/round-write-cpu.json

A search writes each round (``store.write_search_round``) while the next one integrates, but the
last round's write is on the clock: 0.16 s of the Fig.-4 search's 5.18 s on an H200
(bench/README.md, "Newton's third law in warp tiles"). A Fig.-4 round is 512 collisions of 401
records of the feature record, ~14 MB of float32 series. zarr compresses and writes the chunks of
an array concurrently, so ``write_search_round`` chunks the series by ``store.ROUND_RUN_CHUNK``
collisions. This script writes the same round both ways into a store on disk, interleaved, and
keeps the fastest of ``--repeats`` each. The series is a random walk in time, so its compression
work is like the real records'. The store's chunking is patched, nothing else.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sweepengine import store
from sweepengine.bench import write_results
from sweepengine.features import FEATURE_NAMES


def round_data(S: int, K: int, rng: np.random.Generator) -> dict:
    """A search round's arrays as ``search.run_round`` gives them (the large ones and a few others)."""
    F = len(FEATURE_NAMES)
    return {
        "cell": (("run",), np.repeat(np.arange(S // 8), 8)),
        "lam": (("run",), rng.random(S)),
        "outcome": (("run",), rng.integers(0, 4, S).astype(np.int8)),
        "flock_radius": (("run", "swarm"), rng.random((S, 2)).astype(np.float32)),
        "series": (("run", "time", "feature"), np.cumsum(rng.normal(size=(S, K, F)), axis=1).astype(np.float32)),
        "time": (("time",), np.arange(K, dtype=np.float64)),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--systems", type=int, default=512, help="collisions in the round")
    p.add_argument("--records", type=int, default=401, help="feature records a collision")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    data = round_data(a.systems, a.records, np.random.default_rng(0))
    chunked = store.ROUND_RUN_CHUNK
    best = {"one_chunk": np.inf, f"chunks_of_{chunked}": np.inf}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "search.zarr"
        store.create_search_store(path, {"kind": "search"})
        index = 0
        for _ in range(a.repeats):
            for name, size in (("one_chunk", a.systems), (f"chunks_of_{chunked}", chunked)):
                store.ROUND_RUN_CHUNK = size
                t0 = time.perf_counter()
                store.write_search_round(path, index, data, {"round": index})
                best[name] = min(best[name], time.perf_counter() - t0)
                shutil.rmtree(path / "rounds" / f"{index:04d}")
                index += 1
        store.ROUND_RUN_CHUNK = chunked
    mb = data["series"][1].nbytes / 1e6
    rows = [{"layout": k, "systems": a.systems, "records": a.records, "series_MB": mb, "seconds": v}
            for k, v in best.items()]  # fmt: skip
    for r in rows:
        print(f"{r['layout']:>14s}: {r['seconds']:.3f} s for {mb:.1f} MB of series")
    write_results(a.out, "round_write", rows, "cpu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
