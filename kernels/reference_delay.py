"""NumPy reference of the delayed two-swarm equations: the independent check for ``kernels/delay.py``.

    r_i'' = (alpha_i - beta |r_i'|^2) r_i' - lam_i sum_{j != i} grad_{r_i} U(|r_i(t) - r_j(t - tau)|) + xi_i

integrated by the method of steps: classical RK4 in (x, v), the delayed positions at each stage's
time t_n + c h - tau taken from the stored past solution with the cubic Hermite interpolant of the
bracketing step states (x_k, v_k), (x_{k+1}, v_{k+1}) (Bellen & Zennaro, "Numerical Methods for
Delay Differential Equations", 2003, ch. 3). History for t < 0: every agent translates with its
initial velocity, x(t) = x(0) + t v(0). ``delay_scope = "inter"`` delays only pairs of agents of
different swarms. Written over the full [S, M, M] pair tensor in float64; the whole past solution
is kept (no ring buffer), so the indexing is independent of the kernel's. Noise: optional
``kicks`` [n_steps, S, M, 2] are added to v after each deterministic step (the kernel's scheme,
v += sqrt(2 D h) N(0, 1); here the caller supplies the increments).
"""

from __future__ import annotations

import numpy as np

from sweepengine.kernels.reference import agent_mask, morse_derivative


def hermite(x0, v0, x1, v1, h: float, th):
    """Cubic Hermite interpolant at fraction th in [0, 1] of a step h (th broadcast over [S])."""
    th = np.asarray(th)[:, None, None]
    h00 = 2 * th**3 - 3 * th**2 + 1
    h10 = th**3 - 2 * th**2 + th
    h01 = 3 * th**2 - 2 * th**3
    h11 = th**3 - th**2
    return h00 * x0 + h10 * h * v0 + h01 * x1 + h11 * h * v1


def delayed_forces(x, xd, delayed, mask, c_r, l_r) -> np.ndarray:
    """sum_{j != i} U'(r_ij) d_ij / r_ij with d_ij = y_ij - x_i, y_ij = xd_j on delayed pairs else x_j."""
    S, M = x.shape[:2]
    y = np.where(delayed[..., None], xd[:, None, :, :], x[:, None, :, :])
    d = y - x[:, :, None, :]
    r = np.sqrt(np.sum(d * d, axis=-1))
    pair = mask[:, :, None] & mask[:, None, :] & ~np.eye(M, dtype=bool)[None]
    r_safe = np.where(pair, r, 1.0)
    cr = np.broadcast_to(np.asarray(c_r, float), (S,))[:, None, None]
    lr = np.broadcast_to(np.asarray(l_r, float), (S,))[:, None, None]
    w = np.where(pair, morse_derivative(r_safe, cr, lr) / r_safe, 0.0)
    return np.einsum("sij,sijk->sik", w, d)


def integrate_delayed_reference(
    x0,
    v0,
    alpha,
    lam,
    n_a,
    n_b,
    beta,
    c_r,
    l_r,
    *,
    tau,
    dt: float,
    n_steps: int,
    delay_scope: str = "all",
    kicks: np.ndarray | None = None,
    dtype=np.float64,
):
    """Method-of-steps RK4 of the delayed equations; returns the final (x, v) [S, M, 2].

    tau scalar or [S] (0 or >= dt per system); alpha, lam [S, M]; n_a, n_b, beta, c_r, l_r [S].
    """
    x = np.asarray(x0, dtype=dtype)
    v = np.asarray(v0, dtype=dtype)
    S, M = x.shape[:2]
    mask = agent_mask(n_a, n_b, M)
    alpha = np.asarray(alpha, dtype)
    lam = np.asarray(lam, dtype)
    b = np.broadcast_to(np.asarray(beta, dtype), (S,))[:, None]
    tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), (S,))
    if np.any((tau > 0) & (tau < dt * (1 - 1e-9))):
        raise ValueError("0 < tau < dt: the delayed state would lie inside the current step")
    ratio = tau / dt
    lag = np.where(np.abs(ratio - np.round(ratio)) <= 1e-9 * np.maximum(1, ratio), np.round(ratio), np.floor(ratio))
    frac = np.maximum(ratio - lag, 0.0)
    lag = lag.astype(np.int64)
    label = np.arange(M)[None, :] >= np.asarray(n_a)[:, None]
    delayed = np.broadcast_to(~np.eye(M, dtype=bool), (S, M, M)).copy()
    if delay_scope == "inter":
        delayed &= label[:, :, None] != label[:, None, :]
    elif delay_scope != "all":
        raise ValueError(f"unknown delay_scope {delay_scope!r}")
    delayed &= (tau > 0)[:, None, None]
    pre = int(lag.max()) + 2
    hx = np.empty((pre + n_steps + 1, S, M, 2), dtype)
    hv = np.empty_like(hx)
    for k in range(-pre, 1):  # prepared pre-history: rigid translation at the initial velocity
        hx[pre + k] = x + k * dt * v
        hv[pre + k] = v
    rows = np.arange(S)

    def past(step: int, c: float) -> np.ndarray:
        q = c - frac
        k = step - lag - (q < 0)
        q = np.where(q < 0, q + 1.0, q)
        a, e = pre + k, pre + k + 1
        return hermite(hx[a, rows], hv[a, rows], hx[e, rows], hv[e, rows], dt, q)

    def accel(xs, vs, step, c):
        prop = (alpha - b * np.sum(vs * vs, axis=-1)) * mask
        return prop[..., None] * vs + (lam * mask)[..., None] * delayed_forces(
            xs, past(step, c), delayed, mask, c_r, l_r
        )

    for n in range(n_steps):
        k1x, k1v = v, accel(x, v, n, 0.0)
        k2x, k2v = v + 0.5 * dt * k1v, accel(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, n, 0.5)
        k3x, k3v = v + 0.5 * dt * k2v, accel(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v, n, 0.5)
        k4x, k4v = v + dt * k3v, accel(x + dt * k3x, v + dt * k3v, n, 1.0)
        x = x + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if kicks is not None:
            v = v + kicks[n] * mask[..., None]
        hx[pre + n + 1] = x
        hv[pre + n + 1] = v
    return x, v
