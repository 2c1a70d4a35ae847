"""Progress from cost (issue 11, item 5): pair evaluations, a bar that moves inside one batch.

The engine's segmented time loop (several resuming launches) gives the single launch's result
bit for bit; a campaign that is one engine batch of several seconds reports progress several
times before it ends; ``status`` weighs units by their cost and says "no unit finished yet"
before the first one.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from sweepengine.campaign import load_campaign, parse_campaign
from sweepengine.cli import main
from sweepengine.engine import simulate
from sweepengine.grid import batch_kwargs, cell_seeds, make_grid
from sweepengine.progress import cell_costs, unit_costs
from sweepengine.runner import open_or_create, run_campaign
from sweepengine.specs import CollisionBatch
from sweepengine.status import status

DATA = Path(__file__).parent / "data" / "campaigns"
TINY = DATA / "tiny.toml"


def test_segmented_time_loop_equals_one_launch():
    spec = load_campaign(TINY)
    flat = np.arange(spec.n_cells)
    kw = batch_kwargs(spec, flat, cell_seeds(spec).reshape(-1))
    lam = kw["lam_a"].copy()
    lam[1], lam[2] = 3e4, 3e3  # two systems diverge and freeze mid-run
    kw |= {"lam_a": lam, "lam_b": lam, "T": 21.0, "snapshot_interval": 3.0, "snapshot_systems": (0, 1, 5)}
    batch = CollisionBatch(**kw)
    one = simulate(batch)
    calls = []
    seg = simulate(batch, on_segment=lambda done, total: calls.append((done, total)), segment_seconds=0.0)
    assert one.diverged[1] and one.diverged[2] and not one.diverged[0]
    assert len(calls) == 7 and calls[-1] == (21, 21)  # 21 save intervals in strides of 3
    for name in ("features", "diverged", "x", "v", "snapshot_x", "snapshot_v", "snapshot_times", "times"):
        a, b = getattr(one, name), getattr(seg, name)
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name


def test_a_single_batch_campaign_reports_progress_while_it_runs(tmp_path):
    spec = load_campaign(DATA / "long_batch.toml")
    assert make_grid(spec).n_units == 1 and spec.n_cells <= spec.systems_per_batch  # one engine batch
    calls: list[tuple[float, float, float]] = []
    t0 = time.time()
    report = run_campaign(
        spec,
        tmp_path / "long.zarr",
        progress=False,
        log=lambda s: None,
        on_progress=lambda done, total: calls.append((time.time() - t0, done, total)),
    )
    print(f"one batch of {spec.n_cells} cells: {report.seconds:.1f} s, {len(calls)} progress reports")
    assert report.cells_done == spec.n_cells
    total = calls[-1][2]
    assert total == pytest.approx(spec.n_cells * 4 * 20 * 19 * round(spec.T / spec.dt))  # RK4: 4 stages x ordered pairs
    inside = [done for _, done, _ in calls if 0 < done < total]
    assert len(inside) >= 2, calls  # moved at least twice before the batch ended
    assert all(b >= a for a, b in zip(inside, inside[1:], strict=False))
    assert calls[-1][1] == pytest.approx(total)


def test_unit_costs_weigh_agent_counts():
    spec = parse_campaign(TINY.read_text().replace("N = 5", "N = [5, 10]"))
    grid = make_grid(spec)
    costs = cell_costs(spec.coords(), grid.axes, round(spec.T / spec.dt))
    assert costs.shape == spec.shape
    per_unit = unit_costs(costs, grid.chunks)
    assert per_unit.shape == (grid.n_units,) and per_unit.sum() == pytest.approx(costs.sum())
    assert set(np.round(per_unit / per_unit.min(), 6)) == {1.0, round(20 * 19 / (10 * 9), 6)}  # M (M - 1), M = 2N


def test_status_before_the_first_unit_and_after(tmp_path, capsys):
    spec = load_campaign(TINY)
    path = tmp_path / "s.zarr"
    open_or_create(spec, path, "cpu", "CPU")
    assert main(["status", str(path)]) == 0
    out = capsys.readouterr().out
    assert "no unit finished yet" in out and "nan" not in out
    run_campaign(spec, path, progress=False, max_units=2, log=lambda s: None)
    s = status(path)
    assert s["pairs_done"] == pytest.approx(s["pairs_total"] * 2 / 6) and np.isfinite(s["eta_seconds"])
    assert main(["status", str(path)]) == 0
    out = capsys.readouterr().out
    assert "pair-force evaluations/s" in out and "of computing left (no driver running now)" in out


def test_the_eta_of_a_running_store_counts_down_between_writes():
    """With a driver running, status's ETA is the work left at the measured rate less the time
    since the last write; once that is spent it says so instead of a negative time."""
    from sweepengine.progress import format_duration
    from sweepengine.status import _eta

    s = {"cells_done": 2, "cells_total": 6, "eta_seconds": 600.0, "last_write": 1000.0}
    assert _eta(s, running=True, now=1000.0) == f"about {format_duration(600.0)}"
    assert _eta(s, running=True, now=1240.0) == f"about {format_duration(360.0)}"
    assert _eta(s, running=True, now=1700.0).startswith("any moment")
    assert _eta(s, running=False, now=1700.0) == f"{format_duration(600.0)} of computing left (no driver running now)"
    assert _eta(s | {"cells_done": 6}, running=True, now=0.0) == "done"


def test_the_bar_stays_within_its_total_when_the_fractions_round_past_it(capsys):
    """Tasks' reported fractions add up, in float64, to a little more than the total (found below
    by drawing task costs and fractions until the plain sum exceeds it); the bar is held at its
    total (tqdm once warned "clamping frac to range [0, 1]" and showed a negative ETA), while
    ``done`` keeps the exact sum."""
    import warnings

    from sweepengine.progress import Progress

    def plain_sum(costs, fractions):
        done = 0.0
        for c, fs in zip(costs, fractions, strict=True):
            reported = 0.0
            for f in fs:
                done += (f - reported) * c
                reported = f
            done += (1.0 - reported) * c
        return done

    rng = np.random.default_rng(0)
    for _ in range(10_000):
        costs = rng.uniform(1e8, 1e9, size=6)
        fractions = np.sort(rng.uniform(0, 1, size=(6, 5)), axis=1)
        if plain_sum(costs, fractions) > costs.sum():
            break
    total = float(costs.sum())
    assert plain_sum(costs, fractions) > total
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a TqdmWarning fails the test
        progress = Progress(total, 0.0, 6, 0, bar=True)
        for key, (cost, fs) in enumerate(zip(costs, fractions, strict=True)):
            progress.start(key, cost)
            for f in fs:
                progress.advance(key, f)
            progress.finish(key, 1)
        assert progress.done > total
        assert progress._bar.n == total
        progress.close()
        # a bar already part-way that jumps to its end: n + (total - n) need not be total in
        # float64 (it overshoots by an ulp in a few % of these draws); the bar is set, not added to
        for _ in range(300):
            total, first = rng.uniform(1e8, 1e12), rng.uniform(0, 0.5)
            progress = Progress(total, 0.0, 1, 0, bar=True)
            progress.start(0, total)
            progress.advance(0, first)
            progress.finish(0, 1)
            assert progress._bar.n <= total and progress._bar.n == pytest.approx(total, rel=1e-12)
            progress.close()
    assert "clamping" not in capsys.readouterr().err
