"""The approach phase of a recorded collision: the frames before the two swarms interact.

docs/physics.md §2 and §6. The collision angle theta and the approach headings must come from the
swarms' free flight, not from a fixed fraction of the record (which, for a long recording, reaches
past the collision). The approach window starts at the first frame where both swarms fly: their
centre-of-mass speeds are at least ``FLYING`` = 0.9 of their typical speed before contact (the
90th percentile over the frames before the interaction range is reached), so that a hover or a
take-off at the start of a log is skipped. It ends at the first frame where either

* the **inter-swarm distance** (the smallest distance between an agent of A and one of B) comes
  within the **interaction range** ``interaction_range``: the distance at which the other swarm's
  total Morse attraction, lam N_other e^{-r} (the repulsion, of range l < 1, is negligible there),
  has fallen to ``EPSILON`` = 5 % of the self-propulsion scale alpha v (v = sqrt(alpha/beta)),
  i.e. r_int = ln(lam N_other / (EPSILON alpha v)), at least ``MIN_RANGE``; or
* the **first sign of deflection**: a swarm's centre-of-mass heading turns by more than
  ``DEFLECTION`` = 0.05 rad from its heading over the window's first ``REFERENCE_FRAMES`` frames,
  or its centre-of-mass speed departs from its typical speed by more than ``SPEED_CHANGE`` = 15 %
  (the attraction speeds up swarms approaching head-on before it turns them).

theta = |wrap(phi_B - phi_A - pi)| from the mean centre-of-mass velocities over that window
(geometry convention, docs/physics.md §2). A log whose first frame is already within the
interaction range (or deflected) *starts mid-collision*: the window is then its first
``REFERENCE_FRAMES`` frames of flight and the report says that theta and the alignment are
unreliable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sweepengine.features import INDEX

EPSILON = 0.05
MIN_RANGE = 2.0
DEFLECTION = 0.05  # rad
SPEED_CHANGE = 0.15
FLYING = 0.9
REFERENCE_FRAMES = 3


@dataclass(frozen=True)
class ApproachWindow:
    """Frames [start, stop) of the approach; times in model units; why it ended."""

    start: int
    stop: int
    t_start: float
    t_end: float
    ended_by: str  # "interaction range", "deflection", "end of log", "starts mid-collision"
    interaction_range: float | None
    distance_at_start: float | None
    mid_collision: bool

    @property
    def frames(self) -> int:
        return self.stop - self.start

    def as_dict(self) -> dict:
        """JSON-ready description (the report's ``approach``)."""
        return asdict(self) | {"frames": self.frames}


def interaction_range(lam: float, n_other: int, alpha: float, beta: float) -> float:
    """r_int = ln(lam N_other / (EPSILON alpha v)), v = sqrt(alpha/beta), at least MIN_RANGE (model units)."""
    v = np.sqrt(alpha / beta) if alpha > 0 and beta > 0 else 0.0
    if lam <= 0 or n_other < 1 or alpha * v <= 0:
        return MIN_RANGE
    return float(max(MIN_RANGE, np.log(lam * n_other / (EPSILON * alpha * v))))


def inter_swarm_distance(x: np.ndarray, swarm: np.ndarray) -> np.ndarray:
    """Smallest A-B agent distance per frame [K] (x [K, M, 2], swarm [K, M]; absent agents ignored)."""
    out = np.empty(len(x))
    for k0 in range(0, len(x), 256):  # chunks keep [k, M, M] small
        xs, ss = x[k0 : k0 + 256], swarm[k0 : k0 + 256]
        ok = np.all(np.isfinite(xs), axis=-1)
        a, b = (ss == 0) & ok, (ss == 1) & ok
        d = np.linalg.norm(xs[:, :, None, :] - xs[:, None, :, :], axis=-1)
        out[k0 : k0 + 256] = np.where(a[:, :, None] & b[:, None, :], d, np.inf).min(axis=(1, 2))
    return out


def _heading_change(vel: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|angle| (rad) between each velocity [K, 2] and the reference [2]."""
    ang = np.arctan2(vel[:, 1], vel[:, 0]) - np.arctan2(ref[1], ref[0])
    return np.abs(np.angle(np.exp(1j * ang)))


def approach_window(times: np.ndarray, series: np.ndarray, distance: np.ndarray | None = None,
                    r_int: float | None = None) -> ApproachWindow:  # fmt: skip
    """The approach window of a feature record series [K, F] at times [K] (see module docstring).

    ``distance`` [K]: the inter-swarm distance per frame and ``r_int`` the interaction range;
    without them only the deflection criterion is used, with the first frames' speed as the
    typical one.
    """
    K = len(times)
    close = np.zeros(K, dtype=bool) if distance is None or r_int is None else np.asarray(distance) < r_int
    contact = int(np.argmax(close)) if close.any() else K
    vels = [series[:, [INDEX[f"vel_{s}_x"], INDEX[f"vel_{s}_y"]]] for s in "ab"]
    speeds = [np.linalg.norm(v, axis=-1) for v in vels]
    with np.errstate(invalid="ignore"):
        if close.size and distance is not None and r_int is not None:
            typical = [float(np.nanpercentile(sp[: max(contact, 1)], 90)) for sp in speeds]
        else:  # no distances: no contact frame to bound the free flight; the first frames are the reference
            typical = [float(np.nanmean(sp[:REFERENCE_FRAMES])) for sp in speeds]
        flying = np.all([sp >= FLYING * ty for sp, ty in zip(speeds, typical, strict=True)], axis=0)
    start = int(np.argmax(flying[:contact])) if flying[:contact].any() else 0  # skip a hover / take-off
    n_ref = min(REFERENCE_FRAMES, K - start)
    deflected = np.zeros(K, dtype=bool)
    for vel, sp, ty in zip(vels, speeds, typical, strict=True):
        turn = _heading_change(vel, np.nanmean(vel[start : start + n_ref], axis=0))
        with np.errstate(invalid="ignore", divide="ignore"):
            deflected |= (turn > DEFLECTION) | (np.abs(sp / ty - 1.0) > SPEED_CHANGE) | ~np.isfinite(turn)
    d0 = float(distance[start]) if distance is not None and np.isfinite(distance[start]) else None
    if close[start] or deflected[start : start + n_ref].any():
        stop, why, mid = start + n_ref, "starts mid-collision", True
    else:
        hits = np.flatnonzero((close | deflected)[start:]) + start
        if hits.size == 0:
            stop, why = K, "end of log"
        else:
            stop = int(hits[0])
            why = "interaction range" if close[stop] else "deflection"
        mid = False
    stop = min(max(stop, start + 2), K)
    return ApproachWindow(start, stop, float(times[start]), float(times[stop - 1]), why, r_int, d0, mid)


def theta_from_window(series: np.ndarray, window: ApproachWindow) -> float:
    """Collision angle (rad, >= 0) from the mean centre-of-mass velocities over the window.

    Geometry convention (docs/physics.md §2): B heads along -(cos theta, sin theta) in the frame
    where A heads along +x, so theta = |wrap(phi_B - phi_A - pi)|.
    """
    w = series[window.start : window.stop]
    va = np.nanmean(w[:, [INDEX["vel_a_x"], INDEX["vel_a_y"]]], axis=0)
    vb = np.nanmean(w[:, [INDEX["vel_b_x"], INDEX["vel_b_y"]]], axis=0)
    d = np.arctan2(vb[1], vb[0]) - np.arctan2(va[1], va[0]) - np.pi
    return float(abs(np.angle(np.exp(1j * d))))


def heading_a(series: np.ndarray, window: ApproachWindow) -> float:
    """Swarm A's mean heading (rad) over the approach window (``compare.align_tracks`` rotates by it)."""
    va = np.nanmean(series[window.start : window.stop, [INDEX["vel_a_x"], INDEX["vel_a_y"]]], axis=0)
    return float(np.arctan2(va[1], va[0]))
