"""Several lanes per agent (kernels/collide.py, ``lanes``): each lane sums one part of its agent's
pairs, and the parts add up to the one-lane sum to round-off, against the NumPy float64 reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params
from test_engine import random_systems

from sweepengine.kernels.launch import MAX_BLOCK, cuda_lanes, resident_systems
from sweepengine.kernels.options import LANES
from sweepengine.kernels.reference import agent_mask, integrate_reference

DEVICES = device_params()


def test_lanes_fill_the_device_in_one_wave():
    """H100/H200 (132 SMs), 64 registers (the fast build): an N = 100 + 100 system (M = 200) has 528
    resident systems at one lane and 264 at two. A batch of up to 264 takes two lanes; a λ_min
    search round of 512 collisions, or any batch over 264, one (two waves at two lanes were no
    faster there: bench/README.md); four lanes would need 800 threads a system, over MAX_BLOCK.
    Small systems take four while 4 M threads a system still fit one wave."""
    assert resident_systems(200, 132, 64) == 528 and resident_systems(400, 132, 64) == 264
    assert cuda_lanes(264, 200, 132, 64) == 2
    assert cuda_lanes(265, 200, 132, 64) == 1
    assert cuda_lanes(512, 200, 132, 64) == 1  # the Fig.-4 search round
    assert cuda_lanes(16384, 200, 132, 64) == 1  # the dense Fig.-4 batches
    assert cuda_lanes(100, 20, 132, 64) == 4
    assert cuda_lanes(100, 400, 132, 64) == 1  # 2 x 400 > MAX_BLOCK
    for S in (1, 50, 300, 1000, 5000):
        for M in (20, 23, 100, 200, 256, 400):
            L = cuda_lanes(S, M, 132, 64)
            assert L in LANES and L * M <= MAX_BLOCK
            assert L == 1 or S <= resident_systems(L * M, 132, 64)  # one wave
            if L < max(LANES):  # the next lane count would not fit one wave or one block
                nxt = LANES[LANES.index(L) + 1]
                assert nxt * M > MAX_BLOCK or S > resident_systems(nxt * M, 132, 64)


@pytest.mark.parametrize("fast_math", [False, True])
@pytest.mark.parametrize("device", DEVICES)
def test_lanes_per_agent_sum_every_pair_once(device, fast_math):
    """Systems of odd and even swarm sizes in M = 23 (own-swarm ranges start on odd slots), 2 and 4
    lanes per agent: after 300 steps every agent agrees with the float64 reference as the one-lane
    kernel does (a pair left out or summed twice moves agents by ~1e-2 here), and with the one-lane
    kernel to float32 round-off; the fast build's exponent-ratio form (l = 0.75) and the accurate one."""
    from sweepengine.engine import _kernels

    collide = _kernels()
    rng = np.random.default_rng(17)
    x0, v0, alpha, lam, n_a, n_b, beta, C, _ = random_systems(rng, [(12, 11), (10, 13), (11, 12), (3, 20)], M=23)
    l = np.full(4, 0.75)  # noqa: E741
    common = dict(dt=0.01, n_saves=4, save_every=100, snapshot_slot=np.full(4, -1, np.int32), snapshot_stride=1,
                  device=device, fast_math=fast_math, exponent_ratio=(4, 3) if fast_math else None)  # fmt: skip
    inputs = (x0, v0, alpha, lam, n_a, n_b, beta, C, l, np.full(4, np.inf))
    x_ref, v_ref = integrate_reference(x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=0.01, n_steps=300)
    mask = agent_mask(n_a, n_b, 23)
    assert np.abs(x_ref - x0)[mask].max() > 0.5
    one = collide.integrate(*inputs, **common, lanes=1)
    for lanes in (2, 4):
        out = collide.integrate(*inputs, **common, lanes=lanes)
        for key, ref in (("x", x_ref), ("v", v_ref)):
            np.testing.assert_allclose(out[key][mask], ref[mask], atol=3e-4, rtol=0, err_msg=f"{key}, {lanes} lanes")
            np.testing.assert_allclose(out[key][mask], one[key][mask], atol=2e-5, rtol=0, err_msg=f"{key}, {lanes}")
        np.testing.assert_allclose(out["features"], one["features"], atol=2e-5, rtol=0)
        assert (out["x"][~mask] == 0).all()  # padding agents are written by no lane


@pytest.mark.warp_cpu
def test_lanes_per_agent_keep_early_exits_and_leave_out_pairs_as_one_lane_does():
    """CPU, the scatter-and-mill batch (N = 10, T = 150) with early exit: with 2 and 4 lanes the six
    scatters exit at the same save point with the same continuation as with one lane (their swarms
    sum only their own pairs while out of reach before that), and their records agree to float32
    round-off; the captured four agree until t = 20, after which their chaotic internal motion
    amplifies round-off (as between the fast and accurate builds)."""
    from early_exit_case import kernel_inputs

    import sweepengine.kernels.collide as collide

    args, kw = kernel_inputs(T=150.0)
    one = collide.integrate(*args, **kw, lanes=1)
    assert (one["exit_index"][:6] > 0).all() and (one["exit_kind"][:6] == 1).all()
    for lanes in (2, 4):
        out = collide.integrate(*args, **kw, lanes=lanes)
        np.testing.assert_array_equal(out["exit_index"][:6], one["exit_index"][:6])
        np.testing.assert_array_equal(out["exit_kind"][:6], one["exit_kind"][:6])
        np.testing.assert_allclose(out["features"][:6], one["features"][:6], atol=2e-3, rtol=0)
        np.testing.assert_allclose(out["features"][6:, :21], one["features"][6:, :21], atol=1e-4, rtol=0)


def test_lanes_refused_past_the_block_or_outside_the_builds():
    from sweepengine.engine import _kernels

    collide = _kernels()
    with pytest.raises(ValueError, match="lanes=3"):
        collide.integrate_kernel(lanes=3)
    with pytest.raises(ValueError, match="serial"):
        collide.integrate_kernel(pair_loop="serial", lanes=2)
    z = np.zeros((1, 300, 2), np.float32)
    with pytest.raises(ValueError, match="block limit"):
        collide.integrate(z, z, np.ones((1, 300)), np.ones((1, 300)), np.array([150]), np.array([150]),
                          np.ones(1), np.ones(1), np.ones(1), np.ones(1), dt=0.01, n_saves=1, save_every=1,
                          snapshot_slot=np.full(1, -1, np.int32), snapshot_stride=1, lanes=2)  # fmt: skip


def test_a_batch_refuses_lanes_it_has_no_build_for():
    from early_exit_case import scatter_and_mill_kwargs

    from sweepengine.specs import CollisionBatch

    kw = scatter_and_mill_kwargs("cpu")
    assert CollisionBatch(**kw).lanes == 1 and CollisionBatch(**kw, lanes=None).lanes is None
    for bad in (3, 0, True, "2"):
        with pytest.raises(ValueError, match="lanes must be one of 1, 2, 4 or None"):
            CollisionBatch(**kw, lanes=bad)
    with pytest.raises(ValueError, match="pair_loop 'all'"):
        CollisionBatch(**kw, lanes=2, pair_loop="serial")
