"""pair_loop "tiles": Newton's third law in warp tiles (kernels/tiles.py).

Its schedule evaluates every unordered pair once; its pair sums, of every pair and of each swarm's
own (early exit's out-of-reach mode), match the float64 NumPy reference; the integrator with it
matches the reference integrator, conserves momentum, exits the collisions the default loop exits
when it does, and resumes bit for bit. On a CPU the lane exchanges go through shared memory
(``emulate``: the same schedule, a barrier each); on CUDA the warp-shuffle build runs.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import warp as wp
from conftest import device_params
from early_exit_case import scatter_and_mill_kwargs
from test_engine import random_systems

import sweepengine.kernels.collide  # noqa: F401  (cooperative CPU blocks)
from sweepengine.engine import integrate, simulate
from sweepengine.kernels.exit import EXIT_APART
from sweepengine.kernels.forces import LOG2E, make_morse_force_ratio
from sweepengine.kernels.reference import agent_mask, integrate_reference, interaction_forces
from sweepengine.kernels.tiles import (
    FAR,
    TILE_ALL,
    TILE_OWN,
    TILE_SKIP,
    make_newton_forces,
    make_pair_force,
    make_slot_forces,
    remainder_segment,
    tile_plan,
    warps_of,
)
from sweepengine.specs import CollisionBatch

DEVICES = device_params()
C, L = 10 / 9, 0.75


@functools.cache
def remainder_kernel():
    """``remainder_segment`` of n = tid, written out: the (r, q) the kernels use."""

    def segments(r_out: wp.array(dtype=int), q_out: wp.array(dtype=int)):
        n = wp.tid()
        r, q = remainder_segment(n)
        r_out[n] = r
        q_out[n] = q

    return wp.kernel(segments, name="remainder_segments", module="unique")


@pytest.mark.parametrize("n", [1, 2, 7, 20, 32, 33, 34, 40, 48, 49, 50, 64, 100, 193, 200, 208, 209, 256, 512])
def test_tile_schedule_evaluates_every_pair_once(n):
    """Replaying the schedule for a system of n agents in W = ceil(n / 32) warps (each warp's c
    agents on a circle of c lanes, offsets 1..(c - 1) // 2 with the reaction and c / 2 once per
    direction; the off-diagonal tiles of tile_plan with the guest at lane (l + s) % 32, for 32
    steps, or for q steps where one side is the last warp's remainder of c <= 16 agents held in
    replicas, lane l holding agent l % q, q the least power of two >= c) adds the force of each
    agent on each other agent exactly once, and none of an agent on itself."""
    W = warps_of(n)
    last = (n - 1) // 32
    c_last = n - 32 * last
    q = 32 if c_last > 16 else int(2 ** np.ceil(np.log2(c_last)))
    r_out, q_out = wp.zeros(n + 1, dtype=int, device="cpu"), wp.zeros(n + 1, dtype=int, device="cpu")
    wp.launch(remainder_kernel(), dim=n + 1, outputs=[r_out, q_out], device="cpu")
    assert (r_out.numpy()[n], q_out.numpy()[n]) == (last, q)  # the kernels' own (r, q)
    count = np.zeros((32 * W, 32 * W), dtype=int)  # count[i, j]: times the force of j on i is added

    def agent(warp: int, lane: int, replicated: bool) -> int:
        return 32 * warp + (lane % q if replicated else lane)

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
        for dd, halved in tile_plan(W):
            g = (w + dd) % W
            if (halved and w >= W // 2) or c == 0 or n <= 32 * g:
                continue
            host_rep, guest_rep = q < 32 and w == last, q < 32 and g == last
            for lane in range(32):
                i = agent(w, lane, host_rep)
                for s in range(q if host_rep or guest_rep else 32):
                    j = agent(g, (lane + s) % 32, guest_rep)
                    if i < n and j < n:
                        count[i, j] += 1
                        count[j, i] += 1
    real = count[:n, :n]  # pairs with a padded lane add exactly 0 (its far position)
    np.testing.assert_array_equal(real, np.ones((n, n), dtype=int) - np.eye(n, dtype=int))
    with pytest.raises(ValueError, match="at most 512 agents"):
        warps_of(513)


@functools.cache
def force_kernel(W: int, ratio: bool, emulate: bool):
    """``newton_forces`` of W-warp systems, one call per lane, its force written per agent."""
    pair_force = make_pair_force(True, make_morse_force_ratio(4, 3) if ratio else None)
    newton_forces = make_newton_forces(W, pair_force, emulate)

    def forces(xs: wp.array2d(dtype=wp.vec2), n_agents: wp.array(dtype=int), n_a: wp.array(dtype=int),
               spb: int, S: int, mode: int, pp: wp.vec3, f_out: wp.array2d(dtype=wp.vec2)):  # fmt: skip
        b, lane = wp.tid()
        g = lane / wp.static(32 * W)
        i = lane - g * wp.static(32 * W)
        s = b * spb + g
        sr = wp.where(s < S, s, 0)
        n = int(0)
        na = int(0)
        if s < S:
            n = n_agents[sr]
            na = n_a[sr]
        x = wp.vec2(wp.static(FAR), wp.static(FAR))
        if i < n:
            x = xs[sr, i]
        f = newton_forces(x, i & 31, i / 32, g * wp.static(32 * W), n, na, mode, pp)
        if i < n:
            f_out[sr, i] = f

    name = f"tile_forces_w{W}_r{int(ratio)}_e{int(emulate)}"
    return wp.kernel(forces, name=name, module="unique", module_options={"fast_math": True})


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("M", [20, 33, 48, 50, 81, 100, 200])
def test_tile_forces_match_the_reference_for_all_pairs_and_own_swarms(device, M):
    """Forces on every agent of 5 systems (n from M - 7 to M agents, and M / 3; swarm A of 20-80 %
    of them, so that the swarms' boundary falls inside a warp) against the float64 NumPy reference: of every
    other agent (TILE_ALL), and of its own swarm's agents only (TILE_OWN), in the exponent-ratio
    and the two-exponential fast forms; one warp (20), two (50: the halved tile), four (100) and
    seven (200: three off-diagonal tiles a warp); blocks of several systems where W < 8."""
    rng = np.random.default_rng(M)
    emulate = device == "cpu"
    tol = 1e-6 if emulate else 2e-5  # CUDA: fast math (rsqrt, exp2 approximations)
    W = warps_of(M)
    S, spb = 5, max(1, 256 // (32 * W))
    n = rng.integers(M - 7, M + 1, S)
    n[0], n[-1] = M, max(2, M // 3)  # the last with warps of padding only where W > 2
    na = np.maximum(1, (n * rng.uniform(0.2, 0.8, S)).astype(int))
    r = 0.55 * np.sqrt(M) * np.sqrt(rng.random((S, 32 * W)))
    phi = 2 * np.pi * rng.random((S, 32 * W))
    x = np.stack([r * np.cos(phi), r * np.sin(phi)], -1)
    for ratio in (True, False):
        scale = LOG2E / 3 if ratio else 1.0  # the ratio form's scaled units (kernels/forces.py)
        xs = (x * scale).astype(np.float32)
        pp = wp.vec3(C / L, 0.0, 0.0) if ratio else wp.vec3(C / L, -LOG2E, -LOG2E / L)
        for mode in (TILE_ALL, TILE_OWN):
            out = wp.zeros((S, 32 * W), dtype=wp.vec2, device=device)
            arrays = [wp.array(a, device=device) for a in (n.astype(np.int32), na.astype(np.int32))]
            wp.launch_tiled(force_kernel(W, ratio, emulate), dim=[-(-S // spb)], block_dim=spb * 32 * W, device=device,
                            inputs=[wp.array(xs, dtype=wp.vec2, device=device), *arrays, spb, S, mode, pp],
                            outputs=[out])  # fmt: skip
            f = out.numpy()
            for s in range(S):
                xx = xs[s, : n[s]].astype(np.float64) / scale
                groups = [(0, n[s])] if mode == TILE_ALL else [(0, na[s]), (na[s], n[s])]
                ref = np.concatenate([interaction_forces(xx[None, a:b], np.ones((1, b - a), bool), C, L)[0]
                                      for a, b in groups])  # fmt: skip
                err = np.abs(f[s, : n[s]] - ref).max() / np.abs(ref).max()
                assert err < tol, (ratio, mode, s, n[s], na[s], err)


@functools.cache
def slot_kernel(M: int, ratio: bool):
    """``slot_forces`` of systems of slot M packed per block, one call per lane, its force written per agent."""
    pair_force = make_pair_force(True, make_morse_force_ratio(4, 3) if ratio else None)
    slot_forces = make_slot_forces(M, pair_force)

    def forces(xs: wp.array2d(dtype=wp.vec2), n_agents: wp.array(dtype=int), n_a: wp.array(dtype=int),
               spb: int, S: int, mode: int, pp: wp.vec3, f_out: wp.array2d(dtype=wp.vec2)):  # fmt: skip
        b, lane = wp.tid()
        g = lane / wp.static(M)
        i = lane - g * wp.static(M)
        s = b * spb + g
        sr = wp.where(s < S and g < spb, s, 0)
        n = int(0)
        na = int(0)
        if s < S and g < spb:
            n = n_agents[sr]
            na = n_a[sr]
        x = wp.vec2(0.0, 0.0)
        if i < n:
            x = xs[sr, i]
        f = slot_forces(x, i, g * wp.static(M), n, na, mode, pp)
        if i < n:
            f_out[sr, i] = f

    name = f"slot_forces_m{M}_r{int(ratio)}"
    return wp.kernel(forces, name=name, module="unique", module_options={"fast_math": True})


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("M", [2, 20, 31, 32])
def test_packed_forces_match_the_reference_for_all_pairs_and_own_swarms(device, M):
    """pair_loop "tiles" for systems of at most 32 agents (``make_slot_forces``: packed as the
    default loop packs them, each pair once, the reactions through one shared tile): forces on every
    agent of 7 systems of M - 7 to M agents (odd and even counts; a block's last slot empty)
    against the float64 reference, of all pairs and of each swarm's own, in the exponent-ratio and
    two-exponential fast forms; a stopped system (TILE_SKIP) gets none."""
    rng = np.random.default_rng(M)
    tol = 1e-6 if device == "cpu" else 2e-5
    S, spb = 7, max(1, 160 // M)
    n = rng.integers(max(1, M - 7), M + 1, S)
    n[0] = M
    na = np.maximum(1, (n * rng.uniform(0.2, 0.8, S)).astype(int))
    r = 0.55 * np.sqrt(M) * np.sqrt(rng.random((S, M)))
    phi = 2 * np.pi * rng.random((S, M))
    x = np.stack([r * np.cos(phi), r * np.sin(phi)], -1)
    for ratio in (True, False):
        scale = LOG2E / 3 if ratio else 1.0
        xs = (x * scale).astype(np.float32)
        pp = wp.vec3(C / L, 0.0, 0.0) if ratio else wp.vec3(C / L, -LOG2E, -LOG2E / L)
        for mode in (TILE_ALL, TILE_OWN, TILE_SKIP):
            out = wp.zeros((S, M), dtype=wp.vec2, device=device)
            arrays = [wp.array(a, device=device) for a in (n.astype(np.int32), na.astype(np.int32))]
            wp.launch_tiled(slot_kernel(M, ratio), dim=[-(-S // spb)], block_dim=-(-spb * M // 32) * 32,
                            device=device, inputs=[wp.array(xs, dtype=wp.vec2, device=device), *arrays, spb, S,
                                                   mode, pp], outputs=[out])  # fmt: skip
            f = out.numpy()
            for s in range(S):
                xx = xs[s, : n[s]].astype(np.float64) / scale
                if mode == TILE_SKIP:
                    assert not f[s, : n[s]].any()
                    continue
                groups = [(0, n[s])] if mode == TILE_ALL else [(0, na[s]), (na[s], n[s])]
                ref = np.concatenate([interaction_forces(xx[None, a:b], np.ones((1, b - a), bool), C, L)[0]
                                      for a, b in groups])  # fmt: skip
                err = np.abs(f[s, : n[s]] - ref).max() / max(np.abs(ref).max(), 1e-30)
                assert err < tol, (ratio, mode, s, n[s], na[s], err)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("N", [20, 10])
def test_tiles_integrator_matches_the_numpy_reference_and_conserves_momentum(device, N):
    """2 x N agents with N_A != N_B and alpha_A != alpha_B, 500 steps: positions as the float64
    reference RK4 to float32 tolerance (the default loop's test, tests/test_engine.py), in the
    accurate and fast builds; with alpha = beta = 0 and one coupling the total momentum stays at its
    start. N = 20: warp tiles (two warps a system); N = 10: the packed loop of one-warp systems."""
    rng = np.random.default_rng(7)
    pairs = [(N, N), (N, N - 7), (N // 2 - 1, N)]
    x0, v0, alpha, lam, n_a, n_b, beta, C_, l_ = random_systems(rng, pairs, M=2 * N)
    x_ref, v_ref = integrate_reference(x0, v0, alpha, lam, n_a, n_b, beta, C_, l_, dt=0.01, n_steps=500)
    mask = agent_mask(n_a, n_b, 2 * N)
    for fast in (False, True):
        r = integrate(x0, v0, alpha, lam, n_a, n_b, beta, C_, l_, dt=0.01, n_steps=500, save_every=100,
                      device=device, pair_loop="tiles", fast_math=fast)  # fmt: skip
        np.testing.assert_allclose(r.x[mask], x_ref[mask], atol=2e-4 if not fast or device == "cpu" else 5e-4)
        np.testing.assert_allclose(r.v[mask], v_ref[mask], atol=2e-4 if not fast or device == "cpu" else 5e-4)
    still, one_lam = np.zeros_like(alpha), np.full_like(lam, 0.3)  # equal couplings: f_ij = -f_ji
    r = integrate(x0, v0, still, one_lam, n_a, n_b, np.zeros(3), C_, l_, dt=0.01, n_steps=500, save_every=500,
                  device=device, pair_loop="tiles")  # fmt: skip
    p0 = (v0.astype(np.float64) * mask[..., None]).sum(1)
    p = (r.v.astype(np.float64) * mask[..., None]).sum(1)
    assert np.abs(r.x - x0)[mask].max() > 0.5  # the agents really moved
    np.testing.assert_allclose(p, p0, atol=2e-5)


def test_tiles_exit_the_collisions_the_default_loop_exits():
    """The scatter-and-mill batch (10 + 10 agents, T = 115) with early exit: the systems that fly
    apart exit at the same save point as with the default loop (between their swarms' leaving each
    other's reach and the exit both sum each swarm's own pairs only), and the records of the first
    30 time units agree to round-off."""
    kw = scatter_and_mill_kwargs("cpu", T=115.0) | {"dt": 0.04}
    default = simulate(CollisionBatch(**kw))
    tiles = simulate(CollisionBatch(**kw, pair_loop="tiles"))
    apart = default.exit_kind == EXIT_APART
    assert apart.sum() >= 3
    np.testing.assert_array_equal(tiles.exit_kind[apart], default.exit_kind[apart])
    np.testing.assert_array_equal(tiles.exit_time[apart], default.exit_time[apart])
    early = default.times <= 30.0  # before the near-threshold collisions amplify round-off
    np.testing.assert_allclose(tiles.features[:, early], default.features[:, early], atol=2e-3, rtol=1e-4)


def test_a_segmented_tiles_run_equals_one_launch():
    """14 launches of one save interval each (4 time units) against one launch, with two exits."""
    kw = scatter_and_mill_kwargs("cpu", T=56.0) | {"save_interval": 4.0, "dt": 0.04}
    batch = CollisionBatch(**kw, pair_loop="tiles")
    one = simulate(batch)
    calls = []
    seg = simulate(batch, on_segment=lambda done, total: calls.append(done), segment_seconds=0.0)
    assert len(calls) == 14 and np.isfinite(one.exit_time).sum() >= 2
    for name in ("features", "x", "v", "exit_kind"):
        assert np.array_equal(getattr(seg, name), getattr(one, name)), name
    np.testing.assert_array_equal(seg.exit_time, one.exit_time)


def test_tiles_refuse_more_than_one_lane():
    with pytest.raises(ValueError, match="lanes=2 needs pair_loop 'all'"):
        CollisionBatch(**scatter_and_mill_kwargs("cpu"), pair_loop="tiles", lanes=2)
    x0, v0, alpha, lam, n_a, n_b, beta, C_, l_ = random_systems(np.random.default_rng(1), [(5, 5)], M=10)
    with pytest.raises(ValueError, match="pair_loop='tiles' runs one lane per agent, not lanes=2"):
        integrate(x0, v0, alpha, lam, n_a, n_b, beta, C_, l_, dt=0.01, n_steps=1, save_every=1, pair_loop="tiles",
                  lanes=2)  # fmt: skip
