"""The escape-from-mill table of docs/delay-noise.md from a campaign store with a noise axis.

Prints, per (D_xi, lam), what the ``escape`` figure draws (``analysis.delay_noise.escape_statistics``
with its defaults: replicas in a mill a quarter of the way into the run, followed to its end): the
replicas milling at the start, those that escaped (reached a flock or flew apart), the fraction
with its Wilson 95 % interval and the mean escape time (constant rate, censored at the end of the
run) with its exact 95 % interval, as a Markdown table.

    python bench/escape_table.py STORE.zarr
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from sweepengine.analysis.delay_noise import escape_statistics
from sweepengine.store import StoreError, open_campaign


def _time(value: float) -> str:
    return "∞" if not np.isfinite(value) else f"{value:.3g}"


def table(store: str) -> list[str]:
    """Markdown rows of the escape statistics of ``store`` (header first)."""
    stats = escape_statistics(open_campaign(store), "noise")
    rows = [
        f"escape from the mill, {store}: milling at t = {stats.attrs['start']:g}, "
        f"followed to t = {stats.attrs['run_time']:g}",
        "| D_ξ | λ | milling at start | escaped | fraction (Wilson 95 %) | mean escape time (95 %) |",
        "|---|---|---|---|---|---|",
    ]
    for noise in stats["noise"].values:
        for lam in stats["lam"].values:
            s = stats.sel(noise=noise, lam=lam)
            n, k = int(s["milling"]), int(s["escaped"])
            if n == 0:
                rows.append(f"| {noise:g} | {lam:g} | 0 | – | – | – |")
                continue
            v = {key: float(s[key]) for key in stats.data_vars}
            frac = f"{v['escape_fraction']:.2f} ({v['escape_fraction_lo']:.2f}–{v['escape_fraction_hi']:.2f})"
            mean_lo, mean_hi = _time(v["mean_escape_time_lo"]), _time(v["mean_escape_time_hi"])
            mean = f"{_time(v['mean_escape_time'])} ({mean_lo}–{mean_hi})"
            rows.append(f"| {noise:g} | {lam:g} | {n} | {k} | {frac} | {mean} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store")
    args = p.parse_args(argv)
    try:
        print("\n".join(table(args.store)))
    except (StoreError, ValueError, FileNotFoundError) as err:
        print(f"escape_table: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
