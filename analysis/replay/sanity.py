"""Unit and scale sanity of a replayed log, in model units (docs/physics.md §1, §6).

A log whose units are declared wrongly (a metre log declared as mm, a seconds log declared as ms)
still replays, with every length or speed 1000x off. Two measured scales are compared with the
model's, both in model units (lengths in l_a, time in tau):

* the free-flight speed (mean agent speed over the approach window) with v = sqrt(alpha/beta);
* the nearest-neighbour spacing within a swarm over the approach window with the model's
  equilibrium spacing ``equilibrium_spacing(C, l, N)``: the median nearest-neighbour distance of
  a relaxed flock of N agents (the minimum of sum_{i<j} U(r_ij), U = C e^{-r/l} - e^{-r};
  lam only scales the force, so it does not move the minimum). This is the one place the
  replay computes it.

A ratio beyond ``FACTOR`` (either way) is a warning that names the likely mistake: lengths off
with speeds off by about as much is a length unit (or params.l_a); speeds off with the spacing
right is a time unit (or params.alpha / beta / replay.tau). The unit that would bring the ratio
nearest 1 is suggested.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.optimize import minimize

from sweepengine.analysis.replay.sidecar import LENGTH_UNITS, TIME_UNITS

#: measured / model ratio beyond which (either way) a scale is flagged
FACTOR = 3.0


def pair_equilibrium(C: float, l: float) -> float | None:  # noqa: E741
    """Distance of the pair potential's minimum, ln(C/l) / (1/l - 1); None when U has no minimum."""
    if not (0 < l < 1 and C > l):
        return None
    return math.log(C / l) / (1.0 / l - 1.0)


def _energy(flat: np.ndarray, C: float, l: float) -> tuple[float, np.ndarray]:  # noqa: E741
    x = flat.reshape(-1, 2)
    d = x[:, None, :] - x[None, :, :]
    r = np.sqrt(np.sum(d * d, axis=-1))
    np.fill_diagonal(r, 1.0)
    u = C * np.exp(-r / l) - np.exp(-r)
    du = -C / l * np.exp(-r / l) + np.exp(-r)
    np.fill_diagonal(u, 0.0)
    np.fill_diagonal(du, 0.0)
    grad = np.sum((du / r)[:, :, None] * d, axis=1)
    return 0.5 * float(u.sum()), grad.ravel()


def _nn_spacing(x: np.ndarray) -> float:
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


@functools.lru_cache(maxsize=64)
def equilibrium_spacing(C: float, l: float, N: int) -> float | None:  # noqa: E741
    """Median nearest-neighbour distance of a relaxed flock of N agents (model units), or None.

    The flock is relaxed from a triangular lattice of the pair equilibrium spacing by L-BFGS
    minimisation of the Morse energy (docs/physics.md §1); N = 1 or a potential without a minimum
    gives None.
    """
    r_e = pair_equilibrium(C, l)
    if r_e is None or N < 2:
        return None
    side = int(math.ceil(math.sqrt(N))) + 2
    i, j = np.meshgrid(np.arange(-side, side + 1), np.arange(-side, side + 1), indexing="ij")
    lattice = np.stack([i + 0.5 * j, j * math.sqrt(3) / 2], axis=-1).reshape(-1, 2) * r_e
    start = lattice[np.argsort(np.linalg.norm(lattice - [0.01, 0.02], axis=1), kind="stable")[:N]]
    res = minimize(_energy, start.ravel(), args=(C, l), jac=True, method="L-BFGS-B", options={"maxiter": 5000})
    return _nn_spacing(res.x.reshape(-1, 2))


def measured_spacing(x: np.ndarray, swarm: np.ndarray) -> float | None:
    """Median over frames and agents of the distance to the nearest present agent of the same swarm."""
    out = []
    for k in range(len(x)):
        for s in (0, 1):
            p = x[k][(swarm[k] == s) & np.all(np.isfinite(x[k]), axis=-1)]
            if len(p) >= 2:
                d = np.linalg.norm(p[:, None] - p[None], axis=-1)
                np.fill_diagonal(d, np.inf)
                out.append(d.min(axis=1))
    return float(np.median(np.concatenate(out))) if out else None


def _suggest(units: dict[str, float], declared: str, true_scale: float) -> str | None:
    """The unit whose scale is nearest (in log) to ``true_scale``, if it is not the declared one."""
    best = min(units, key=lambda u: abs(math.log(units[u] / true_scale)))
    if best == declared or abs(math.log(units[best] / true_scale)) > math.log(FACTOR):
        return None
    return best


def _times(r: float) -> str:
    """'1000× too small': the factor to two significant digits."""
    f = r if r > 1 else 1 / r
    return f"{float(f'{f:.2g}'):g}× too {'large' if r > 1 else 'small'}"


def unit_check(
    speed: float | None,
    spacing: float | None,
    model_speed: float,
    model_spacing: float | None,
    length_unit: str,
    time_unit: str,
    log_format: str = "long_csv",
) -> tuple[dict, list[str]]:
    """The scale comparison (report's ``unit_check``) and the warnings it raises (see module docstring).

    For a Vicon export the lengths' unit is its units row and the time its frame rate, which the
    warning names instead of the sidecar keys.
    """
    vicon = log_format == "vicon_csv"
    rv = speed / model_speed if speed and model_speed > 0 else None
    rd = spacing / model_spacing if spacing and model_spacing else None
    report = {
        "factor": FACTOR,
        "free_flight_speed": speed,
        "model_speed": model_speed,
        "speed_ratio": rv,
        "nn_spacing": spacing,
        "model_spacing": model_spacing,
        "spacing_ratio": rd,
    }
    off_v = rv is not None and not (1 / FACTOR <= rv <= FACTOR)
    off_d = rd is not None and not (1 / FACTOR <= rd <= FACTOR)
    warnings = []
    what = (
        f"free-flight speed {speed:.3g} vs sqrt(alpha/beta) = {model_speed:.3g}" if rv is not None else "speed unknown"
    )
    what += f", nearest-neighbour spacing {spacing:.3g} vs the model's {model_spacing:.3g}" if rd is not None else ""
    if off_d and (rv is None or abs(math.log(rv / rd)) <= math.log(FACTOR)):
        unit = _suggest(LENGTH_UNITS, length_unit, LENGTH_UNITS[length_unit] / rd)
        hint = f" (the data look like '{unit}')" if unit else ""
        key = "the Vicon units row" if vicon else f"log.length_unit '{length_unit}'"
        hint = "" if vicon else hint
        warnings.append(f"lengths look {_times(rd)} ({what}, model units): is {key} right{hint}? (or params.l_a)")
    elif off_v and not off_d:
        unit = _suggest(TIME_UNITS, time_unit, TIME_UNITS[time_unit] * rv)
        hint = f" (the data look like '{unit}')" if unit else ""
        key = "the Vicon frame rate" if vicon else f"log.time_unit '{time_unit}'"
        hint = "" if vicon else hint
        warnings.append(
            f"speeds look {_times(rv)} with the spacing right ({what}, model units): is {key} right{hint}? "
            "(or params.alpha, params.beta, replay.tau)"
        )
    elif off_v or off_d:
        warnings.append(f"speed and spacing are both off, by different factors ({what}, model units): check the units "
                        "and params (l_a, alpha, beta)")  # fmt: skip
    report["ok"] = not warnings
    return report, warnings
