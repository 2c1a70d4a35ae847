"""The short-horizon case whose CPU trajectory is committed, so CUDA runs can be held to it.

A GPU machine's Warp may have no CPU backend, so CPU and CUDA need not run in one process there:
``python tests/cross_device_case.py`` (on a CPU machine) writes ``tests/data/cpu_trajectory.npz``;
``tests/test_cross_device.py`` compares every available device with it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sweepengine.specs import CollisionBatch

FIXTURE = Path(__file__).parent / "data" / "cpu_trajectory.npz"


def cross_device_batch(device: str) -> CollisionBatch:
    """Four collisions, 20 + 14 agents, 200 steps with snapshots every 20."""
    return CollisionBatch(
        n_a=20, n_b=14, alpha_a=[1.0, 1.0, 2.0, 1.0], alpha_b=[1.0, 0.5, 1.0, 1.0], lam_a=[0.3, 1.0, 2.0, 6.0],
        lam_b=[0.3, 1.0, 1.0, 6.0], beta=5.0, C=[10 / 9, 1.0, 1.2, 10 / 9], l=0.75, theta=[0.0, 0.2, 0.5, 1.0],
        D=8.0, seed=[11, 12, 13, 14], T=8.0, dt=0.04, save_interval=0.8, snapshot_systems=(0, 1, 2, 3),
        snapshot_interval=0.8, relax_iterations=2000, device=device,
    )  # fmt: skip


if __name__ == "__main__":
    from sweepengine.engine import simulate

    r = simulate(cross_device_batch("cpu"))
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, features=r.features, snapshot_x=r.snapshot_x, snapshot_v=r.snapshot_v)
    print(f"wrote {FIXTURE}")
