"""Outcome of a two-swarm collision from its feature record (docs/physics.md §3, thresholds §8).

After a collision the two swarms either fly apart (scatter), stay bound and rotate about their
common centre of mass (mill), or merge into one translating flock (Hindes et al., Phys. Rev. E
103, 062602 (2021); Kolon & Schwartz, arXiv:1803.08817). The polarization P alone cannot tell a
mill from a head-on scatter (P is near 0 for both), and a long-lived orbit that escapes late is
neither, so over a late time window the classifier asks, in this order:

* DIVERGED: ``finite == 0`` at any save point (or a window statistic is not finite);
* UNRELAXED: with ``relax_residual`` given, a swarm's relaxed flock kept max|F| above
  ``max_relax_residual`` (docs/physics.md §2): the cell is left out, never classified;
* SCATTER (separating): the swarms are beyond the Morse range (separation above
  ``scatter_separation`` over the whole window), or apart beyond the bound at the window's end
  with the separation growing faster than ``scatter_trend`` x mean speed;
* merged := the separation of the two centres of mass stays below the bound
  ``bound_factor`` x (R_A + R_B) over the whole window (R: the relaxed flocks' equivalent
  radii, ``flock_radius``; ``default_flock_radius`` where none is given);
* FLOCK: merged and translating, mean P above ``flock_polarization``;
* MILL: merged and settled: mean P below ``mill_polarization``, the combined centre of mass
  (midpoint of the two centres) drifts slower than ``mill_drift`` x mean speed, and the
  separation's fitted change over the window is below ``settle_fraction`` x the bound;
* BOUND: anything else (still orbiting at large separation, drifting, or still approaching):
  bound but not settled, never a mill.

A stability check (``flags``, FLAG_UNSTABLE) re-classifies on the first and on the second half of
the late window and flags cells where the two disagree. One NumPy function of the record
``series [..., K, F]`` (columns ``FEATURE_NAMES``) and the save times ``times [K]``: the campaign
analysis maps it over dask chunks, and the replay of recorded experiments applies it to features
computed from measured positions.

``flags`` also marks an isolated flock that did not stay a flock before the collision
(FLAG_EARLY_BREAKUP), a window in which the swarms are still approaching (FLAG_UNSETTLED), no
collision at all (FLAG_NO_COLLISION) and unconverged flocks (FLAG_UNRELAXED).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from sweepengine.features import INDEX, N_FEATURES
from sweepengine.outcomes import COUNTED, Outcome

#: bits of ``flags``
FLAG_EARLY_BREAKUP = 1  # an isolated flock lost its polarization before the collision
FLAG_UNSETTLED = 2  # late window: the swarms are still approaching, the outcome may change
FLAG_NO_COLLISION = 4  # the swarms never came within contact_separation of each other
FLAG_UNSTABLE = 8  # the two halves of the late window give different outcomes
FLAG_UNRELAXED = 16  # a relaxed flock's residual max|F| exceeded max_relax_residual
FLAG_NAMES = {
    FLAG_EARLY_BREAKUP: "early_breakup",
    FLAG_UNSETTLED: "unsettled",
    FLAG_NO_COLLISION: "no_collision",
    FLAG_UNSTABLE: "unstable",
    FLAG_UNRELAXED: "unrelaxed",
}


@dataclass(frozen=True)
class ClassifierThresholds:
    """Named thresholds of the classifier (lengths in units of the attraction length, l_a = 1).

    Each one's reasoning is in docs/physics.md §8.

    late_fraction: the late window is the last ``late_fraction`` of the run (at least 4 points).
    flock_polarization: merged swarms with mean P above this are a FLOCK.
    mill_polarization: merged swarms are a MILL only with mean P below this.
    bound_factor: merged means separation < bound_factor (R_A + R_B) over the whole window.
    default_flock_radius: R_A = R_B when no flock radii are given (replay, constructed states).
    mill_drift: a MILL's combined centre of mass moves slower than mill_drift x mean speed.
    settle_fraction: a MILL's separation changes by less than settle_fraction x bound over the
        window (least-squares trend x window length): no escape or approach trend.
    scatter_trend: separating = separation growing faster than scatter_trend x mean speed.
    scatter_separation: ... or beyond this over the whole window (Morse attraction e^{-r} negligible).
    max_relax_residual: flocks relaxed to max|F| above this are UNRELAXED (left out).
    isolated_flock_polarization: before the collision each swarm's own polarization must stay
        above this, else FLAG_EARLY_BREAKUP.
    approach_fraction: the approach is the part of the run before the separation first drops
        below ``approach_fraction`` times its initial value.
    contact_separation: if the separation never drops below this, FLAG_NO_COLLISION.
    """

    late_fraction: float = 0.25
    flock_polarization: float = 0.7
    mill_polarization: float = 0.5
    bound_factor: float = 2.0
    default_flock_radius: float = 1.4
    mill_drift: float = 0.25
    settle_fraction: float = 0.25
    scatter_trend: float = 0.25
    scatter_separation: float = 20.0
    max_relax_residual: float = 1e-3
    isolated_flock_polarization: float = 0.9
    approach_fraction: float = 0.5
    contact_separation: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{f.name} must be a positive finite number, got {value!r}")
        for name in (
            "late_fraction", "flock_polarization", "mill_polarization", "isolated_flock_polarization",
            "approach_fraction", "mill_drift", "settle_fraction",
        ):  # fmt: skip
            if getattr(self, name) > 1:
                raise ValueError(f"{name} must be <= 1, got {getattr(self, name)!r}")
        if self.mill_polarization > self.flock_polarization:
            raise ValueError("mill_polarization must not exceed flock_polarization")


DEFAULT_THRESHOLDS = ClassifierThresholds()


def _check(series: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    series = np.asarray(series)
    times = np.asarray(times, dtype=np.float64)
    if series.ndim < 2 or series.shape[-1] != N_FEATURES:
        raise ValueError(f"series must be [..., K, {N_FEATURES}] feature records, got shape {series.shape}")
    if times.ndim != 1 or times.shape[0] != series.shape[-2]:
        raise ValueError(f"times must be [K] with K = {series.shape[-2]}, got shape {times.shape}")
    if times.shape[0] < 2 or np.any(np.diff(times) <= 0):
        raise ValueError("times must hold at least two strictly increasing save times")
    return series, times


def late_window(times: np.ndarray, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> np.ndarray:
    """Boolean mask [K] of the late window: t >= t_end - late_fraction (t_end - t_0), at least 4 points."""
    times = np.asarray(times, dtype=np.float64)
    start = times[-1] - thresholds.late_fraction * (times[-1] - times[0])
    mask = times >= start - 1e-9 * max(1.0, abs(times[-1]))
    mask[-min(4, len(times)) :] = True
    return mask


def window_halves(times: np.ndarray, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> list[np.ndarray]:
    """The late window's first and second halves (masks [K], at least 2 points each)."""
    idx = np.flatnonzero(late_window(times, thresholds))
    mid = len(idx) // 2
    out = []
    for part in (idx[: max(mid, 2)], idx[min(mid, len(idx) - 2) :]):
        m = np.zeros(len(times), bool)
        m[part] = True
        out.append(m)
    return out


