"""kernels/buffers.py: the memory a system needs is what ``integrate`` really allocates."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import device_loop_params

import sweepengine.kernels.collide as kc


@pytest.mark.parametrize(("device", "pair_loop"), device_loop_params())
def test_bytes_per_system_counts_every_per_system_array_integrate_allocates(pair_loop, device):
    S, n, n_saves = 6, 5, 4
    M = 2 * n
    rng = np.random.default_rng(1)
    x0 = rng.normal(size=(S, M, 2)).astype(np.float32)
    ones = np.ones(S)
    out = kc.integrate(
        x0, np.zeros_like(x0), np.ones((S, M)), np.ones((S, M)), np.full(S, n), np.full(S, n), 5 * ones,
        10 / 9 * ones, 0.75 * ones, 1e30 * ones, dt=0.01, n_saves=n_saves, save_every=1,
        snapshot_slot=np.full(S, -1, np.int32), snapshot_stride=1, device=device, arrays=True, pair_loop=pair_loop,
    )  # fmt: skip
    launch = out["launch"]
    arrays = [a for a in launch["inputs"] + launch["outputs"] if isinstance(a, wp.array)]
    # snapshot buffers hold the snapshot slots (none here: one placeholder slot), not every system
    per_system = [a for a in arrays if a.shape[0] == S]
    assert sum(a.capacity for a in per_system) == S * kc.bytes_per_system(M, n_saves, pair_loop)
    assert all(a.shape[0] in (S, 1) for a in arrays)
