"""From raw recorded tracks to model-unit positions and velocities on one time grid.

docs/physics.md §6: real robots come from motion capture (noise ~1 mm, irregular time stamps,
dropped frames, 3-D with near-constant height), virtual agents from the ground station (exact);
the model is 2-D and its velocities come from the positions. Steps:

1. flight plane: a least-squares plane through every sample (SVD of the centred positions); the
   positions are projected onto it, with in-plane axes the lab x axis projected onto the plane and
   normal x that (so a horizontal plane keeps the lab's x, y). The rms out-of-plane distance is
   reported.
2. model units (``sweepengine.units.Scales``): x~ = x / l_a, t~ = t / tau.
3. resampling onto a uniform grid of step ``sample_interval`` (default ``default_sample_interval``:
   the median over agents of each agent's interval, dropouts not counted as longer steps)
   by cubic-spline interpolation of each agent's samples (not-a-knot; linear below 4 samples); a
   grid point inside a gap (between two kept samples more than 1.5 steps apart) is *interpolated*
   when the gap is at most ``max_gap`` (compared with a 1e-6-step tolerance, so a gap of exactly
   ``max_gap`` is interpolated)
   (default 5 steps) and *masked* (agent absent, swarm label -1) otherwise; counts are reported.
4. velocities: Savitzky-Golay differentiation (cubic, window ``smoothing_window``, default 7
   steps): for white noise sigma on samples h apart, the derivative's noise is about
   sigma / (h w^{3/2}) times a factor of order 3, far below the flock speed at mm noise; a
   velocity whose window touches a masked point, or runs past either end of the log (a one-sided
   fit, too noisy), is masked too.
5. frames where a swarm has no present agent are dropped (reported): the feature record needs both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import minimum_filter1d
from scipy.signal import savgol_filter

from sweepengine.analysis.replay.sidecar import ReplayError
from sweepengine.analysis.replay.tracks import AgentTrack, RawLog
from sweepengine.units import Scales


@dataclass(frozen=True)
class Trajectory:
    """A recording in model units on a time grid.

    times [K] (model time, t = 0 at the first grid point); x, v [K, M, 2] (model lengths and
    velocities, NaN where absent); swarm [K, M] int8 (0 = A, 1 = B, -1 absent in that frame);
    names, real [M]; report: gaps per agent, plane fit, grid step, dropped frames.
    """

    times: np.ndarray
    x: np.ndarray
    v: np.ndarray
    swarm: np.ndarray
    names: tuple[str, ...]
    real: np.ndarray
    report: dict = field(default_factory=dict)

    @property
    def n_per_swarm(self) -> tuple[int, int]:
        """Agents of swarm A and B in the recording."""
        labels = np.max(self.swarm, axis=0)
        return int(np.sum(labels == 0)), int(np.sum(labels == 1))


def flight_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Best-fit plane of points [n, 3]: in-plane basis [2, 3], unit normal [3], rms distance."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    normal = vt[-1] if vt.shape[0] == 3 else np.array([0.0, 0.0, 1.0])
    if normal[2] < 0:
        normal = -normal
    ex = np.array([1.0, 0.0, 0.0])
    e1 = ex - normal * (ex @ normal)
    if np.linalg.norm(e1) < 1e-6:  # plane perpendicular to the lab x axis
        e1 = np.array([0.0, 1.0, 0.0]) - normal * normal[1]
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    rms = float(np.sqrt(np.mean(((points - c) @ normal) ** 2)))
    return np.stack([e1, e2]), normal, rms


def build_trajectory(
    raw: RawLog,
    scales: Scales,
    *,
    sample_interval: float | None = None,
    max_gap: float | None = None,
    smoothing_window: float | None = None,
) -> Trajectory:
    """Resample, gap-fill or mask, project and differentiate a RawLog (options in s)."""
    names = tuple(sorted(raw.tracks, key=lambda n: (raw.tracks[n].swarm, n)))
    tracks = [raw.tracks[n] for n in names]
    kept = [np.isfinite(tr.xyz).all(axis=1) for tr in tracks]
    short = [n for n, k in zip(names, kept, strict=True) if k.sum() < 2]
    if short:
        raise ReplayError(f"{raw.source}: agent(s) {', '.join(short)} have fewer than two valid samples")
    points = np.concatenate([tr.xyz[k] for tr, k in zip(tracks, kept, strict=True)])
    basis, normal, rms = flight_plane(points)
    h = float(sample_interval) if sample_interval else default_sample_interval(tracks, kept)
    gap_max = float(max_gap) if max_gap else 5.0 * h
    gap_tol = gap_max + 1e-6 * h  # a gap of exactly max_gap is kept: 0.2 * 5 may come out as 0.99999999999
    t0 = min(tr.t[k][0] for tr, k in zip(tracks, kept, strict=True))
    t1 = max(tr.t[k][-1] for tr, k in zip(tracks, kept, strict=True))
    K = int(np.floor((t1 - t0) / h + 1e-9)) + 1
    if K < 8:
        raise ReplayError(f"{raw.source}: only {K} grid points at sample_interval {h:g} s; the log is too short")
    grid = t0 + h * np.arange(K)
    M = len(names)
    xy = np.zeros((K, M, 2))
    valid = np.zeros((K, M), dtype=bool)
    gaps = {}
    for m, (tr, k) in enumerate(zip(tracks, kept, strict=True)):
        t, p = tr.t[k], tr.xyz[k] @ basis.T
        inside = (grid >= t[0] - 1e-9 * h) & (grid <= t[-1] + 1e-9 * h)
        xy[:, m] = CubicSpline(t, p, axis=0)(np.clip(grid, t[0], t[-1])) if len(t) > 3 else _linear(grid, t, p)
        j = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
        width = t[j] - t[j - 1]
        on_sample = np.abs(t[j] - grid) <= 1e-6 * h  # the sample that ends a gap is measured, not interpolated
        in_gap = inside & (width > 1.5 * h) & ~on_sample
        valid[:, m] = inside & (width <= gap_tol)
        gaps[names[m]] = {
            "samples": int(len(tr.t)),
            "lost_samples": int((~k).sum()),
            "interpolated_points": int((in_gap & valid[:, m]).sum()),
            "masked_points": int((~valid[:, m]).sum()),
            "longest_gap_s": float(width.max()) if len(t) > 1 else 0.0,
        }
    window = int(round((smoothing_window or 7 * h) / h))
    window = max(5, window + (window % 2 == 0))
    if window > K:
        raise ReplayError(f"{raw.source}: smoothing window of {window} points is longer than the log ({K} points)")
    x_m = scales.positions(xy)
    v_m = scales.velocities(savgol_filter(xy, window, polyorder=3, deriv=1, delta=h, axis=0, mode="interp"))
    v_valid = minimum_filter1d(valid.astype(np.uint8), size=window, axis=0, mode="constant", cval=0).astype(bool)
    present = valid & v_valid
    base = np.array([tr.swarm for tr in tracks], dtype=np.int8)
    swarm = np.where(present, base[None, :], np.int8(-1)).astype(np.int8)
    both = np.any(swarm == 0, axis=1) & np.any(swarm == 1, axis=1)
    if both.sum() < 8:
        raise ReplayError(f"{raw.source}: fewer than 8 frames hold agents of both swarms")
    x_m[~present] = np.nan
    v_m[~present] = np.nan
    times = scales.times(grid - t0)
    report = {
        "sample_interval_s": h,
        "max_gap_s": gap_max,
        "smoothing_window_points": window,
        "grid_points": K,
        "frames_without_a_swarm": int((~both).sum()),
        "plane_normal": [float(c) for c in normal],
        "out_of_plane_rms_m": rms,
        "t0_s": float(t0),
        "agents": gaps,
    }
    return Trajectory(
        times=times[both],
        x=x_m[both],
        v=v_m[both],
        swarm=swarm[both],
        names=names,
        real=np.array([tr.real for tr in tracks]),
        report=report,
    )


def default_sample_interval(tracks: list[AgentTrack], kept: list[np.ndarray]) -> float:
    """The default resampling step (s): the median over agents of each agent's own interval.

    An agent's interval is its time span divided by the number of sampling intervals it covers,
    where a spacing of about n times the agent's median spacing counts as n intervals (lost
    samples and outages do not lengthen the step; jittered stamps average out). Lost samples
    that kept their time stamp (blank cells) count as samples.
    """
    per_agent = []
    for tr, k in zip(tracks, kept, strict=True):
        t = tr.t if np.all(np.isfinite(tr.t)) else tr.t[k]
        d = np.diff(t)
        d = d[d > 0]
        if d.size == 0:
            continue
        n = np.maximum(1.0, np.round(d / np.median(d)))
        per_agent.append(float(d.sum() / n.sum()))
    return float(np.median(per_agent))


def _linear(grid: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(grid, t, p[:, 0]), np.interp(grid, t, p[:, 1])], axis=-1)
