"""The mill fraction over replicas per (theta, lam) of a grid campaign store, as `analyze`'s
lam_min rule counts it (``sweepengine.outcomes.lam_min_counts``: only MILL succeeds, unrelaxed
replicas are left out), with the outcome counts beside it: for checking a lam_min bracket, or a
capture window that a coarser grid or a bisection would step over.

    python bench/mill_fraction_table.py STORE.zarr
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from sweepengine.analysis.pipeline import classify_dataset
from sweepengine.outcomes import Outcome, lam_min_counts
from sweepengine.store import StoreError, open_campaign


def table(store: str) -> list[str]:
    """Markdown rows (header first): one per (other axes..., theta, lam), over the seeds."""
    ds = open_campaign(store)
    outcome = classify_dataset(ds)["outcome"].transpose(..., "theta", "lam", "seed").values
    mills, counted = lam_min_counts(outcome)
    rows = ["| theta | lam | mill fraction | mills / counted | " + " | ".join(o.name.lower() for o in Outcome) + " |"]
    rows.append("|" + "---|" * (4 + len(Outcome)))
    flat_o = outcome.reshape(-1, ds.sizes["theta"], ds.sizes["lam"], ds.sizes["seed"])
    flat_m, flat_c = (a.reshape(flat_o.shape) for a in (mills, counted))
    for block in range(flat_o.shape[0]):
        for i, th in enumerate(ds["theta"].values):
            for j, lam in enumerate(ds["lam"].values):
                m, c, o = flat_m[block, i, j], flat_c[block, i, j], flat_o[block, i, j]
                frac = f"{(m & c).sum() / c.sum():.2f}" if c.any() else "–"
                counts = " | ".join(str(int(np.sum(o == int(k)))) for k in Outcome)
                rows.append(f"| {th:.4g} | {lam:.4g} | {frac} | {int((m & c).sum())} / {int(c.sum())} | {counts} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("store")
    a = p.parse_args(argv)
    try:
        rows = table(a.store)
    except (StoreError, KeyError) as exc:
        print(f"mill_fraction_table: error: {exc}", file=sys.stderr)
        return 2
    print(f"mill fraction per (theta, lam), {a.store}")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
