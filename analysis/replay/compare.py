"""Compare a replayed experiment with a campaign grid (store contract in ``sweepengine.store``).

docs/physics.md §3, §6. The experiment's dimensionless parameters (``sweepengine.units``: C, l,
alpha, lam, its collision angle theta and agents per swarm N) are placed on the grid:

* **coverage**: on every grid axis the experiment's value, the grid's range and nearest value
  and the distance to it (absolute, and relative; lam and C on a log scale). A value outside the
  grid's range by more than the axis tolerance (``TOLERANCE``: theta 0.02 rad, lam/C/l/alpha 2 %,
  N exactly) is a warning naming the axis and the distance; ``replay(..., strict=True)`` refuses.
* **weights**: along theta and lam (log lam) the two bracketing grid values get linear
  interpolation weights; on the other axes the nearest value gets weight 1. A cell's weight is
  the product (weights sum to 1; cells of weight 0 are dropped).
* **prediction**: each cell's ``series`` is classified per seed with the experiment's classifier
  (``sweepengine.analysis.classify.classify``); the predicted fractions are the weighted sums of
  the cells' fractions. Their uncertainty: sigma^2 = sum_c w_c^2 q(1-q)/n_c with q the cell's
  Jeffreys-smoothed fraction (k + 1/2)/(n + O/2) (O outcomes, n_c seeds), so that a cell of few
  replicas is not certain. The two leading outcomes are **undecided** when their difference is
  within ``UNDECIDED_Z`` standard errors of that difference (same smoothing); otherwise the leader
  is the prediction, with confidence Phi(margin / sigma). The report says on how many replicas
  (and the effective number 1 / sum w_c^2 / n_c) the prediction rests.
* **agreement**: "agrees" (decided and equal to the observed outcome), "undecided" (the observed
  outcome is within uncertainty of the leader, or the prediction is undecided), else "disagrees".

For the figure, the experiment's centre-of-mass tracks are put into the grid's geometry
convention (docs/physics.md §2: A starts at (-D/2, 0) heading +x): rotated so that A's heading
over the approach window (``approach.approach_window``; the same window theta comes from) is +x,
shifted in time so that its initial separation matches the simulation's separation at the same
moment, and translated so that the combined centre of mass coincides there.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from sweepengine.analysis.classify import DEFAULT_THRESHOLDS, ClassifierThresholds, Outcome, classify
from sweepengine.analysis.replay.approach import ApproachWindow, approach_window, heading_a
from sweepengine.features import INDEX

GRID_AXES = ("theta", "lam", "C", "l", "alpha", "N", "N_B", "alpha_B")
LOG_AXES = ("lam", "C")
BRACKET_AXES = ("theta", "lam")
#: how far outside the grid's range a value may lie before the comparison warns: (kind, amount)
TOLERANCE = {"theta": ("abs", 0.02), "N": ("abs", 0), "N_B": ("abs", 0)} | {
    a: ("rel", 0.02) for a in ("lam", "C", "l", "alpha", "alpha_B")
}
#: axes whose mismatch is a warning about the model itself (the brief's N, alpha, C, l)
MODEL_AXES = ("N", "N_B", "alpha", "alpha_B", "C", "l")
UNDECIDED_Z = 1.0


def _scaled(axis: str, v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return np.log(v) if axis in LOG_AXES and np.all(v > 0) else v


def coverage(ds, point: dict[str, float]) -> dict[str, dict]:
    """Per grid axis: experiment value, grid range, nearest value, distance, inside (see module doc)."""
    out = {}
    for a in (a for a in GRID_AXES if a in ds.dims):
        values = np.asarray(ds[a].values, dtype=np.float64)
        x = float(point[a])
        near = float(values[np.argmin(np.abs(_scaled(a, values) - _scaled(a, np.array([x]))[0]))])
        lo, hi = float(values.min()), float(values.max())
        kind, tol = TOLERANCE[a]
        outside = max(lo - x, x - hi, 0.0)
        beyond = outside > (tol if kind == "abs" else tol * max(abs(lo), abs(hi)))
        out[a] = {
            "experiment": x,
            "grid_min": lo,
            "grid_max": hi,
            "nearest": near,
            "distance": x - near,
            "relative": (x / near - 1.0) if near != 0 else None,
            "outside_by": outside,
            "inside": not beyond,
        }
    return out


def coverage_warnings(cov: dict[str, dict]) -> list[str]:
    """One warning per axis the experiment lies outside of, with the distance."""
    out = []
    for a, c in cov.items():
        if c["inside"]:
            continue
        lo, hi = c["grid_min"], c["grid_max"]
        rng = f"{lo:.4g}" if lo == hi else f"[{lo:.4g}, {hi:.4g}]"
        rel = f" ({100 * c['relative']:+.3g} %)" if c["relative"] is not None else ""
        what = "the model differs" if a in MODEL_AXES else "extrapolated"
        out.append(
            f"experiment {a} = {c['experiment']:.4g} is outside the grid's {a} = {rng} "
            f"(nearest {c['nearest']:.4g}, distance {c['distance']:+.4g}{rel}): {what}"
        )
    return out


def distance_line(cov: dict[str, dict]) -> str:
    """'theta +0.002, lam +0.3 %, ...': the distance to the nearest grid value in every dimension."""
    parts = []
    for a, c in cov.items():
        relative = a in LOG_AXES + ("l", "alpha", "alpha_B") and c["relative"] is not None
        d = f"{100 * c['relative']:+.3g} %" if relative else f"{c['distance']:+.4g}"
        parts.append(f"{a} {d}" + ("" if c["inside"] else " (OUTSIDE)"))
    return ", ".join(parts)


def _axis_weights(values: np.ndarray, target: float, axis: str) -> list[tuple[int, float]]:
    v = _scaled(axis, values)
    t = float(_scaled(axis, np.array([target]))[0]) if not (axis in LOG_AXES and target <= 0) else -np.inf
    nearest = int(np.argsort(np.abs(v - t), kind="stable")[0])
    if axis in BRACKET_AXES and v.size > 1:
        below, above = np.flatnonzero(v <= t), np.flatnonzero(v >= t)
        if below.size and above.size:
            i = int(below[np.argmax(v[below])])
            j = int(above[np.argmin(v[above])])
            if v[i] == v[j]:
                return [(i, 1.0)]
            w = (t - v[i]) / (v[j] - v[i])
            return [(i, float(1 - w)), (j, float(w))]
    return [(nearest, 1.0)]


def weighted_cells(ds, point: dict[str, float]) -> list[tuple[dict[str, int], float]]:
    """(isel dict, weight) of the grid cells the prediction combines (weights > 0, summing to 1)."""
    axes = [a for a in GRID_AXES if a in ds.dims]
    missing = [a for a in axes if a not in point]
    if missing:
        raise ValueError(f"experiment point lacks {', '.join(missing)}")
    choices = [_axis_weights(ds[a].values, float(point[a]), a) for a in axes]
    out = []
    for combo in itertools.product(*choices):
        w = math.prod(c[1] for c in combo)
        if w > 1e-12:
            out.append(({a: c[0] for a, c in zip(axes, combo, strict=True)}, w))
    return out


def nearest_cells(ds, point: dict[str, float]) -> list[dict[str, int]]:
    """isel dicts of the grid cells combined for ``point`` (axis -> value); see ``weighted_cells``."""
    return [cell for cell, _ in weighted_cells(ds, point)]


def cell_outcomes(ds, cell: dict[str, int], thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> np.ndarray:
    """Outcome codes [seed] of one grid cell (its series classified; diverged runs DIVERGED)."""
    series = ds["series"].isel(cell).transpose("seed", "time", "feature").values
    out = classify(series, ds["time"].values, thresholds)
    if "diverged" in ds:
        out = np.where(ds["diverged"].isel(cell).values, np.int8(Outcome.DIVERGED), out)
    return out.astype(np.int8)


def _phi(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def predict(counts: list[np.ndarray], weights: list[float]) -> dict:
    """Weighted prediction from per-cell outcome counts [O] (see module docstring)."""
    O = len(Outcome)
    w = np.asarray(weights, dtype=np.float64)
    n = np.array([c.sum() for c in counts], dtype=np.float64)
    frac = np.array([c / max(c.sum(), 1) for c in counts])
    q = np.array([(c + 0.5) / (c.sum() + 0.5 * O) for c in counts])
    p = w @ frac
    sigma = np.sqrt(np.sum((w**2 / np.maximum(n, 1))[:, None] * q * (1 - q), axis=0))
    order = np.argsort(-p, kind="stable")
    o1, o2 = int(order[0]), int(order[1])

    def diff_sigma(a: int, b: int) -> float:
        var = (q[:, a] + q[:, b] - (q[:, a] - q[:, b]) ** 2) / np.maximum(n, 1)
        return float(np.sqrt(np.sum(w**2 * var)))

    margin, s12 = float(p[o1] - p[o2]), diff_sigma(o1, o2)
    decided = margin > UNDECIDED_Z * s12
    return {
        "fractions": {o.name.lower(): float(p[o]) for o in Outcome},
        "uncertainty": {o.name.lower(): float(sigma[o]) for o in Outcome},
        "leading": [Outcome(o1).name.lower(), Outcome(o2).name.lower()],
        "margin": margin,
        "margin_error": s12,
        "predicted": Outcome(o1).name.lower() if decided else "undecided",
        "confidence": _phi(margin / s12) if s12 > 0 else 1.0,
        "replicas": int(n.sum()),
        "effective_replicas": float(1.0 / np.sum(w**2 / np.maximum(n, 1))),
        "_p": p,
        "_diff_sigma": diff_sigma,
    }


def compare_with_grid(
    ds, point: dict[str, float], observed: int, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> dict:
    """Coverage, weighted cells, predicted fractions with uncertainty, prediction or 'undecided',
    replicas and confidence, and the agreement with the observed outcome (see module docstring)."""
    cov = coverage(ds, point)
    cells, counts, weights = [], [], []
    for cell, w in weighted_cells(ds, point):
        outcomes = cell_outcomes(ds, cell, thresholds)
        c = np.bincount(outcomes, minlength=len(Outcome))
        counts.append(c)
        weights.append(w)
        cells.append(
            {
                "coords": {a: ds[a].values[i].item() for a, i in cell.items()},
                "index": cell,
                "weight": w,
                "fractions": {o.name.lower(): float(c[o] / max(c.sum(), 1)) for o in Outcome},
                "predicted": Outcome(int(np.argmax(c))).name.lower(),
                "seeds": int(c.sum()),
            }
        )
    pred = predict(counts, weights)
    p, diff_sigma = pred.pop("_p"), pred.pop("_diff_sigma")
    obs = int(observed)
    if pred["predicted"] == Outcome(obs).name.lower():
        agreement = "agrees"
    else:
        lead = int(np.argmax(np.where(np.arange(len(p)) == obs, -np.inf, p)))
        close = p[lead] - p[obs] <= UNDECIDED_Z * diff_sigma(lead, obs)
        agreement = "undecided" if close else "disagrees"
    fixed = ds.attrs.get("fixed", {}) if isinstance(ds.attrs.get("fixed", {}), dict) else {}
    return {
        "experiment_point": {k: float(v) for k, v in point.items()},
        "coverage": cov,
        "warnings": coverage_warnings(cov),
        "cells": cells,
        **pred,
        "observed": Outcome(obs).name.lower(),
        "observed_fraction": float(p[obs]),
        "agreement": agreement,
        "agrees": agreement == "agrees",
        "grid_fixed": {k: fixed[k] for k in ("beta", "D", "T", "dt") if k in fixed},
    }


def outcome_fraction_map(
    ds, cell: dict[str, int], thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta [T], lam [L] and outcome fractions [T, L, O] of the grid slice through ``cell`` (other axes fixed)."""
    fixed = {a: i for a, i in cell.items() if a not in ("theta", "lam")}
    sub = ds.isel(fixed)
    series = sub["series"].transpose("theta", "lam", "seed", "time", "feature").values
    out = classify(series, ds["time"].values, thresholds)
    if "diverged" in sub:
        out = np.where(sub["diverged"].transpose("theta", "lam", "seed").values, np.int8(Outcome.DIVERGED), out)
    frac = np.stack([(out == o).mean(axis=-1) for o in Outcome], axis=-1)
    return np.asarray(ds["theta"].values, float), np.asarray(ds["lam"].values, float), frac


def _rot(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def align_tracks(
    exp_times: np.ndarray,
    exp_series: np.ndarray,
    sim_times: np.ndarray,
    sim_series: np.ndarray,
    window: ApproachWindow | None = None,
) -> dict[str, np.ndarray]:
    """Experiment and simulated centre-of-mass tracks in the grid's frame, for the overlay figure.

    exp_series [K, F], sim_series [S, K_sim, F] feature records; ``window`` the approach window
    (the one theta came from; default: ``approach_window`` of the record, deflection criterion
    only). Returns times (on the simulation's clock) and com_a, com_b [K, 2] of the experiment,
    and sim_com_a, sim_com_b [S, K_sim, 2].
    """
    ia = [INDEX["com_a_x"], INDEX["com_a_y"]]
    ib = [INDEX["com_b_x"], INDEX["com_b_y"]]
    window = window or approach_window(exp_times, exp_series)
    R = _rot(-heading_a(exp_series, window))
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
