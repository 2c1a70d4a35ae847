"""Outcome of a two-swarm collision from its feature record: flock, mill, scatter or diverged.

Physics notes §3 (Hindes et al., Phys. Rev. E 103, 062602 (2021); Kolon & Schwartz,
arXiv:1803.08817): after a collision the two swarms either fly apart (scatter), stay bound and
rotate about their common centre of mass (mill: the two swarms orbit each other, or merge into a
rotating ring), or merge into one translating flock. The polarization P alone cannot tell a mill
from a head-on scatter (P is near 0 for both), so the classifier uses, over a late time window:

* the separation of the two swarms' centres of mass and its trend d(sep)/dt (a least-squares slope
  over the window), relative to the mean agent speed: swarms that fly apart are a scatter;
* the combined polarization P = |sum v| / sum |v| (identical to com_speed / mean_speed): bound
  swarms with P high are a combined flock, bound swarms with P low a mill;
* the normalised angular momentum about the combined centre of mass and the per-swarm
  polarizations are reported by ``window_statistics`` as diagnostics (a mill has |L| large);
* ``finite == 0`` at any save point makes the run DIVERGED, whatever the rest says.

It is one NumPy function of the record ``series [..., K, F]`` (columns ``FEATURE_NAMES``) and the
save times ``times [K]``: the campaign analysis maps it over dask chunks, and the replay of
recorded experiments applies it to features computed from measured positions.

``flags`` marks cells whose result is suspect: an isolated flock that did not stay a flock before
the collision (docs/physics.md §2, per-swarm polarization dropping during the approach), a window
that is not settled (separation still shrinking fast, i.e. the collision is not over), or no
collision at all (the swarms never came close).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, fields

import numpy as np

from sweepengine.features import INDEX, N_FEATURES


class Outcome(enum.IntEnum):
    """Per-cell outcome code (stored as int8)."""

    SCATTER = 0
    MILL = 1
    FLOCK = 2
    DIVERGED = 3

    @property
    def description(self) -> str:
        return _DESCRIPTIONS[self]

    @property
    def colour(self) -> str:
        """The paper's colour convention (scatter blue, mill red, flock green)."""
        return _COLOURS[self]


_DESCRIPTIONS = {
    Outcome.SCATTER: "scatter: the two swarms fly apart after the collision (separation grows)",
    Outcome.MILL: "mill: the swarms stay bound and rotate about their common centre of mass (low polarization)",
    Outcome.FLOCK: "flock: the swarms merge into one translating flock (polarization near 1)",
    Outcome.DIVERGED: "diverged: NaN/Inf or a speed above the limit at some save point; never classified",
}
_COLOURS = {Outcome.SCATTER: "tab:blue", Outcome.MILL: "tab:red", Outcome.FLOCK: "tab:green", Outcome.DIVERGED: "0.5"}

#: bits of ``flags``
FLAG_EARLY_BREAKUP = 1  # an isolated flock lost its polarization before the collision
FLAG_UNSETTLED = 2  # late window: the swarms are still approaching, the outcome may change
FLAG_NO_COLLISION = 4  # the swarms never came within contact_separation of each other
FLAG_NAMES = {FLAG_EARLY_BREAKUP: "early_breakup", FLAG_UNSETTLED: "unsettled", FLAG_NO_COLLISION: "no_collision"}


@dataclass(frozen=True)
class ClassifierThresholds:
    """Named thresholds of the classifier (lengths in units of the attraction length, l_a = 1).

    late_fraction: the late window is the last ``late_fraction`` of the run's duration (at least
        two save points).
    flock_polarization: a bound pair whose mean combined polarization P over the window exceeds
        this is a FLOCK, otherwise a MILL (a flock has P about 1; a small-N mill fluctuates around
        0.1-0.4).
    scatter_trend: the swarms are separating when the window's least-squares slope d(sep)/dt
        exceeds ``scatter_trend`` times the mean agent speed (two scattered flocks recede at up to
        twice the flock speed; a bound orbit's separation has no trend over several periods).
    scatter_separation: ... or when the separation stays above this over the whole window (the
        Morse attraction e^{-r} is negligible there).
    isolated_flock_polarization: before the collision each swarm's own polarization must stay
        above this, else FLAG_EARLY_BREAKUP.
    approach_fraction: the approach is the part of the run before the separation first drops
        below ``approach_fraction`` times its initial value.
    contact_separation: if the separation never drops below this, FLAG_NO_COLLISION.
    """

    late_fraction: float = 0.25
    flock_polarization: float = 0.7
    scatter_trend: float = 0.25
    scatter_separation: float = 20.0
    isolated_flock_polarization: float = 0.9
    approach_fraction: float = 0.5
    contact_separation: float = 5.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{f.name} must be a positive finite number, got {value!r}")
        for name in ("late_fraction", "flock_polarization", "isolated_flock_polarization", "approach_fraction"):
            if getattr(self, name) > 1:
                raise ValueError(f"{name} must be <= 1, got {getattr(self, name)!r}")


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
    """Boolean mask [K] of the late window: t >= t_end - late_fraction (t_end - t_0), at least 2 points."""
    times = np.asarray(times, dtype=np.float64)
    start = times[-1] - thresholds.late_fraction * (times[-1] - times[0])
    mask = times >= start - 1e-9 * max(1.0, abs(times[-1]))
    mask[-2:] = True
    return mask


