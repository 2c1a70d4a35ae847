"""``sweepengine status`` of a grid campaign store: cells and work done, throughput and ETA.

Reads only: the store's unit arrays (``CampaignWriter`` in mode "r") and the claims folder
(``claims.scan_claims``). Work is counted in directed pair-force evaluations of each cell's time
loop (``progress.cell_costs``), the same unit as the progress bar's. A search store's status is
``search_text.format_status``.
"""

from __future__ import annotations

import datetime
import time
from pathlib import Path

import numpy as np

from sweepengine.claims import describe_claims, scan_claims
from sweepengine.progress import cell_costs, format_duration, unit_costs
from sweepengine.store import CampaignWriter


def status(path: str | Path) -> dict[str, float]:
    """Progress of the store at ``path``: cells and pair evaluations done/total, active seconds,
    throughput, ETA.

    Active seconds are the union of the units' [started, finished] intervals (parallel units count
    once, idle time between runs not at all); throughput and ETA are in directed pair-force
    evaluations of each cell's time loop (``progress.cell_costs``), so units of larger swarms weigh
    more; both are NaN until a unit has finished.
    """
    writer = CampaignWriter(path, mode="r")
    return _status(writer, writer.done())


def _status(writer: CampaignWriter, done: np.ndarray) -> dict[str, float]:
    cells = np.asarray(writer.array("unit_cells")[:])
    started = np.asarray(writer.array("unit_started")[:])[done]
    finished = np.asarray(writer.array("unit_finished")[:])[done]
    active = _union_length(started, finished)
    n_done = int(cells[done].sum())
    total = int(cells.sum())
    fixed = writer.attrs["fixed"]
    coords = {a: np.asarray(writer.array(a)[:]) for a in writer.grid_axes}
    chunks = [int(writer.attrs["unit_chunks"][a]) for a in writer.grid_axes]
    costs = unit_costs(cell_costs(coords, writer.grid_axes, round(fixed["T"] / fixed["dt"])), chunks)
    cost_done, cost_total = float(costs[done].sum()), float(costs.sum())
    rate = cost_done / active if active > 0 and cost_done > 0 else float("nan")
    diverged = int(np.asarray(writer.array("diverged")[:]).sum())
    return {
        "cells_done": n_done,
        "cells_total": total,
        "units_done": int(done.sum()),
        "units_total": int(done.size),
        "pairs_done": cost_done,
        "pairs_total": cost_total,
        "active_seconds": active,
        "cells_per_second": n_done / active if active > 0 else float("nan"),
        "pairs_per_second": rate,
        "eta_seconds": (cost_total - cost_done) / rate if rate > 0 else float("nan"),
        "diverged": diverged,
        "last_write": float(finished.max()) if finished.size else float("nan"),
    }


def format_status(path: str | Path) -> str:
    """Human-readable ``status`` (the ``sweepengine status`` output), from one read of the store."""
    writer = CampaignWriter(path, mode="r")
    done = writer.done()
    s, attrs = _status(writer, done), writer.attrs
    pct = 100.0 * s["pairs_done"] / max(1.0, s["pairs_total"])
    written = np.flatnonzero(done).tolist()
    scanned = scan_claims(path, skip=written)
    eta = _eta(s, running=bool(scanned[0]), now=time.time())
    if np.isfinite(s["pairs_per_second"]):
        speed = (
            f"throughput: {s['pairs_per_second']:.3g} pair-force evaluations/s ({s['cells_per_second']:.3g} cells/s)"
        )
    else:
        speed = "throughput: no unit finished yet"
    last = "never"
    if np.isfinite(s["last_write"]):
        last = datetime.datetime.fromtimestamp(s["last_write"], datetime.UTC).isoformat(timespec="seconds")
    return "\n".join(
        [
            f"store {path}: campaign {attrs.get('campaign_name') or '(unnamed)'} hash {attrs['campaign_hash'][:12]}",
            f"device {attrs['device']} ({attrs['device_name']}), created {attrs['created']}, "
            f"code {attrs['code_version']} (source {attrs.get('source_digest', 'unknown')})",
            f"cells done: {s['cells_done']} / {s['cells_total']}, units {s['units_done']} / {s['units_total']}, "
            f"work {pct:.1f} % of {s['pairs_total']:.3g} directed pair-force evaluations, diverged {s['diverged']}",
            f"elapsed (active): {format_duration(s['active_seconds'])}, {speed}, ETA: {eta}, last write {last}",
        ]
        # units being computed now, and stale claims of stopped drivers (not those on written units)
        + describe_claims(path, done=written, scanned=scanned)
    )


def _eta(s: dict, running: bool, now: float) -> str:
    """The ETA of ``status``: while a driver holds units, the work left at the measured rate less
    the time since the last write (so that it counts down between writes); with none running, the
    computing time the rest needs."""
    if s["cells_done"] == s["cells_total"]:
        return "done"
    if not np.isfinite(s["eta_seconds"]):
        return "unknown (no unit finished yet)"
    if not running:
        return f"{format_duration(s['eta_seconds'])} of computing left (no driver running now)"
    left = s["eta_seconds"] - (now - s["last_write"])
    if left > 0:
        return f"about {format_duration(left)}"
    return f"any moment (the measured rate expected the rest {format_duration(-left)} ago)"


def _union_length(start: np.ndarray, end: np.ndarray) -> float:
    """Total length of the union of intervals [start, end]."""
    if start.size == 0:
        return 0.0
    order = np.argsort(start)
    s, e = start[order], end[order]
    reach = np.maximum.accumulate(e)
    # a new segment starts where an interval begins after everything before it ended
    new = np.concatenate([[True], s[1:] > reach[:-1]])
    seg_start = s[new]
    seg_end = np.maximum.reduceat(e, np.flatnonzero(new))
    return float(np.sum(seg_end - seg_start))