def _slope(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slope dy/dt over the last axis of y [..., k] at times t [k]."""
    tc = t - t.mean()
    return np.sum(tc * (y - y.mean(-1, keepdims=True)), axis=-1) / np.sum(tc * tc)


def _statistics(series: np.ndarray, times: np.ndarray, mask: np.ndarray) -> dict[str, np.ndarray]:
    w = np.asarray(series[..., mask, :], dtype=np.float64)
    t = times[mask]
    with np.errstate(invalid="ignore"):
        sep = w[..., INDEX["separation"]]
        mid_x = 0.5 * (w[..., INDEX["com_a_x"]] + w[..., INDEX["com_b_x"]])
        mid_y = 0.5 * (w[..., INDEX["com_a_y"]] + w[..., INDEX["com_b_y"]])
        speed = w[..., INDEX["mean_speed"]].mean(-1)
        return {
            "polarization": w[..., INDEX["polarization"]].mean(-1),
            "angular_momentum": np.abs(w[..., INDEX["angular_momentum"]]).mean(-1),
            "polarization_swarms": np.minimum(w[..., INDEX["polarization_a"]], w[..., INDEX["polarization_b"]]).mean(
                -1
            ),
            "separation": sep.mean(-1),
            "separation_min": sep.min(-1),
            "separation_max": sep.max(-1),
            "separation_end": sep[..., -1],
            "separation_trend": _slope(t, sep),
            "drift": np.hypot(_slope(t, mid_x), _slope(t, mid_y)) / np.maximum(speed, 1e-30),
            "speed": speed,
            "duration": np.full(sep.shape[:-1], t[-1] - t[0]),
            "finite": np.all(np.asarray(series[..., INDEX["finite"]]) != 0, axis=-1),
        }


def window_statistics(
    series: np.ndarray, times: np.ndarray, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> dict[str, np.ndarray]:
    """Late-window statistics [...] that the classifier uses (and a few diagnostics).

    Returns polarization, angular_momentum (mean of |L|), polarization_swarms (mean of the smaller
    per-swarm polarization), separation (mean), separation_min, separation_max, separation_end,
    separation_trend (least-squares d(sep)/dt, length/time), drift (least-squares speed of the
    midpoint of the two centres of mass / mean speed), speed (mean agent speed), duration (window
    length, time), finite (all save points finite).
    """
    series, times = _check(series, times)
    return _statistics(series, times, late_window(times, thresholds))


def _bound(flock_radius, shape: tuple[int, ...], thresholds: ClassifierThresholds) -> np.ndarray:
    if flock_radius is None:
        return np.full(shape, 2 * thresholds.bound_factor * thresholds.default_flock_radius)
    r = np.asarray(flock_radius, dtype=np.float64)
    total = r.sum(-1) if r.ndim and r.shape[-1] == 2 else 2 * r
    return np.broadcast_to(thresholds.bound_factor * total, shape)


def _decide(s: dict[str, np.ndarray], bound: np.ndarray, th: ClassifierThresholds) -> np.ndarray:
    """Outcome codes from window statistics (the rules of the module docstring)."""
    with np.errstate(invalid="ignore"):
        separating = (s["separation_min"] > th.scatter_separation) | (
            (s["separation_end"] > bound) & (s["separation_trend"] > th.scatter_trend * s["speed"])
        )
        merged = s["separation_max"] < bound
        flock = merged & (s["polarization"] > th.flock_polarization)
        settled = (
            (s["polarization"] < th.mill_polarization)
            & (s["drift"] < th.mill_drift)
            & (np.abs(s["separation_trend"]) * s["duration"] < th.settle_fraction * bound)
        )
        mill = merged & settled
    out = np.select(
        [separating, flock, mill], [Outcome.SCATTER, Outcome.FLOCK, Outcome.MILL], default=Outcome.BOUND
    ).astype(np.int8)
    ok = s["finite"]
    for key in ("polarization", "separation_max", "separation_trend", "drift", "speed"):
        ok = ok & np.isfinite(s[key])
    return np.where(ok, out, np.int8(Outcome.DIVERGED)).astype(np.int8)


def classify(
    series: np.ndarray,
    times: np.ndarray,
    thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS,
    *,
    flock_radius: np.ndarray | None = None,
    relax_residual: np.ndarray | None = None,
) -> np.ndarray:
    """Outcome codes int8 [...] (values of ``Outcome``) of feature records series [..., K, F] at times [K].

    flock_radius [..., 2] (or broadcastable): the relaxed flocks' equivalent radii R_A, R_B that
    set the bound; relax_residual [..., 2]: their max|F| (UNRELAXED above
    ``max_relax_residual``). Rules in the module docstring; thresholds in ``ClassifierThresholds``.
    """
    series, times = _check(series, times)
    return _classify_window(series, times, late_window(times, thresholds), thresholds, flock_radius, relax_residual)


def _classify_window(series, times, mask, thresholds, flock_radius, relax_residual) -> np.ndarray:
    s = _statistics(series, times, mask)
    out = _decide(s, _bound(flock_radius, s["speed"].shape, thresholds), thresholds)
    if relax_residual is not None:
        unrelaxed = _unrelaxed(relax_residual, out.shape, thresholds)
        out = np.where(unrelaxed & (out != Outcome.DIVERGED), np.int8(Outcome.UNRELAXED), out).astype(np.int8)
    return out


def _unrelaxed(relax_residual, shape, thresholds: ClassifierThresholds) -> np.ndarray:
    r = np.asarray(relax_residual, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        bad = ~(r <= thresholds.max_relax_residual)
    return np.broadcast_to(bad.any(-1) if r.ndim and r.shape[-1] == 2 else bad, shape)


def flags(
    series: np.ndarray,
    times: np.ndarray,
    thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS,
    *,
    flock_radius: np.ndarray | None = None,
    relax_residual: np.ndarray | None = None,
) -> np.ndarray:
    """Bit mask uint8 [...] of suspect cells (``FLAG_*``; 0 = nothing to report).

    FLAG_EARLY_BREAKUP: during the approach (before the separation first drops below
    ``approach_fraction`` x its initial value) a swarm's own polarization fell below
    ``isolated_flock_polarization`` — its isolated flock did not stay a flock (docs/physics.md §2).
    FLAG_UNSETTLED: a non-scatter cell whose separation still shrinks faster than
    ``scatter_trend`` x mean speed in the late window. FLAG_NO_COLLISION: the separation never
    dropped below ``contact_separation``. FLAG_UNSTABLE: the first and second halves of the late
    window classify differently. FLAG_UNRELAXED: with ``relax_residual``, a flock's max|F| exceeded
    ``max_relax_residual``.
    """
    series, times = _check(series, times)
    sep = np.asarray(series[..., INDEX["separation"]], dtype=np.float64)
    p_min = np.minimum(series[..., INDEX["polarization_a"]], series[..., INDEX["polarization_b"]]).astype(np.float64)
    with np.errstate(invalid="ignore"):
        approaching = np.cumprod(sep > thresholds.approach_fraction * sep[..., :1], axis=-1).astype(bool)
        broke = np.any(approaching & (p_min < thresholds.isolated_flock_polarization), axis=-1)
        s = window_statistics(series, times, thresholds)
        unsettled = (s["separation_trend"] < -thresholds.scatter_trend * s["speed"]) & (
            s["separation_min"] <= thresholds.scatter_separation
        )
        no_collision = ~(np.nanmin(np.where(np.isfinite(sep), sep, np.inf), axis=-1) < thresholds.contact_separation)
    first, second = (
        _classify_window(series, times, m, thresholds, flock_radius, None) for m in window_halves(times, thresholds)
    )
    unstable = first != second
    out = (
        broke * FLAG_EARLY_BREAKUP + unsettled * FLAG_UNSETTLED + no_collision * FLAG_NO_COLLISION
        + unstable * FLAG_UNSTABLE
    )  # fmt: skip
    if relax_residual is not None:
        out = out + _unrelaxed(relax_residual, out.shape, thresholds) * FLAG_UNRELAXED
    return np.asarray(out).astype(np.uint8)


def unambiguous(outcome: np.ndarray, flag: np.ndarray) -> np.ndarray:
    """Replicas whose outcome is a clean SCATTER, MILL or FLOCK, stable over the late window and
    with relaxed flocks and a real collision (no FLAG_UNSTABLE, FLAG_UNRELAXED, FLAG_NO_COLLISION)."""
    clean = np.isin(outcome, (Outcome.SCATTER, Outcome.MILL, Outcome.FLOCK))
    return clean & ((np.asarray(flag) & (FLAG_UNSTABLE | FLAG_UNRELAXED | FLAG_NO_COLLISION)) == 0)


def outcome_fractions(outcomes: np.ndarray, axis: int = -1) -> np.ndarray:
    """Fractions [..., len(Outcome)] of each ``Outcome`` along ``axis`` (the seed axis).

    Over the counted replicas (``COUNTED``: diverged included, UNRELAXED left out); the UNRELAXED
    column is the fraction left out of the replicas that hold an ``Outcome`` code at all (a code
    outside ``Outcome``, such as the analysis's not-run marker, is no replica). NaN where no
    replica counts.
    """
    outcomes = np.asarray(outcomes)
    counts = np.stack([(outcomes == k).sum(axis=axis) for k in Outcome], axis=-1).astype(np.float64)
    counted = counts[..., [int(k) for k in COUNTED]].sum(-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = counts / counted
        out[..., int(Outcome.UNRELAXED)] = counts[..., int(Outcome.UNRELAXED)] / counts.sum(-1)
    return out
