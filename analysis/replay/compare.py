"""Compare a replayed experiment with a campaign grid (store contract in ``sweepengine.store``).

The experiment's dimensionless parameters (``sweepengine.units``: C, l, alpha, lam, its collision
angle theta and agents per swarm N) pick the nearest grid cell on every axis (lam and C on a log
scale); along theta and lam the two grid values that bracket the experiment are both kept, so up
to four cells are reported. In each, the ``series`` variable of every seed is classified with the
same classifier as the experiment (``sweepengine.analysis.classify.classify``; docs/physics.md §3), giving the
predicted outcome distribution over seeds, to set against the observed outcome.

For the figure, the experiment's centre-of-mass tracks are put into the grid's geometry
convention (docs/physics.md §2: A starts at (-D/2, 0) heading +x): rotated so that A's initial
heading is +x, shifted in time so that its initial separation matches the simulation's separation
at the same moment, and translated so that the combined centre of mass coincides there.
"""

from __future__ import annotations

import itertools

import numpy as np

from sweepengine.analysis.classify import DEFAULT_THRESHOLDS, ClassifierThresholds, Outcome, classify
from sweepengine.features import INDEX

GRID_AXES = ("theta", "lam", "C", "l", "alpha", "N", "N_B", "alpha_B")
LOG_AXES = ("lam", "C")
BRACKET_AXES = ("theta", "lam")


def _axis_choices(values: np.ndarray, target: float, axis: str) -> list[int]:
    v = np.asarray(values, dtype=np.float64)
    if axis in LOG_AXES and np.all(v > 0) and target > 0:
        v, target = np.log(v), np.log(target)
    order = np.argsort(np.abs(v - target), kind="stable")
    picks = [int(order[0])]
    if axis in BRACKET_AXES and v.size > 1:
        lo, hi = v[v <= target], v[v >= target]
        if lo.size and hi.size and lo.max() != hi.min():
            picks = [int(np.flatnonzero(v == lo.max())[0]), int(np.flatnonzero(v == hi.min())[0])]
    return picks


def nearest_cells(ds, point: dict[str, float]) -> list[dict[str, int]]:
    """isel dicts of the nearest grid cells (all seeds) to ``point`` (axis -> value)."""
    axes = [a for a in GRID_AXES if a in ds.dims]
    missing = [a for a in axes if a not in point]
    if missing:
        raise ValueError(f"experiment point lacks {', '.join(missing)}")
    choices = [_axis_choices(ds[a].values, float(point[a]), a) for a in axes]
    return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*choices)]


def cell_outcomes(ds, cell: dict[str, int], thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> np.ndarray:
    """Outcome codes [seed] of one grid cell (its series classified; diverged runs DIVERGED)."""
    series = ds["series"].isel(cell).transpose("seed", "time", "feature").values
    out = classify(series, ds["time"].values, thresholds)
    if "diverged" in ds:
        out = np.where(ds["diverged"].isel(cell).values, np.int8(Outcome.DIVERGED), out)
    return out.astype(np.int8)


def compare_with_grid(
    ds, point: dict[str, float], observed: int, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> dict:
    """Report: per nearest cell its coordinates, outcome fractions over seeds and majority, pooled
    fractions, and whether the observed outcome is the pooled prediction's most likely one."""
    cells = []
    pooled = np.zeros(len(Outcome))
    for cell in nearest_cells(ds, point):
        outcomes = cell_outcomes(ds, cell, thresholds)
        counts = np.bincount(outcomes, minlength=len(Outcome))
        pooled += counts
        coords = {a: ds[a].values[i].item() for a, i in cell.items()}
        cells.append(
            {
                "coords": coords,
                "index": cell,
                "fractions": {o.name.lower(): float(counts[o] / counts.sum()) for o in Outcome},
                "predicted": Outcome(int(np.argmax(counts))).name.lower(),
                "seeds": int(counts.sum()),
            }
        )
    fractions = pooled / max(pooled.sum(), 1)
    fixed = ds.attrs.get("fixed", {}) if isinstance(ds.attrs.get("fixed", {}), dict) else {}
    return {
        "experiment_point": {k: float(v) for k, v in point.items()},
        "cells": cells,
        "pooled_fractions": {o.name.lower(): float(fractions[o]) for o in Outcome},
        "predicted": Outcome(int(np.argmax(pooled))).name.lower(),
        "observed": Outcome(int(observed)).name.lower(),
        "observed_fraction": float(fractions[int(observed)]),
        "agrees": bool(int(np.argmax(pooled)) == int(observed)),
        "grid_fixed": {k: fixed[k] for k in ("beta", "D", "T", "dt") if k in fixed},
    }


def _rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def align_tracks(
    exp_times: np.ndarray, exp_series: np.ndarray, sim_times: np.ndarray, sim_series: np.ndarray
) -> dict[str, np.ndarray]:
    """Experiment and simulated centre-of-mass tracks in the grid's frame, for the overlay figure.

    exp_series [K, F], sim_series [S, K_sim, F] feature records. Returns times (on the simulation's
    clock) and com_a, com_b [K, 2] of the experiment, and sim_com_a, sim_com_b [S, K_sim, 2].
    """
    ia = [INDEX["com_a_x"], INDEX["com_a_y"]]
    ib = [INDEX["com_b_x"], INDEX["com_b_y"]]
    va = exp_series[: max(2, len(exp_times) // 10), [INDEX["vel_a_x"], INDEX["vel_a_y"]]].mean(axis=0)
    R = _rot(-np.arctan2(va[1], va[0]))
    com_a, com_b = exp_series[:, ia] @ R.T, exp_series[:, ib] @ R.T
    sep_sim = np.nanmean(sim_series[..., INDEX["separation"]], axis=0)
    d0 = float(exp_series[0, INDEX["separation"]])
    k = int(np.argmax(sep_sim <= d0)) if np.any(sep_sim <= d0) else 0
    shift = float(sim_times[k] - exp_times[0])
    sim_mid = np.nanmean(0.5 * (sim_series[:, k, ia] + sim_series[:, k, ib]), axis=0)
    offset = sim_mid - 0.5 * (com_a[0] + com_b[0])
    return {
        "times": exp_times + shift,
        "com_a": com_a + offset,
        "com_b": com_b + offset,
        "sim_times": sim_times,
        "sim_com_a": sim_series[..., ia],
        "sim_com_b": sim_series[..., ib],
    }
