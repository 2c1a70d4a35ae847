"""Constant-density theory of the mill threshold lam_min (docs/physics.md §4).

After a collision the two swarms orbit each other as rigid bodies of constant density; each centre
of mass R_k then obeys

    R_k'' = (alpha_k - beta |R_k'|^2) R_k' - lam N_other grad_{R_k} V(|R_1 - R_2|),
    V(d)  = < U(|d e + y - x|) >,   U(r) = C e^{-r/l} - e^{-r},

with x, y uniform in disks of radii R_1, R_2 (``disk_potential``) or over the relaxed flocks'
actual positions (``flock_potential``, averaged over the flocks' relative orientation). A
symmetric circular orbit needs |R_k'| = v = sqrt(alpha/beta) and v^2 = lam N h(d) with
h(d) = (d/2) V'(d), so cycles exist only for lam >= lam_min = v^2 / (N max_d h) (a saddle node of
a stable, inner, and an unstable, outer, cycle) and the orbit radius at lam_min is d*/2
(``symmetric_threshold``). For unequal swarms (N_1 != N_2, alpha_1 != alpha_2) the two equations
are integrated numerically for a batch of initial orbits and lam is bisected for the smallest
value with a bound rotating orbit (``asymmetric_threshold``).

Our choice (stated in docs/physics.md §4): the disk radius of a relaxed flock is the radius of the
uniform disk with the same mean squared distance from the centre, R = sqrt(2 <|x - com|^2>)
(``equivalent_radius`` = ``sweepengine.features.flock_radius``, the radius the engine records for
every flock it relaxed), and the density is N / (pi R^2). There is no nominal radius: the caller
passes the radius (or shape) of the flocks that were actually simulated. Pure NumPy.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from sweepengine.features import flock_radius

_S_NODES, _S_WEIGHTS = np.polynomial.legendre.leggauss(48)
_N_PHI = 96


def morse_with_derivative(r: np.ndarray, C: float, l: float) -> tuple[np.ndarray, np.ndarray]:
    """U(r) = C e^{-r/l} - e^{-r} (energy per pair, lengths in units of the attraction length) and
    U'(r) = -(C/l) e^{-r/l} + e^{-r}, from one evaluation of the two exponentials."""
    repulsion, attraction = np.exp(-r / l), np.exp(-r)
    return C * repulsion - attraction, -(C / l) * repulsion + attraction


def morse(r: np.ndarray, C: float, l: float) -> np.ndarray:
    """U(r) of ``morse_with_derivative``."""
    return morse_with_derivative(r, C, l)[0]


def morse_derivative(r: np.ndarray, C: float, l: float) -> np.ndarray:
    """U'(r) of ``morse_with_derivative``."""
    return morse_with_derivative(r, C, l)[1]


def disk_overlap(s: np.ndarray, r1: float, r2: float) -> np.ndarray:
    """Area of the intersection of two disks of radii r1, r2 whose centres are s apart."""
    s = np.asarray(s, dtype=np.float64)
    small, big = min(r1, r2), max(r1, r2)
    out = np.where(s <= big - small, np.pi * small**2, 0.0)
    lens = (s > big - small) & (s < big + small)
    ss = np.where(lens, s, big)
    with np.errstate(invalid="ignore"):
        a1 = r1**2 * np.arccos(np.clip((ss**2 + r1**2 - r2**2) / (2 * ss * r1), -1, 1))
        a2 = r2**2 * np.arccos(np.clip((ss**2 + r2**2 - r1**2) / (2 * ss * r2), -1, 1))
        k = 0.5 * np.sqrt(np.maximum((-ss + r1 + r2) * (ss + r1 - r2) * (ss - r1 + r2) * (ss + r1 + r2), 0))
    return np.where(lens, a1 + a2 - k, out)


@functools.lru_cache(maxsize=64)  # a threshold's maximiser asks for the same disks ~155 times
def _offsets(r1: float, r2: float) -> tuple[np.ndarray, np.ndarray]:
    """``_offset_rule`` of disks of radii r1, r2, kept per pair of radii (read-only arrays)."""
    z, w = _offset_rule(float(r1), float(r2))
    z.flags.writeable = w.flags.writeable = False
    return z, w


