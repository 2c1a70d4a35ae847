"""The warp-tile Newton's-third-law experiment (bench/newton_tiles.py): its schedule evaluates every
unordered pair once, and its forces match the float64 NumPy reference.

On a CPU the lane exchanges go through shared memory (``emulate``: the same schedule, a barrier
each); on CUDA the kernel under test is the warp-shuffle one that bench/newton_tiles.py times.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from conftest import device_params

ROOT = Path(__file__).resolve().parents[1]


def load():
    spec = importlib.util.spec_from_file_location("newton_tiles", ROOT / "bench" / "newton_tiles.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("n", [1, 2, 7, 20, 32, 33, 50, 64, 100, 193, 200, 256])
def test_tile_schedule_evaluates_every_pair_once(n):
    """Replaying the kernel's schedule for a system of n agents in W = ceil(n / 32) warps (each
    warp's c agents on a circle of c lanes, offsets 1..(c - 1) // 2 with the reaction and c / 2 once
    per direction; the off-diagonal tiles of tile_plan with the guest at lane (l + s) % 32) adds
    the force of each agent on each other agent exactly once, and none of an agent on itself."""
    nt = load()
    W = -(-n // 32)
    count = np.zeros((32 * W, 32 * W), dtype=int)  # count[i, j]: times the force of j on i is added
    for w in range(W):
        c = min(max(n - 32 * w, 0), 32)
        for lane in range(c):
            i = 32 * w + lane
            for s in range(1, (c - 1) // 2 + 1):
                j = 32 * w + (lane + s) % c
                count[i, j] += 1
                count[j, i] += 1  # the guest's reaction
            if c % 2 == 0 and c > 0:
                count[i, 32 * w + (lane + c // 2) % c] += 1
        for lane in range(32):
            i = 32 * w + lane
            for dd, halved in nt.tile_plan(W):
                if halved and w >= W // 2:
                    continue
                for s in range(32):
                    j = 32 * ((w + dd) % W) + (lane + s) % 32
                    count[i, j] += 1
                    count[j, i] += 1
    real = count[:n, :n]  # pairs with a padded lane add exactly 0 (its far position)
    np.testing.assert_array_equal(real, np.ones((n, n), dtype=int) - np.eye(n, dtype=int))


@pytest.mark.parametrize("device", device_params())
@pytest.mark.parametrize(("M", "kind"), [(20, "tiles_rotate"), (50, "tiles"), (200, "tiles"), (200, "tiles_rotate")])
def test_tile_forces_match_the_reference(device, M, kind):
    """Forces of both tile variants (and of the engine's loop they are timed against) against the
    float64 NumPy reference: 20 agents (one warp, diagonal tile only), 50 (two warps: the halved
    tile) and 200 (seven warps: three off-diagonal tiles each), each also with 7 agents fewer than
    its slot (an odd circle in the last warp); padded lanes add nothing."""
    nt = load()
    emulate = device == "cpu"
    rng = np.random.default_rng(M)
    tol = 1e-6 if emulate else 2e-5  # CUDA: fast math (rsqrt, exp2 approximations)
    for k in ("direct", kind):
        case = nt.Case(k, M, 3, device, rng, emulate=emulate)
        case.n_host[1] = M - 7  # a system with more padded lanes than its slot's
        case.n.assign(case.n_host)
        assert case.error(3) < tol, (k, M)
