"""How the outcome maps colour a cell (``plots.outcome_map``, ``plots.replay_grid_map``), and the legend key
that says so.

A cell's colour is the blend of its replicas' outcomes: each outcome's RGB weighted by its fraction
over the replicas (scatter blue, mill red, flock green, bound purple, diverged grey). A cell whose
replicas all agree shows that outcome's colour; a mixed one a blend that is no outcome of its own
(half mill, half flock: brown), so the key shows one mixed cell of the map with its fractions. A
cell with no classified replica (not run in an unfinished store, or every flock unrelaxed) is light
grey. No matplotlib here (plots.py and plots_delay.py are the modules that import it): the key is
(colour, label) pairs that plots.py turns into legend patches. ``map_rows`` picks the angles the
outcome map shows: the analysis' small angles (theta <= ``small_theta_max``, as for lam_min).
"""

from __future__ import annotations

import numpy as np

from sweepengine.analysis.pipeline import SMALL_THETA
from sweepengine.outcomes import COUNTED, Outcome

RGB = {
    Outcome.SCATTER: (0.12, 0.47, 0.71),
    Outcome.MILL: (0.84, 0.15, 0.16),
    Outcome.FLOCK: (0.17, 0.63, 0.17),
    Outcome.BOUND: (0.58, 0.40, 0.74),
}
DIVERGED_GREY = (0.5, 0.5, 0.5)
NOT_RUN_GREY = (0.8, 0.8, 0.8)


def small_theta_bound(attrs: dict) -> float:
    """The small-angle bound (rad) of an analysis Dataset's ``attrs`` (``small_theta_max``, else
    ``pipeline.SMALL_THETA``): the theta over which lam_min_best is taken."""
    return float(attrs.get("small_theta_max", SMALL_THETA))


def map_rows(theta: np.ndarray, bound: float) -> tuple[np.ndarray, str]:
    """The indices of the theta [T] an outcome map shows, and the title's words for them: every theta
    <= ``bound`` (the analysis' small angles), else the smallest theta alone, said so."""
    theta = np.asarray(theta, dtype=float)
    rows = np.flatnonzero(theta <= bound)
    if len(rows):
        return rows, rf"small angles $\theta \leq {bound:g}$"
    k = int(np.argmin(theta))
    return np.array([k]), rf"the smallest angle $\theta = {theta[k]:.3g}$ (none $\leq {bound:g}$)"


def outcome_image(fractions: np.ndarray) -> np.ndarray:
    """RGB image [T, L, 3] of outcome fractions [T, L, kind] (``Outcome`` order): the blend of the outcomes'
    colours weighted by their fractions; light grey where a cell has no fraction (NaN)."""
    fr = np.asarray(fractions, dtype=float)
    img = np.zeros(fr.shape[:2] + (3,))
    for o, rgb in RGB.items():
        img += fr[..., int(o), None] * np.array(rgb)
    img += np.nan_to_num(fr[..., int(Outcome.DIVERGED), None]) * DIVERGED_GREY[0]
    return np.where(np.isnan(img), np.array(NOT_RUN_GREY), img)


def mix_text(f: np.ndarray) -> str:
    """'50 % mill + 50 % flock': a cell's outcome fractions f [kind], largest first."""
    parts = sorted(((f[int(o)], o.name.lower()) for o in COUNTED if f[int(o)] > 0), reverse=True)
    return " + ".join(f"{100 * v:.0f} % {name}" for v, name in parts)


def outcome_key(fractions: np.ndarray, prefix: str = "", every: bool = False) -> list[tuple[tuple, str]]:
    """(colour, label) legend entries for ``outcome_image(fractions)``, only what the map shows: the
    colours of the outcomes some cell has (all four with ``every``), diverged grey, a mixed cell (the
    map's first, its colour and fractions), light grey."""
    fr = np.asarray(fractions, dtype=float)
    counted = fr[..., [int(o) for o in COUNTED]]
    key = [(RGB[o], f"{prefix}{o.name.lower()}") for o in RGB if every or np.nan_to_num(fr[..., int(o)]).any()]
    if np.nan_to_num(fr[..., int(Outcome.DIVERGED)]).any():
        key.append((DIVERGED_GREY, f"{prefix}diverged"))
    mixed = np.argwhere((counted > 0).sum(-1) > 1)  # two outcomes or more among the replicas
    if len(mixed):
        i, j = mixed[0]
        colour = tuple(outcome_image(fr[i : i + 1, j : j + 1])[0, 0])
        key.append((colour, f"{prefix}mixed cell: colours blended by\noutcome fraction, e.g. {mix_text(fr[i, j])}"))
    if np.isnan(counted).any():
        key.append((NOT_RUN_GREY, f"{prefix}not run (no classified replica)"))
    return key