def _offset_rule(r1: float, r2: float) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature nodes z [Q, 2] and weights [Q] of the density of y - x (x, y uniform in the disks)."""
    if r1 <= 0 and r2 <= 0:
        return np.zeros((1, 2)), np.ones(1)
    smax = r1 + r2
    s = 0.5 * smax * (_S_NODES + 1)
    ws = 0.5 * smax * _S_WEIGHTS
    if min(r1, r2) <= 0:
        density = np.where(s < smax, 1.0 / (np.pi * smax**2), 0.0)
    else:
        density = disk_overlap(s, r1, r2) / (np.pi * r1**2 * np.pi * r2**2)
    # the midpoint rule's nodes in (0, pi) only, at twice the weight: its nodes phi and 2 pi - phi
    # give the same |d e + z| and (d + z_x) / r, so this is the whole rule at half the cost
    phi = (np.arange(_N_PHI // 2) + 0.5) * 2 * np.pi / _N_PHI
    z = np.stack([s[:, None] * np.cos(phi), s[:, None] * np.sin(phi)], -1).reshape(-1, 2)
    w = (ws * density * s)[:, None] * np.full(_N_PHI // 2, 4 * np.pi / _N_PHI)
    w = w.reshape(-1)
    return z, w / w.sum()


def _average(d: np.ndarray, z: np.ndarray, w: np.ndarray, C: float, l: float) -> tuple[np.ndarray, np.ndarray]:
    """< U(|d e + z|) > and < U'(r) (d + z_x) / r > over offsets z [Q, 2] with weights w [Q]."""
    d = np.asarray(d, dtype=np.float64)
    flat = d.reshape(-1)
    value = np.empty_like(flat)
    slope = np.empty_like(flat)
    step = max(1, 2_000_000 // len(w))  # bound the [chunk, Q] temporaries
    for a in range(0, len(flat), step):
        dx = flat[a : a + step, None] + z[:, 0]
        dy = np.broadcast_to(z[:, 1], dx.shape)
        r = np.hypot(dx, dy)
        u, du = morse_with_derivative(r, C, l)
        value[a : a + step] = np.sum(w * u, axis=-1)
        cos = np.where(r > 0, dx / np.where(r > 0, r, 1.0), 0.0)
        slope[a : a + step] = np.sum(w * du * cos, axis=-1)
    return value.reshape(d.shape), slope.reshape(d.shape)


def disk_potential(d: np.ndarray, C: float, l: float, R1: float, R2: float | None = None) -> np.ndarray:
    """V(d) [...] between uniform disks of radii R1, R2 (default R2 = R1) whose centres are d apart."""
    return _average(d, *_offsets(R1, R1 if R2 is None else R2), C, l)[0]


def disk_potential_derivative(d: np.ndarray, C: float, l: float, R1: float, R2: float | None = None) -> np.ndarray:
    """V'(d) [...] of ``disk_potential`` (differentiated under the average: < U'(r) (d + z_x)/r >)."""
    return _average(d, *_offsets(R1, R1 if R2 is None else R2), C, l)[1]


def flock_potential(
    d: np.ndarray, C: float, l: float, shape_1: np.ndarray, shape_2: np.ndarray, n_orient: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """V(d), V'(d) [...] between two flock shapes [n1, 2], [n2, 2] (any centring; centred here).

    V(d) = (n1 n2)^-1 sum_i sum_j U(|d e + y_j - x_i|), averaged over ``n_orient`` relative
    orientations of the shapes (the flocks turn as they orbit).
    """
    x = np.asarray(shape_1, dtype=np.float64)
    y = np.asarray(shape_2, dtype=np.float64)
    x = x[np.all(np.isfinite(x), -1)]
    y = y[np.all(np.isfinite(y), -1)]
    x = x - x.mean(0)
    y = y - y.mean(0)
    ang = np.arange(n_orient) * 2 * np.pi / n_orient
    rot = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1), np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
    yr = np.einsum("kab,jb->kja", rot, y)  # [n_orient, n2, 2]
    z = (yr[:, :, None, :] - x[None, None, :, :]).reshape(-1, 2)
    w = np.full(len(z), 1.0 / len(z))
    return _average(d, z, w, C, l)


def equivalent_radius(shape: np.ndarray) -> float:
    """Radius of the uniform disk with the flock's mean squared distance from its centre: sqrt(2 <r^2>)
    (``sweepengine.features.flock_radius`` of one shape [n, 2]; NaN rows ignored)."""
    return float(flock_radius(np.asarray(shape, dtype=np.float64)))


def disk_density(N: float, R: float) -> float:
    """Agents per unit area of the constant-density disk: N / (pi R^2)."""
    return float(N) / (np.pi * float(R) ** 2)


@dataclass(frozen=True)
class Threshold:
    """Result of the theory: lam_min (coupling), d_star (separation at max h, length), h_max
    (max_d (d/2) V'(d), energy), orbit_radius = d_star / 2 (largest excursion of a centre of mass)."""

    lam_min: float
    d_star: float
    h_max: float

    @property
    def orbit_radius(self) -> float:
        return 0.5 * self.d_star


def h_curve(d: np.ndarray, C: float, l: float, R: float) -> np.ndarray:
    """h(d) = (d/2) V'(d) for uniform disks of radius R."""
    d = np.asarray(d, dtype=np.float64)
    return 0.5 * d * disk_potential_derivative(d, C, l, R)


def _maximise(fn, lo: float = 1e-3, hi: float = 30.0, coarse: int = 120, xtol: float = 1e-7) -> tuple[float, float]:
    """(d*, h(d*)) of the largest of ``coarse`` grid values of h = ``fn`` on [lo, hi], refined by
    golden-section search between that point's grid neighbours to a bracket of ``xtol``: ~155
    evaluations of h, each a quadrature over ``_offsets``."""
    d = np.linspace(lo, hi, coarse)
    h = fn(d)
    k = int(np.argmax(h))
    a, b = float(d[max(k - 1, 0)]), float(d[min(k + 1, coarse - 1)])

    def h_at(x: float) -> float:
        return float(fn(np.array([x]))[0])

    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = b - g * (b - a), a + g * (b - a)
    h1, h2 = h_at(x1), h_at(x2)
    while b - a > xtol:
        if h1 >= h2:
            b, x2, h2 = x2, x1, h1
            x1 = b - g * (b - a)
            h1 = h_at(x1)
        else:
            a, x1, h1 = x1, x2, h2
            x2 = a + g * (b - a)
            h2 = h_at(x2)
    d_star, h_star = (x1, h1) if h1 >= h2 else (x2, h2)
    if h_star < h[k]:  # h peaks at an end of [lo, hi]: the grid's end point
        return float(d[k]), float(h[k])
    return d_star, h_star


def symmetric_threshold(
    N: float, alpha: float, beta: float, C: float, l: float, R: float | None = None, shape: np.ndarray | None = None
) -> Threshold:
    """lam_min = v^2 / (N max_d h(d)), v^2 = alpha/beta, for two equal swarms of N agents.

    The swarms are uniform disks of radius R (the relaxed flocks' ``equivalent_radius``) or, with
    ``shape`` [N, 2], copies of that relaxed flock. One of the two is required.
    """
    if shape is None and (R is None or not np.isfinite(R)):
        raise ValueError("symmetric_threshold needs the flock radius R or its shape (no nominal radius)")
    if shape is not None:

        def fn(d):
            return 0.5 * d * flock_potential(d, C, l, shape, shape)[1]

    else:
        radius = float(R)

        def fn(d):
            return h_curve(d, C, l, radius)

    d_star, h_max = _maximise(fn)
    if h_max <= 0:
        raise ValueError(f"h(d) has no positive maximum for C={C}, l={l}: no mill orbit exists")
    return Threshold(lam_min=float(alpha / beta / (N * h_max)), d_star=d_star, h_max=h_max)


def _rk4_orbits(state, lam, n1, n2, a1, a2, beta, slope_table, d_table, dt, n_steps):
    """Integrate the two centre-of-mass equations for a batch of states [B, 8]; returns separations
    [n_steps // 10 + 1, B] and accumulated rotation angle of R_1 - R_2 over the second half."""

    def rhs(s):
        r1, r2, u1, u2 = s[:, 0:2], s[:, 2:4], s[:, 4:6], s[:, 6:8]
        sep = r1 - r2
        d = np.hypot(sep[:, 0], sep[:, 1])
        vp = np.interp(d, d_table, slope_table)
        e = sep / np.maximum(d, 1e-12)[:, None]
        f1 = -(lam * n2 * vp)[:, None] * e
        f2 = (lam * n1 * vp)[:, None] * e
        g1 = (a1 - beta * np.sum(u1 * u1, -1))[:, None] * u1 + f1
        g2 = (a2 - beta * np.sum(u2 * u2, -1))[:, None] * u2 + f2
        return np.concatenate([u1, u2, g1, g2], -1)

    seps = []
    turn = np.zeros(state.shape[0])
    prev = np.arctan2(state[:, 1] - state[:, 3], state[:, 0] - state[:, 2])
    for k in range(n_steps):
        k1 = rhs(state)
        k2 = rhs(state + 0.5 * dt * k1)
        k3 = rhs(state + 0.5 * dt * k2)
        k4 = rhs(state + dt * k3)
        state = state + (dt / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
        if k % 10 == 0:
            sep = state[:, 0:2] - state[:, 2:4]
            seps.append(np.hypot(sep[:, 0], sep[:, 1]))
            ang = np.arctan2(sep[:, 1], sep[:, 0])
            if k >= n_steps // 2:
                turn += np.abs(np.angle(np.exp(1j * (ang - prev))))
            prev = ang
    return np.array(seps), turn


def asymmetric_threshold(
    N1: float,
    N2: float,
    alpha1: float,
    alpha2: float,
    beta: float,
    C: float,
    l: float,
    R1: float,
    R2: float,
    *,
    T: float = 400.0,
    dt: float = 0.2,
    rel_tol: float = 2e-3,
    n_trial: int = 10,
    require_rotation: bool = True,
) -> Threshold:
    """Smallest lam with a stable rotating orbit of two unequal swarms (refining a bracket of lam).

    Each round integrates ``n_trial`` values of lam spanning the bracket (initially 0.2..5 times
    the symmetric estimate), each with a batch of initial orbits (separations 0.3..1.6 d*_sym, velocities
    perpendicular at each swarm's own speed) is integrated for time T; lam admits a stable cycle
    when at least one stays bound (separation below 2 d*_sym + 2 over the second half) and, with
    ``require_rotation``, keeps turning (a rotating orbit, not a co-moving pair); the bracket shrinks to the first bound
    value until it is ``rel_tol`` wide. Returns lam_min, and d_star = the mean
    separation of the surviving orbit at the bracket's upper end.

    Seen here: for N_1 != N_2 the rotating orbits of these two equations decay into a co-moving
    pair at the zero of V' (net momentum N_1 R_1' + N_2 R_2' is not zero), so no rotating orbit is
    found; ``require_rotation=False`` then gives the smallest lam at which the swarms are captured
    (stay bound), which is what separates scatter from mill or flock in the simulations.
    """
    R1, R2 = float(R1), float(R2)
    if not (np.isfinite(R1) and np.isfinite(R2)):
        raise ValueError("asymmetric_threshold needs both flocks' radii R1, R2 (no nominal radius)")
    d_table = np.linspace(0.0, 60.0, 3001)
    slope_table = disk_potential_derivative(d_table, C, l, R1, R2)
    h_sym = 0.5 * d_table * slope_table
    k = int(np.argmax(h_sym))
    d_ref, h_ref = d_table[k], h_sym[k]
    if h_ref <= 0:
        raise ValueError(f"h(d) has no positive maximum for C={C}, l={l}: no mill orbit exists")
    v1, v2 = np.sqrt(alpha1 / beta), np.sqrt(alpha2 / beta)
    d0 = d_ref * np.linspace(0.3, 1.6, 14)
    w1 = N2 / (N1 + N2)
    state = np.zeros((len(d0), 8))
    state[:, 0] = -w1 * d0
    state[:, 2] = (1 - w1) * d0
    state[:, 5] = -v1
    state[:, 7] = v2
    n_steps = int(round(T / dt))
    cut = 2 * d_ref + 2.0

    def bound(lams: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per trial lam [L]: whether an orbit stays bound and turning, and its mean late separation."""
        lam_rows = np.repeat(lams, len(d0))
        seps, turn = _rk4_orbits(
            np.tile(state, (len(lams), 1)), lam_rows, N1, N2, alpha1, alpha2, beta, slope_table, d_table, dt, n_steps
        )
        late = seps[len(seps) // 2 :]
        ok = np.all(late < cut, axis=0) & np.all(np.isfinite(late), axis=0)
        if require_rotation:
            ok &= turn > 2 * np.pi
        ok = ok.reshape(len(lams), len(d0))
        mean_sep = np.where(ok, late.mean(0).reshape(ok.shape), np.nan)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return ok.any(1), np.nanmean(mean_sep, axis=1)

    v2_mean = 0.5 * (alpha1 + alpha2) / beta
    guess = v2_mean / (0.5 * (N1 + N2) * h_ref)
    lo, hi = 0.2 * guess, 5.0 * guess
    d_hi = np.nan
    while (hi - lo) > rel_tol * hi:
        lams = np.linspace(lo, hi, n_trial)
        ok, dist = bound(lams)
        if not ok[-1]:
            raise RuntimeError(f"no bound orbit even at lam={hi:.4g}")
        if ok[0]:
            raise RuntimeError(f"bound orbit already at lam={lo:.4g}; the bracket is too narrow")
        first = int(np.argmax(ok))
        lo, hi, d_hi = lams[first - 1], lams[first], dist[first]
    return Threshold(lam_min=float(hi), d_star=float(d_hi), h_max=float(h_ref))
