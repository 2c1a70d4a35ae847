"""A small scatter-and-mill batch whose pre-early-exit kernel output is committed.

``tests/data/early_exit_off.npz`` was written by ``python tests/early_exit_case.py`` with the kernel
as it was before early exit existed (commit f164135); ``tests/test_early_exit.py`` holds the
current kernel with ``early_exit=False`` to it bit for bit (CPU).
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


if __name__ == "__main__":
    from sweepengine.engine import simulate

    r = simulate(CollisionBatch(**scatter_and_mill_kwargs()))
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, features=r.features, x=r.x, v=r.v)
    print(f"wrote {FIXTURE}")
