"""What a collision ended as, as stored (int8 codes), and the one rule that makes lam_min of them.

The classifier that decides a collision's outcome is ``sweepengine.analysis.classify`` (docs/physics.md
§3, its thresholds §8); the codes and the counting rule live here, below it, because the core's
lam_min search (``sweepengine.search``) needs them without importing the analysis layer. The grid
analysis (``analysis/pipeline.py``), the search and the benchmarks all count with
``lam_min_counts``: lam_min is where the mill fraction over the counted replicas first reaches 1/2.
"""

from __future__ import annotations

import enum

import numpy as np

__all__ = ["COUNTED", "Outcome", "lam_min_counts"]


class Outcome(enum.IntEnum):
    """Per-cell outcome code (stored as int8)."""

    SCATTER = 0
    MILL = 1
    FLOCK = 2
    DIVERGED = 3
    BOUND = 4
    UNRELAXED = 5

    @property
    def description(self) -> str:
        return _DESCRIPTIONS[self]

    @property
    def colour(self) -> str:
        """The paper's colour convention (scatter blue, mill red, flock green); ours for the rest."""
        return _COLOURS[self]


_DESCRIPTIONS = {
    Outcome.SCATTER: "scatter: the two swarms fly apart after the collision (separation grows)",
    Outcome.MILL: "mill: the swarms are merged, settled and rotate about their common centre of mass (low P)",
    Outcome.FLOCK: "flock: the swarms merge into one translating flock (polarization near 1)",
    Outcome.DIVERGED: "diverged: NaN/Inf or a speed above the limit at some save point; never classified",
    Outcome.BOUND: "bound, unsettled: still orbiting at large separation, drifting or approaching; not a mill",
    Outcome.UNRELAXED: "unrelaxed: a relaxed flock kept a residual force above tolerance; left out",
}
_COLOURS = {
    Outcome.SCATTER: "tab:blue",
    Outcome.MILL: "tab:red",
    Outcome.FLOCK: "tab:green",
    Outcome.DIVERGED: "0.5",
    Outcome.BOUND: "tab:purple",
    Outcome.UNRELAXED: "0.8",
}
#: outcomes that count as classified replicas (fractions and lam_min are over these and DIVERGED)
COUNTED = (Outcome.SCATTER, Outcome.MILL, Outcome.FLOCK, Outcome.BOUND, Outcome.DIVERGED)


def lam_min_counts(outcome: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mills, counted) of stored outcome codes, bool arrays of ``outcome``'s shape.

    A replica is counted unless its flocks were unrelaxed (UNRELAXED: left out of every fraction);
    it counts as a success only if it mills. Diverged, scattered, flocking and bound-but-unsettled
    replicas count and fail, so an orbit that has not settled by T never lowers lam_min.
    """
    oc = np.asarray(outcome)
    return oc == int(Outcome.MILL), np.isin(oc, [int(o) for o in COUNTED])
