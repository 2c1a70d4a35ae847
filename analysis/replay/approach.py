"""The approach phase of a recorded collision: the frames before the two swarms interact.

docs/physics.md §2 and §6. The collision angle theta and the approach headings must come from the
swarms' free flight, not from a fixed fraction of the record (which, for a long recording, reaches
past the collision). The approach window runs from the first frame of the trajectory to the
first frame where either

* the **inter-swarm distance** (the smallest distance between an agent of A and one of B) comes
  within the **interaction range** ``interaction_range``: the distance at which the other swarm's
  total Morse attraction, lam N_other e^{-r} (the repulsion, of range l < 1, is negligible there),
  has fallen to ``EPSILON`` = 5 % of the self-propulsion scale alpha v (v = sqrt(alpha/beta)),
  i.e. r_int = ln(lam N_other / (EPSILON alpha v)), at least ``MIN_RANGE``; or
* the **first sign of deflection**: a swarm's centre-of-mass heading turns by more than
  ``DEFLECTION`` (rad) from its heading over the window's first ``REFERENCE_FRAMES`` frames, or
  its centre-of-mass speed changes by more than ``SPEED_CHANGE`` (relative).

theta = |wrap(phi_B - phi_A - pi)| from the mean centre-of-mass velocities over that window
(geometry convention, docs/physics.md §2). A log whose first frame is already within the
interaction range (or deflected) *starts mid-collision*: the window is then the first
``REFERENCE_FRAMES`` frames and the report says that theta and the alignment are unreliable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sweepengine.features import INDEX

EPSILON = 0.05
MIN_RANGE = 2.0
DEFLECTION = 0.1  # rad
SPEED_CHANGE = 0.2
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


def _heading_change(vel: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ang = np.arctan2(vel[:, 1], vel[:, 0]) - np.arctan2(ref[1], ref[0])
    turn = np.abs(np.angle(np.exp(1j * ang)))
    speed = np.abs(np.linalg.norm(vel, axis=-1) / max(float(np.linalg.norm(ref)), 1e-12) - 1.0)
    return turn, speed


def approach_window(times: np.ndarray, series: np.ndarray, distance: np.ndarray | None = None,
                    r_int: float | None = None) -> ApproachWindow:  # fmt: skip
    """The approach window of a feature record series [K, F] at times [K] (see module docstring).

    ``distance`` [K]: the inter-swarm distance per frame and ``r_int`` the interaction range;
    without them only the deflection criterion is used.
    """
    K = len(times)
    n_ref = min(REFERENCE_FRAMES, K)
    va = series[:, [INDEX["vel_a_x"], INDEX["vel_a_y"]]]
    vb = series[:, [INDEX["vel_b_x"], INDEX["vel_b_y"]]]
    deflected = np.zeros(K, dtype=bool)
    for vel in (va, vb):
        turn, speed = _heading_change(vel, np.nanmean(vel[:n_ref], axis=0))
        deflected |= (turn > DEFLECTION) | (speed > SPEED_CHANGE) | ~np.isfinite(turn)
    close = np.zeros(K, dtype=bool) if distance is None or r_int is None else np.asarray(distance) < r_int
    d0 = float(distance[0]) if distance is not None and np.isfinite(distance[0]) else None
    if close[0] or deflected[:n_ref].any():
        stop, why, mid = n_ref, "starts mid-collision", True
    else:
        hits = np.flatnonzero(close | deflected)
        if hits.size == 0:
            stop, why = K, "end of log"
        else:
            stop = int(hits[0])
            why = "interaction range" if close[stop] else "deflection"
        mid = False
    stop = max(stop, min(2, K))
    return ApproachWindow(0, stop, float(times[0]), float(times[stop - 1]), why, r_int, d0, mid)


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
