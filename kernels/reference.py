"""NumPy reference of the batched two-swarm equations: the independent check for the Warp kernels.

Same model as ``kernels/collide.py`` (Hindes et al., Phys. Rev. E 103, 062602, 2021, eq. 1),
written with plain array algebra over the full [S, M, M] pair tensor, in float64 by default.
The potential is given in its dimensional form

    U(r) = c_r exp(-r / l_r) - c_a exp(-r / l_a)

so that the same code integrates the dimensionless model (c_r = C, l_r = l, c_a = l_a = 1) and
its dimensional twin. Shapes: positions and velocities [S, M, 2]; per-agent alpha, lam [S, M];
per-system beta, c_r, l_r, c_a, l_a [S]; ``mask`` [S, M] marks real agents (padding is False).
"""

from __future__ import annotations

import numpy as np


def morse_potential(r: np.ndarray, c_r, l_r, c_a=1.0, l_a=1.0) -> np.ndarray:
    """U(r) = c_r e^{-r/l_r} - c_a e^{-r/l_a} (energy units)."""
    return c_r * np.exp(-r / l_r) - c_a * np.exp(-r / l_a)


def morse_derivative(r: np.ndarray, c_r, l_r, c_a=1.0, l_a=1.0) -> np.ndarray:
    """U'(r) = -(c_r/l_r) e^{-r/l_r} + (c_a/l_a) e^{-r/l_a}."""
    return -(c_r / l_r) * np.exp(-r / l_r) + (c_a / l_a) * np.exp(-r / l_a)


def _per_system(a, S: int, dtype) -> np.ndarray:
    return np.broadcast_to(np.asarray(a, dtype=dtype), (S,))[:, None, None]


def interaction_forces(x: np.ndarray, mask: np.ndarray, c_r, l_r, c_a=1.0, l_a=1.0) -> np.ndarray:
    """Sum over j != i of -grad_{r_i} U(|r_j - r_i|) = U'(r) (r_j - r_i)/r, shape [S, M, 2]."""
    S = x.shape[0]
    d = x[:, None, :, :] - x[:, :, None, :]  # d[s, i, j] = r_j - r_i
    r = np.sqrt(np.sum(d * d, axis=-1))
    pair = mask[:, :, None] & mask[:, None, :] & ~np.eye(x.shape[1], dtype=bool)[None]
    r_safe = np.where(pair, r, 1.0)
    du = morse_derivative(r_safe, *(_per_system(p, S, x.dtype) for p in (c_r, l_r, c_a, l_a)))
    w = np.where(pair, du / r_safe, 0.0)
    return np.einsum("sij,sijk->sik", w, d)


def accelerations(x, v, alpha, lam, beta, mask, c_r, l_r, c_a=1.0, l_a=1.0) -> np.ndarray:
    """r'' = (alpha - beta |v|^2) v + lam * sum_j U'(r_ij) (r_j - r_i)/r_ij, shape [S, M, 2]."""
    S = x.shape[0]
    b = _per_system(beta, S, x.dtype)[..., 0]
    speed2 = np.sum(v * v, axis=-1)
    prop = ((alpha - b * speed2) * mask)[..., None] * v
    return prop + (lam * mask)[..., None] * interaction_forces(x, mask, c_r, l_r, c_a, l_a)


def rk4_step(x, v, dt, alpha, lam, beta, mask, c_r, l_r, c_a=1.0, l_a=1.0):
    """One classical RK4 step of the second-order system (x, v)."""
    args = (alpha, lam, beta, mask, c_r, l_r, c_a, l_a)
    k1x, k1v = v, accelerations(x, v, *args)
    k2x, k2v = v + 0.5 * dt * k1v, accelerations(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, *args)
    k3x, k3v = v + 0.5 * dt * k2v, accelerations(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v, *args)
    k4x, k4v = v + dt * k3v, accelerations(x + dt * k3x, v + dt * k3v, *args)
    x = x + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
    v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return x, v


def agent_mask(n_a: np.ndarray, n_b: np.ndarray, M: int) -> np.ndarray:
    """[S, M] bool: agent slot k of system s holds a real agent (k < n_a + n_b)."""
    return np.arange(M)[None, :] < (np.asarray(n_a) + np.asarray(n_b))[:, None]


def integrate_reference(
    x0,
    v0,
    alpha,
    lam,
    n_a,
    n_b,
    beta,
    c_r,
    l_r,
    c_a=1.0,
    l_a=1.0,
    *,
    dt: float,
    n_steps: int,
    save_every: int | None = None,
    dtype=np.float64,
):
    """RK4-integrate n_steps; returns (x, v) [S, M, 2], or trajectories [S, T, M, 2] when saving.

    With ``save_every = k`` the states at steps 0, k, 2k, ... are returned (as the kernel saves).
    """
    x = np.asarray(x0, dtype=dtype)
    v = np.asarray(v0, dtype=dtype)
    mask = agent_mask(n_a, n_b, x.shape[1])
    args = (np.asarray(alpha, dtype), np.asarray(lam, dtype), beta, mask, c_r, l_r, c_a, l_a)
    xs, vs = [x], [v]
    for step in range(1, n_steps + 1):
        x, v = rk4_step(x, v, dt, *args)
        if save_every and step % save_every == 0:
            xs.append(x)
            vs.append(v)
    if save_every:
        return np.stack(xs, axis=1), np.stack(vs, axis=1)
    return x, v


def total_energy(x, v, lam, mask, c_r, l_r, c_a=1.0, l_a=1.0) -> np.ndarray:
    """E = sum_i |v_i|^2/2 + lam sum_{i<j} U(r_ij), per system [S] (uniform lam per system)."""
    S, M = x.shape[:2]
    d = x[:, None, :, :] - x[:, :, None, :]
    r = np.sqrt(np.sum(d * d, axis=-1))
    pair = mask[:, :, None] & mask[:, None, :] & np.triu(np.ones((M, M), bool), 1)[None]
    u = morse_potential(np.where(pair, r, 1.0), *(_per_system(p, S, x.dtype) for p in (c_r, l_r, c_a, l_a)))
    lam_s = np.asarray(lam)[:, 0]
    kinetic = 0.5 * np.sum(np.sum(v * v, axis=-1) * mask, axis=1)
    return kinetic + lam_s * np.sum(np.where(pair, u, 0.0), axis=(1, 2))
