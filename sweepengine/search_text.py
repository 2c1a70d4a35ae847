"""What the command line prints about a search campaign (sweepengine.search): its result, a
store's progress (``sweepengine status``) and a cost estimate (``sweepengine run --dry-run``).

Core layer, read-only: nothing here writes to a store.
"""

from __future__ import annotations

import datetime
import math
from pathlib import Path

import numpy as np

from sweepengine.progress import format_duration
from sweepengine.search import STATE_VARIABLES, STATUS, SearchReport, SearchSpec, parse_search, search_result

#: the bracket ratio hi/lo of round 0 when the constant-density theory seeds it: [lam_th, 2 lam_th]
SEEDED_BRACKET = 2.0


def format_report(spec: SearchSpec, report: SearchReport) -> str:
    """One line per cell: its parameters, lam_min [lo, hi] and status, then the totals."""
    lines = []
    for idx in np.ndindex(*spec.cell_shape):
        where = " ".join(f"{a}={spec.base.axes[a][i]:g}" for a, i in zip(spec.cell_axes, idx, strict=True))
        lo, hi, status = report.lam_lo[idx], report.lam_hi[idx], report.status[idx]
        value = (
            f"lam_min = {report.lam_min[idx]:.4g} in [{lo:.4g}, {hi:.4g}], "
            f"{100 * report.ci_level:.1f} % CI [{report.ci_lo[idx]:.4g}, {report.ci_hi[idx]:.4g}]"
            if np.isfinite(report.lam_min[idx])
            else "not determined: no replica's flocks relaxed"
            if status == "unrelaxed"
            else f"no crossing in [{spec.low:g}, {spec.high:g}]"
        )
        bound = report.bound_at_lo is not None and bool(report.bound_at_lo[idx])
        note = f"; half or more bound (not settled) at {lo:.4g}: capture may set in lower" if bound else ""
        lines.append(f"{where}: {value} ({status}, {report.collisions_per_cell[idx]} collisions{note})")
    lines.append(f"{report.collisions} collisions in {report.rounds} rounds")
    return "\n".join(lines)


def format_status(path: str | Path) -> str:
    """``sweepengine status`` of a search store: rounds and collisions stored, cells by status,
    active time (the rounds' own [started, finished]), and whether it is finished."""
    from sweepengine.campaign import CampaignError
    from sweepengine.store import StoreError, read_attrs, read_search_rounds

    attrs = read_attrs(path)
    if "campaign" not in attrs or "campaign_hash" not in attrs:
        raise StoreError(f"{path}: a search store without its campaign attributes (not made by sweepengine?)")
    try:
        spec = parse_search(attrs["campaign"], source=f"{path} (stored campaign)")
    except CampaignError as exc:
        raise StoreError(str(exc)) from None
    rounds = read_search_rounds(path, STATE_VARIABLES)
    report = search_result(spec, rounds)
    counts = {s: int(np.sum(report.status == s)) for s in STATUS}
    cells = ", ".join(f"{s} {n}" for s, n in counts.items() if n)
    active = sum(float(ds.attrs.get("finished", 0.0)) - float(ds.attrs.get("started", 0.0)) for ds in rounds)
    last = "never"
    if rounds:
        stamp = float(rounds[-1].attrs.get("finished", math.nan))
        if math.isfinite(stamp):
            last = datetime.datetime.fromtimestamp(stamp, datetime.UTC).isoformat(timespec="seconds")
    state = "finished" if counts["open"] == 0 and rounds else "not finished (run the same command again to go on)"
    device = f"{attrs.get('device')}" + (f" ({attrs['device_name']})" if "device_name" in attrs else "")
    return "\n".join(
        [
            f"store {path}: search campaign {attrs.get('campaign_name') or '(unnamed)'} "
            f"hash {attrs['campaign_hash'][:12]}",
            f"device {device}, code {attrs.get('code_version')} (source {attrs.get('source_digest', 'unknown')})",
            f"rounds: {len(rounds)} of at most {spec.max_rounds}, {report.collisions} collisions stored; "
            f"cells ({spec.n_cells}): {cells}",
            f"elapsed (active): {format_duration(active)}, last round written {last}; {state}",
        ]
    )


def rounds_needed(spec: SearchSpec, k: int) -> int:
    """Rounds for a bracket of round 0's ratio (``SEEDED_BRACKET`` with the theory seed, else
    high/low) to close at rel_tol by k-section: every round, round 0 included (its k interior
    points; its bracket's ends are not run), divides the log-width by k + 1, and a cell closes once the log-width is
    about rel_tol (tests/test_search.py replays it). At least 1, at most max_rounds."""
    ratio = SEEDED_BRACKET if spec.theory_seed else spec.high / spec.low
    width = math.log(min(ratio, spec.high / spec.low))
    rounds = math.ceil(math.log(width / math.log1p(spec.rel_tol)) / math.log(k + 1))
    return min(spec.max_rounds, max(1, rounds))


def format_estimate(spec: SearchSpec, workers: int = 1) -> str:
    """``sweepengine run SEARCH.toml --dry-run``: cells, the expected rounds and collisions, and
    their work and CPU time at ``runner.CPU_PAIR_RATE`` (upper bounds: no early exit, and a seed
    that brackets the crossing; a seed on the wrong side costs a round more)."""
    from sweepengine.runner import CPU_PAIR_RATE, estimate

    base = estimate(spec.base)  # the base grid: every cell once per replica, at lam = low
    per_collision = base["pair_evals"] / max(1, spec.base.n_cells)
    device = spec.base.device
    k = spec.points_per_round or 1  # the CPU's bisection (search.choose_points); CUDA picks k at run time
    rounds = rounds_needed(spec, k)
    per_cell = spec.replicas * k * rounds  # k per round (an end, where one is needed, adds one)
    collisions = per_cell * spec.n_cells
    seconds = collisions * per_collision / CPU_PAIR_RATE / max(1, workers)
    shape = " x ".join(f"{a}={n}" for a, n in zip(spec.cell_axes, spec.cell_shape, strict=True))
    seeded = f"theory-seeded brackets [lam_th, {SEEDED_BRACKET:g} lam_th]" if spec.theory_seed else "the whole range"
    k_text = (
        f"k = {k} lam per open cell and round"
        if spec.points_per_round or not device.startswith("cuda")
        else f"k chosen from {device} at run time (1 to 15); estimated here with k = {k}"
    )
    return "\n".join(
        [
            f"search campaign {spec.base.name or '(unnamed)'}  hash {spec.campaign_hash[:12]}",
            f"cells: {spec.n_cells} ({shape}), {spec.replicas} replicas per lam, "
            f"lam in [{spec.low:g}, {spec.high:g}] to rel_tol {spec.rel_tol:g}",
            f"{k_text}; from {seeded}: about {rounds} rounds (at most {spec.max_rounds}), "
            f"about {collisions} collisions ({per_cell} per cell)",
            f"work: about {collisions * per_collision:.3g} directed pair-force evaluations; at an assumed "
            f"{CPU_PAIR_RATE:.2g}/s per CPU process: at most about {format_duration(seconds)} (early exit shortens it; "
            "GPU: measure with a short run)",
        ]
    )
