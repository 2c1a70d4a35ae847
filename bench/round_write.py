"""The store write of one λ_min search round: its series' codec and chunking, on real records.

    python bench/round_write.py --out bench/results/round-write-cpu.json

A search writes each round (``store.write_search_round``) while the next one integrates, but the
last round's write is on the clock: 0.17 s of the Fig.-4 search's 5.13 s on an H200
(bench/README.md, "Newton's third law in warp tiles"). A Fig.-4 round is 512 collisions of 401
feature records, ~14 MB of float32 series. This script writes the same round in four layouts
into a store on disk, interleaved, and keeps the fastest of ``--repeats`` each:

- ``zstd_one_chunk``: zarr's default codec (Zstandard, level 3) and the round as one chunk;
- ``zstd_chunks_of_128``: the same codec in chunks of ``store.ROUND_RUN_CHUNK`` collisions, which
  zarr compresses and writes concurrently (the store of 2026-12-24 13:16);
- ``blosc_lz4_chunks_of_128``: the store now, ``store.RECORD_CODECS`` (Blosc LZ4 after a byte shuffle);
- ``blosc_lz4_chunks_of_128_xarray``: the same arrays written by ``xarray.Dataset.to_zarr``, the
  store's writer until 2026-12-24 17:00; the store now has zarr encode the round in memory and
  writes its files (``store._round_files``: the same group, file for file).

The first three are written by ``store.write_search_round`` as it is now (they compared codecs
when it still went through ``to_zarr``: bench/README.md).

The records are real: 64 collisions of two N = 10 swarms near their capture threshold (T = 400,
the Fig.-4 cell's save points; scatter, flock and mill among them), simulated on the CPU here
(~30 s), then repeated to the round's size, each copy shifted in time by a few records and
scaled by 1 + c/1000 (c = 0, 1, ...), so that no chunk holds two copies of one series' bytes
(unscaled copies compress 4x better than the records). (A random walk, the stand-in of the first version of
this script, compresses unlike the records: zarr's default took half as long on it.) The store's
codec and chunking are patched, nothing else.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from zarr.codecs import ZstdCodec

from sweepengine import store
from sweepengine.bench import write_results

REPO = Path(__file__).resolve().parent.parent


def real_round(S: int) -> dict:
    """A search round's arrays as ``search.run_round`` gives them, of S collisions built from 64
    simulated ones (module docstring)."""
    sys.path.insert(0, str(REPO / "bench"))
    from early_exit import fig4_text, search_text

    from sweepengine.analysis.classify import classify
    from sweepengine.search import interior, load_search, run_round

    with tempfile.TemporaryDirectory() as tmp:
        dense = fig4_text(False, "cpu", True, True).replace("N = [100]", "N = [10]")
        path = Path(tmp) / "search.toml"
        path.write_text(search_text(dense, rel_tol=0.01, replicas=4))
        spec = load_search(path)
    plan = [(c, x) for c in range(0, 64, 4) for x in interior(0.5, 1.5, 1)]  # lam_min ~ 0.75 at N = 10
    out = run_round(spec, plan, 0, classify)["data"]
    copies = -(-S // out["cell"][1].size)

    def repeat(v: np.ndarray) -> np.ndarray:
        if v.ndim == 3:  # the series [run, time, feature]: copy c shifted by 7 c records, scaled by 1 + c/1000
            return np.concatenate([np.roll(v, 7 * c, axis=1) * np.float32(1 + c / 1000) for c in range(copies)])[:S]
        return np.concatenate([v] * copies)[:S]

    return {k: (dims, v if dims == ("time",) else repeat(v)) for k, (dims, v) in out.items()}


def to_zarr(target: Path, data: dict, attrs: dict) -> None:
    """A round as the store wrote it until 2026-12-24: ``Dataset.to_zarr`` with the store's chunks and codec."""
    import xarray as xr

    ds = xr.Dataset({k: (dims, v) for k, (dims, v) in data.items()}, attrs=attrs)
    encoding = {k: {"chunks": (min(store.ROUND_RUN_CHUNK, v.shape[0]), *v.shape[1:])}
                for k, v in ds.data_vars.items() if v.ndim >= 2}  # fmt: skip
    encoding["series"]["compressors"] = store.RECORD_CODECS
    ds.to_zarr(target, zarr_format=3, consolidated=False, encoding=encoding)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--systems", type=int, default=512, help="collisions in the round")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    data = real_round(a.systems)
    simulated = time.perf_counter() - t0
    chunked, codecs = store.ROUND_RUN_CHUNK, store.RECORD_CODECS
    zstd = (ZstdCodec(level=0),)  # zarr's default for float32 (level 0: Zstandard's default, 3)
    layouts = {
        "zstd_one_chunk": (a.systems, zstd),
        f"zstd_chunks_of_{chunked}": (chunked, zstd),
        f"blosc_lz4_chunks_of_{chunked}": (chunked, codecs),
    }
    layouts["blosc_lz4_chunks_of_128_xarray"] = (chunked, codecs)
    best = dict.fromkeys(layouts, np.inf)
    size = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "search.zarr"
            store.create_search_store(path, {"kind": "search"})
            index = 0
            for _ in range(a.repeats):
                for name, (chunk, codec) in layouts.items():
                    store.ROUND_RUN_CHUNK, store.RECORD_CODECS = chunk, codec
                    t = time.perf_counter()
                    if name.endswith("_xarray"):
                        to_zarr(path / "rounds" / f"{index:04d}", data, {"round": index})
                    else:
                        store.write_search_round(path, index, data, {"round": index})
                    best[name] = min(best[name], time.perf_counter() - t)
                    series = path / "rounds" / f"{index:04d}" / "series"
                    size[name] = sum(f.stat().st_size for f in series.rglob("*") if f.is_file())
                    shutil.rmtree(path / "rounds" / f"{index:04d}")
                    index += 1
    finally:
        store.ROUND_RUN_CHUNK, store.RECORD_CODECS = chunked, codecs
    S, K, F = data["series"][1].shape
    mb = data["series"][1].nbytes / 1e6
    rows = [{"layout": k, "systems": S, "records": K, "features": F, "series_MB": mb, "seconds": v,
             "series_stored_MB": size[k] / 1e6} for k, v in best.items()]  # fmt: skip
    for r in rows:
        print(
            f"{r['layout']:>24s}: {r['seconds']:.3f} s for {mb:.1f} MB of series, {r['series_stored_MB']:.2f} MB stored"
        )
    rows.append({"records_simulated_seconds": simulated})
    write_results(a.out, "round_write", rows, "cpu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