def window_statistics(
    series: np.ndarray, times: np.ndarray, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> dict[str, np.ndarray]:
    """Late-window statistics [...] that the classifier uses (and a few diagnostics).

    Returns polarization, angular_momentum (mean of |L|), polarization_swarms (mean of the smaller
    per-swarm polarization), separation (mean), separation_min, separation_trend (least-squares
    d(sep)/dt, length/time), speed (mean agent speed), finite (all save points finite).
    """
    series, times = _check(series, times)
    mask = late_window(times, thresholds)
    w = np.asarray(series[..., mask, :], dtype=np.float64)
    t = times[mask]
    with np.errstate(invalid="ignore"):
        sep = w[..., INDEX["separation"]]
        tc = t - t.mean()
        trend = np.sum(tc * (sep - sep.mean(-1, keepdims=True)), axis=-1) / np.sum(tc * tc)
        return {
            "polarization": w[..., INDEX["polarization"]].mean(-1),
            "angular_momentum": np.abs(w[..., INDEX["angular_momentum"]]).mean(-1),
            "polarization_swarms": np.minimum(w[..., INDEX["polarization_a"]], w[..., INDEX["polarization_b"]]).mean(
                -1
            ),
            "separation": sep.mean(-1),
            "separation_min": sep.min(-1),
            "separation_trend": trend,
            "speed": w[..., INDEX["mean_speed"]].mean(-1),
            "finite": np.all(np.asarray(series[..., INDEX["finite"]]) != 0, axis=-1),
        }


def classify(
    series: np.ndarray, times: np.ndarray, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS
) -> np.ndarray:
    """Outcome codes int8 [...] (values of ``Outcome``) of feature records series [..., K, F] at times [K].

    DIVERGED where ``finite`` is 0 at any save point (or a window statistic is not finite);
    otherwise SCATTER where the separation grows faster than ``scatter_trend`` x mean speed or
    stays beyond ``scatter_separation``; otherwise FLOCK where the mean polarization exceeds
    ``flock_polarization``; otherwise MILL.
    """
    s = window_statistics(series, times, thresholds)
    scatter = (s["separation_trend"] > thresholds.scatter_trend * s["speed"]) | (
        s["separation_min"] > thresholds.scatter_separation
    )
    flock = s["polarization"] > thresholds.flock_polarization
    out = np.where(scatter, Outcome.SCATTER, np.where(flock, Outcome.FLOCK, Outcome.MILL)).astype(np.int8)
    ok = s["finite"]
    for key in ("polarization", "separation_min", "separation_trend", "speed"):
        ok = ok & np.isfinite(s[key])
    return np.where(ok, out, np.int8(Outcome.DIVERGED)).astype(np.int8)


def flags(series: np.ndarray, times: np.ndarray, thresholds: ClassifierThresholds = DEFAULT_THRESHOLDS) -> np.ndarray:
    """Bit mask uint8 [...] of suspect cells (``FLAG_*``; 0 = nothing to report).

    FLAG_EARLY_BREAKUP: during the approach (before the separation first drops below
    ``approach_fraction`` x its initial value) a swarm's own polarization fell below
    ``isolated_flock_polarization`` — its isolated flock did not stay a flock (docs/physics.md §2).
    FLAG_UNSETTLED: a non-scatter cell whose separation still shrinks faster than
    ``scatter_trend`` x mean speed in the late window. FLAG_NO_COLLISION: the separation never
    dropped below ``contact_separation``.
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
    out = broke * FLAG_EARLY_BREAKUP + unsettled * FLAG_UNSETTLED + no_collision * FLAG_NO_COLLISION
    return out.astype(np.uint8)


def outcome_fractions(outcomes: np.ndarray, axis: int = -1) -> np.ndarray:
    """Fractions [..., 4] of each ``Outcome`` along ``axis`` (the seed axis), diverged included.

    Fractions of SCATTER/MILL/FLOCK are over all replicas; use ``valid_fraction`` semantics by
    renormalising with 1 - fraction[..., DIVERGED] where diverged runs should be excluded.
    """
    outcomes = np.asarray(outcomes)
    counts = np.stack([(outcomes == k).sum(axis=axis) for k in Outcome], axis=-1)
    return counts / max(outcomes.shape[axis], 1)
