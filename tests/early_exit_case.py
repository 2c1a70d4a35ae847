"""A small scatter-and-mill batch whose pre-early-exit kernel output is committed.

``tests/data/early_exit_off.npz`` holds the batch's initial state (relaxed flocks placed by the
geometry) and what the integrator as it was before early exit existed (``kernels/collide.py`` at
commit f164135, run from git history on that initial state, CPU) made of it;
``tests/test_early_exit.py`` holds ``engine.integrate(..., early_exit=False)`` on the same initial
state to it bit for bit. Starting from the stored state keeps the check about the integrator alone,
whatever the flock relaxation does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sweepengine.specs import CollisionBatch

FIXTURE = Path(__file__).parent / "data" / "early_exit_off.npz"
#: coupling per system: the first six scatter, the last four mill (N = 10, theta 0.1 / 0.3)
LAM = np.repeat([0.15, 0.3, 0.6, 1.5, 3.0], 2)
THETA = np.tile([0.1, 0.3], 5)


def scatter_and_mill_kwargs(device: str = "cpu", T: float = 100.0) -> dict:
    """CollisionBatch keywords: 10 collisions of 10 + 10 agents, paper parameters, D = 25."""
    return dict(
        n_a=10, n_b=10, alpha_a=1.0, alpha_b=1.0, lam_a=LAM, lam_b=LAM, beta=5.0, C=10 / 9, l=0.75, theta=THETA,
        D=25.0, seed=np.arange(10) + 3, T=T, dt=0.02, save_interval=1.0, relax_iterations=3000, device=device,
    )  # fmt: skip


def initial_state(device: str = "cpu") -> tuple[np.ndarray, np.ndarray, tuple, dict]:
    """x0, v0 [S, M, 2], the per-agent / per-system arguments and the timing of ``engine.integrate``."""
    from sweepengine.engine import per_agent, prepare_initial_state

    b = CollisionBatch(**scatter_and_mill_kwargs(device))
    x0, v0, _, _ = prepare_initial_state(b)
    M = x0.shape[1]
    speed_limit = b.speed_limit_factor * np.maximum(np.maximum(b.flock_speed_a, b.flock_speed_b), 1.0)
    args = (
        per_agent(b.alpha_a, b.alpha_b, b.n_a, M), per_agent(b.lam_a, b.lam_b, b.n_a, M),
        b.n_a, b.n_b, b.beta, b.C, b.l, speed_limit,
    )  # fmt: skip
    return x0, v0, args, dict(dt=b.dt, n_steps=b.n_steps, save_every=b.save_every)


def kernel_inputs(T: float = 150.0) -> tuple[tuple, dict]:
    """CPU: (positional, keyword) arguments of ``kernels.collide.integrate`` for the batch of
    ``scatter_and_mill_kwargs`` with early exit on (its exit cutoffs), no snapshots."""
    from sweepengine.engine import exit_cutoffs, per_agent, prepare_initial_state

    batch = CollisionBatch(**scatter_and_mill_kwargs("cpu", T=T))
    x0, v0, _, _ = prepare_initial_state(batch)
    M = x0.shape[1]
    alpha = per_agent(batch.alpha_a, batch.alpha_b, batch.n_a, M)
    lam = per_agent(batch.lam_a, batch.lam_b, batch.n_a, M)
    args = (x0, v0, alpha, lam, batch.n_a, batch.n_b, batch.beta, batch.C, batch.l, np.full(batch.size, 1e30))
    kw = dict(
        dt=batch.dt,
        n_saves=batch.n_saves,
        save_every=batch.save_every,
        snapshot_slot=np.full(batch.size, -1, np.int32),
        snapshot_stride=1,
        exit_distance=exit_cutoffs(alpha, lam, batch.n_a, batch.n_b, batch.beta, batch.C, batch.l),
    )
    return args, kw


def integrate_kwargs(device: str = "cpu") -> dict:
    """Keywords of ``engine.integrate`` for the committed initial state, early exit off."""
    ref = np.load(FIXTURE)
    _, _, args, kw = initial_state(device)
    names = ("alpha", "lam", "n_a", "n_b", "beta", "C", "l", "speed_limit")
    return dict(x0=ref["x0"], v0=ref["v0"], **dict(zip(names, args, strict=True)), **kw, device=device)


if __name__ == "__main__":
    print("regenerate with the pre-early-exit integrator from git history (see the module docstring)")
