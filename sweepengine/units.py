"""Dimensional <-> dimensionless parameters of the swarm model (docs/physics.md §1, §6).

Experiments (Crazyflie swarms with virtual agents, docs/physics.md §6) write the model in SI units,

    r_i'' = (a_i - b |r_i'|^2) r_i' - k_i sum_{j != i} grad_{r_i} U(|r_j - r_i|),
    U(r)  = c_r exp(-r / l_r) - c_a exp(-r / l_a),

with positions in metres, time in seconds, a (1/s), b (s/m^2), and the coupling k times the energy
c_a in m^2/s^2 (unit mass). The engine integrates the dimensionless model of Hindes et al.
(Phys. Rev. E 103, 062602, 2021), ``U = C e^{-r/l} - e^{-r}``. Derivation: measure lengths in units
of l_a, energies in units of c_a and time in units of a free time scale tau,

    r = l_a r~,   t = tau t~,   so   r' = (l_a / tau) r~',   r'' = (l_a / tau^2) r~'',
    U(r) = c_a U~(r~)  with  U~(r~) = C e^{-r~/l} - e^{-r~},  C = c_r / c_a,  l = l_r / l_a,
    grad_r = (1 / l_a) grad_r~.

Substituting and multiplying by tau^2 / l_a:

    r~'' = (a tau - b l_a^2 / tau |r~'|^2) r~' - (k c_a tau^2 / l_a^2) sum_j grad_r~ U~,

hence

    alpha = a tau,   beta = b l_a^2 / tau,   lam = k c_a tau^2 / l_a^2,
    t~ = t / tau,    x~ = x / l_a,           v~ = v tau / l_a.

The flock speed transforms as a velocity, sqrt(alpha/beta) = (tau / l_a) sqrt(a/b). tau is a free
choice (the dimensionless model has one redundant parameter); the default tau = 1/a sets alpha = 1,
the paper's convention. The tau-free combinations ``alpha * beta = a b l_a^2`` and
``lam / alpha^2 = k c_a / (a l_a)^2`` are what a dimensionless grid must match (``invariants``).
Pure NumPy, core layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = [
    "DimensionalParameters",
    "DimensionlessParameters",
    "Scales",
    "to_dimensionless",
    "to_dimensional",
    "invariants",
]


def _check_positive(obj, allow_none: tuple[str, ...] = (), allow_zero: tuple[str, ...] = ()) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        if value is None and f.name in allow_none:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{f.name} must be a finite number, got {value!r}")
        if value < 0 or (value == 0 and f.name not in allow_zero):
            raise ValueError(f"{f.name} must be {'>= 0' if f.name in allow_zero else '> 0'}, got {value!r}")


@dataclass(frozen=True)
class DimensionalParameters:
    """Experiment's parameters in SI units (unit mass).

    c_r, c_a: repulsion and attraction energies (m^2/s^2); l_r, l_a: their lengths (m);
    alpha: self-propulsion a (1/s); beta: friction b (s/m^2); lam: coupling k (dimensionless when
    c_a is an energy per unit mass). alpha_b, lam_b: swarm B's values when they differ (None: same).
    """

    c_r: float
    l_r: float
    c_a: float
    l_a: float
    alpha: float
    beta: float
    lam: float
    alpha_b: float | None = None
    lam_b: float | None = None

    def __post_init__(self) -> None:
        _check_positive(self, allow_none=("alpha_b", "lam_b"), allow_zero=("alpha", "lam", "alpha_b", "lam_b"))


@dataclass(frozen=True)
class DimensionlessParameters:
    """The engine's parameters: C, l (Morse), alpha, beta, lam (and swarm B's alpha_b, lam_b)."""

    C: float
    l: float  # noqa: E741 - the paper's name for the repulsion length
    alpha: float
    beta: float
    lam: float
    alpha_b: float
    lam_b: float

    def __post_init__(self) -> None:
        _check_positive(self, allow_zero=("alpha", "lam", "alpha_b", "lam_b"))


@dataclass(frozen=True)
class Scales:
    """Units of the dimensionless model in SI: length l_a (m), time tau (s), energy c_a (m^2/s^2)."""

    length: float
    time: float
    energy: float = 1.0

    def __post_init__(self) -> None:
        _check_positive(self)

    @property
    def velocity(self) -> float:
        """Velocity unit l_a / tau (m/s)."""
        return self.length / self.time

    def positions(self, x_m: np.ndarray) -> np.ndarray:
        """Positions (m) -> model lengths: x~ = x / l_a."""
        return np.asarray(x_m, dtype=np.float64) / self.length

    def times(self, t_s: np.ndarray) -> np.ndarray:
        """Times (s) -> model time: t~ = t / tau."""
        return np.asarray(t_s, dtype=np.float64) / self.time

    def velocities(self, v_ms: np.ndarray) -> np.ndarray:
        """Velocities (m/s) -> model velocities: v~ = v tau / l_a."""
        return np.asarray(v_ms, dtype=np.float64) / self.velocity


def to_dimensionless(p: DimensionalParameters, tau: float | None = None) -> tuple[DimensionlessParameters, Scales]:
    """Model parameters and scales of an experiment; tau (s) defaults to 1/a (alpha = 1)."""
    if tau is None:
        if p.alpha <= 0:
            raise ValueError("tau must be given when alpha = 0 (the default tau = 1/alpha is undefined)")
        tau = 1.0 / p.alpha
    scales = Scales(length=p.l_a, time=tau, energy=p.c_a)
    alpha_b = p.alpha if p.alpha_b is None else p.alpha_b
    lam_b = p.lam if p.lam_b is None else p.lam_b
    k = p.c_a * tau**2 / p.l_a**2
    q = DimensionlessParameters(
        C=p.c_r / p.c_a,
        l=p.l_r / p.l_a,
        alpha=p.alpha * tau,
        beta=p.beta * p.l_a**2 / tau,
        lam=p.lam * k,
        alpha_b=alpha_b * tau,
        lam_b=lam_b * k,
    )
    return q, scales


def to_dimensional(q: DimensionlessParameters, scales: Scales) -> DimensionalParameters:
    """Inverse of ``to_dimensionless`` for given scales (l_a, tau, c_a)."""
    L, tau, E = scales.length, scales.time, scales.energy
    k = E * tau**2 / L**2
    return DimensionalParameters(
        c_r=q.C * E,
        l_r=q.l * L,
        c_a=E,
        l_a=L,
        alpha=q.alpha / tau,
        beta=q.beta * tau / L**2,
        lam=q.lam / k,
        alpha_b=q.alpha_b / tau,
        lam_b=q.lam_b / k,
    )


def invariants(q: DimensionlessParameters) -> dict[str, float]:
    """tau-independent combinations: alpha*beta, lam/alpha^2 (swarm A), C, l."""
    out = {"alpha_beta": q.alpha * q.beta, "C": q.C, "l": q.l}
    out["lam_over_alpha2"] = q.lam / q.alpha**2 if q.alpha > 0 else math.inf
    return out
