"""Collision geometry (docs/physics.md §2): where the two relaxed flocks start and how they move.

Swarm A's centre of mass starts at (-D/2, 0) heading +x; swarm B's at (D/2)(cos θ, sin θ) heading
at the origin. The paths cross at the origin; θ = 0 is head-on. Every agent of a swarm starts at
its swarm's flock speed v = sqrt(alpha/beta) (velocity consensus).
"""

from __future__ import annotations

import numpy as np

GEOMETRY_CONVENTION = (
    "swarm A: centre of mass at (-D/2, 0), velocity v_A (1, 0); "
    "swarm B: centre of mass at (D/2)(cos theta, sin theta), velocity -v_B (cos theta, sin theta); "
    "theta = 0 is head-on; v = sqrt(alpha/beta); agents of a swarm start in velocity consensus; "
    "flock shapes relaxed in isolation (overdamped Morse descent, velocities pinned)"
)


def place_swarms(
    shape_a: np.ndarray,
    shape_b: np.ndarray,
    n_a: np.ndarray,
    n_b: np.ndarray,
    theta: np.ndarray,
    D: np.ndarray,
    speed_a: np.ndarray,
    speed_b: np.ndarray,
    M: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Initial positions and velocities [S, M, 2] from centred flock shapes [S, ≥n, 2].

    Agents 0..n_a-1 are swarm A, n_a..n_a+n_b-1 swarm B, the remaining slots zero padding.
    """
    S = len(n_a)
    heading_b = np.stack([np.cos(theta), np.sin(theta)], axis=-1)  # [S, 2]
    start_a = np.stack([-D / 2, np.zeros(S)], axis=-1)
    start_b = (D / 2)[:, None] * heading_b
    v_a = np.stack([speed_a, np.zeros(S)], axis=-1)
    v_b = -speed_b[:, None] * heading_b
    if S and np.all(n_a == n_a[0]) and np.all(n_b == n_b[0]):  # one swarm size each (a search round): slices
        a, b = int(n_a[0]), int(n_b[0])
        x, v = np.zeros((S, M, 2)), np.zeros((S, M, 2))
        x[:, :a] = shape_a[:, :a] + start_a[:, None]
        x[:, a : a + b] = shape_b[:, :b] + start_b[:, None]
        v[:, :a] = v_a[:, None]
        v[:, a : a + b] = v_b[:, None]
        return x, v
    slot = np.arange(M)[None, :]
    in_a = slot < n_a[:, None]
    in_b = (slot >= n_a[:, None]) & (slot < (n_a + n_b)[:, None])
    # gather swarm B's shape so that its agent k sits in slot n_a + k
    idx_b = np.clip(slot - n_a[:, None], 0, shape_b.shape[1] - 1)
    body_b = np.take_along_axis(shape_b, idx_b[..., None], axis=1)
    body_a = np.zeros((S, M, 2))
    body_a[:, : min(M, shape_a.shape[1])] = shape_a[:, :M]
    x = np.where(in_a[..., None], body_a + start_a[:, None], 0.0)
    x = np.where(in_b[..., None], body_b + start_b[:, None], x)
    v = np.where(in_a[..., None], v_a[:, None], 0.0)
    v = np.where(in_b[..., None], v_b[:, None], v)
    return x, v


def overlapping_start(separation0: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Bool [S]: the two relaxed flocks overlap where they start, their centre distance at t = 0
    (the ``separation`` feature of record 0: D cos(theta/2)) below the sum of their equivalent disk
    radii [S, 2] (``features.flock_radius``). Such a system does not collide from apart: its
    swarms are mixed from the first step, whatever D was meant to do."""
    radius = np.asarray(radius, dtype=np.float64)
    return np.asarray(separation0, dtype=np.float64) < radius[..., 0] + radius[..., 1]


def overlap_warning(store: object, overlapping: int, written: int, what: str = "cells written") -> str:
    """The one-line warning for ``overlapping`` of ``written`` systems that started overlapping
    (``overlapping_start``); the grid runner and the search log it."""
    return (
        f"{store}: {overlapping} of the {written} {what} started with the two flocks overlapping "
        "(centre distance below the sum of their radii): no collision from apart there; raise [fixed].D"
    )
