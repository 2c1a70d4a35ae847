###########################################################################
# Batched two-swarm collisions on the CPU: a thread per system, Newton's third law
#
# The same equations, RK4 scheme, feature record and early exit as kernels/collide.py's
# ``integrate_collisions``, for Warp's CPU backend (pair_loop "serial"). There a block of one
# thread per agent runs its lanes as fibers, and every RK4 stage costs a block-wide gather, i.e.
# a switch through all M fibers. With tens of agents per system that switching costs as much as
# the pairs themselves. Here one thread integrates a whole system. Its agents' stage states live
# in a per-system scratch row, and each unordered pair is evaluated once per stage, f_ij added to
# agent i and subtracted from agent j. No barrier and no gather are needed. Only the order of the
# force sums differs from the other loops (float32 round-off).
#
# Reference publications: as kernels/collide.py.
#
# Layout: batch axis first; per-agent arrays [S, M]; scratch [S, 5 M] vec2 (stage positions,
# stage velocities, the two RK4 sums and the forces, M entries each).
###########################################################################
"""Warp kernel: the batched RK4 integrator with a thread per system (CPU path, pair_loop "serial")."""

from __future__ import annotations

import warp as wp

from sweepengine.kernels.exit import (
    EARLY_EXIT_SKIP,
    EXIT_NONE,
    agent_spread,
    continuation_velocity,
    exit_decision,
    rigid_translation,
    swarms_out_of_reach,
)
from sweepengine.kernels.forces import morse_force, rk4_coefficients, self_propulsion
from sweepengine.kernels.record import record_system

__all__ = ["SCRATCH_ROWS", "integrate_serial"]

#: vec2 scratch entries per agent: stage x, stage v, sum of k_x, sum of k_v, force
SCRATCH_ROWS = 5


@wp.kernel(enable_backward=False)
def integrate_serial(
    x0: wp.array2d(dtype=wp.vec2),
    v0: wp.array2d(dtype=wp.vec2),
    alpha: wp.array2d(dtype=float),
    lam: wp.array2d(dtype=float),
    n_a: wp.array(dtype=int),
    n_b: wp.array(dtype=int),
    beta: wp.array(dtype=float),
    C: wp.array(dtype=float),
    l: wp.array(dtype=float),  # noqa: E741
    speed_limit: wp.array(dtype=float),
    dt: float,
    n_saves: int,
    save_every: int,
    snapshot_slot: wp.array(dtype=int),
    snapshot_stride: int,
    n_systems: int,
    slot_size: int,
    early_exit: int,
    exit_distance: wp.array(dtype=float),
    exit_start: wp.array(dtype=int),
    exit_kind_in: wp.array(dtype=int),
    exit_streak_in: wp.array(dtype=int),
    k_start: int,
    x_exit_in: wp.array2d(dtype=wp.vec2),
    v_swarm_in: wp.array2d(dtype=wp.vec2),
    settle_tol: float,
    systems_per_block: int,
    features: wp.array3d(dtype=float),
    snap_x: wp.array3d(dtype=wp.vec2),
    snap_v: wp.array3d(dtype=wp.vec2),
    x_out: wp.array2d(dtype=wp.vec2),
    v_out: wp.array2d(dtype=wp.vec2),
    exit_index: wp.array(dtype=int),
    exit_kind_out: wp.array(dtype=int),
    exit_streak_out: wp.array(dtype=int),
    x_exit_out: wp.array2d(dtype=wp.vec2),
    v_swarm_out: wp.array2d(dtype=wp.vec2),
    work: wp.array2d(dtype=wp.vec2),
):
    """Thread s integrates system s: ``collide.integrate_collisions``'s inputs and outputs, in its
    order (systems_per_block unused), with ``work`` [S, SCRATCH_ROWS M] the scratch row.

    x_out / v_out hold the system's state throughout; x_exit_out / v_swarm_out its exit state.
    Everything else, the resumed launch included, is as that kernel's docstring says.
    """
    s = wp.tid()
    M = slot_size
    na = n_a[s]
    n = na + n_b[s]
    ls = l[s]
    Cl = C[s] / ls
    inv_l = 1.0 / ls
    bs = beta[s]
    h = dt
    for i in range(n):
        x_out[s, i] = x0[s, i]
        v_out[s, i] = v0[s, i]
    alive = int(1)
    has_exited = int(0)
    exited = int(0)
    kind = int(0)
    streak = exit_streak_in[s]
    own_only = int(0)  # this save interval pairs only agents of one swarm (kernels/exit.py)
    if exit_start[s] >= 0:
        has_exited = 1
        exited = exit_start[s] - k_start
        kind = exit_kind_in[s]
        for i in range(n):
            x_exit_out[s, i] = x_exit_in[s, i]
            v_swarm_out[s, i] = v_swarm_in[s, i]
    slot = snapshot_slot[s]
    XK = 0
    VK = M
    SKX = 2 * M
    SKV = 3 * M
    F = 4 * M
    for k in range(n_saves):
        if k > 0 and alive == 1 and has_exited == 0:
            for _step in range(save_every):
                for i in range(n):
                    work[s, XK + i] = x_out[s, i]
                    work[s, VK + i] = v_out[s, i]
                    work[s, SKX + i] = wp.vec2(0.0, 0.0)
                    work[s, SKV + i] = wp.vec2(0.0, 0.0)
                for stage in range(4):
                    for i in range(n):
                        work[s, F + i] = wp.vec2(0.0, 0.0)
                    for i in range(n):
                        xi = work[s, XK + i]
                        fi = work[s, F + i]
                        # the same pairs as the block kernel: within the system, or within
                        # the agent's swarm while the swarms are out of reach
                        for j in range(i + 1, wp.where(own_only == 1 and i < na, na, n)):
                            fij = morse_force(work[s, XK + j] - xi, Cl, inv_l)
                            fi += fij
                            work[s, F + j] = work[s, F + j] - fij
                        work[s, F + i] = fi
                    weight, c = rk4_coefficients(stage)
                    for i in range(n):
                        vk = work[s, VK + i]
                        kv = self_propulsion(vk, alpha[s, i], bs) + lam[s, i] * work[s, F + i]
                        work[s, SKX + i] = work[s, SKX + i] + weight * vk
                        work[s, SKV + i] = work[s, SKV + i] + weight * kv
                        work[s, XK + i] = x_out[s, i] + (c * h) * vk
                        work[s, VK + i] = v_out[s, i] + (c * h) * kv
                for i in range(n):
                    x_out[s, i] = x_out[s, i] + (h / 6.0) * work[s, SKX + i]
                    v_out[s, i] = v_out[s, i] + (h / 6.0) * work[s, SKV + i]
        if has_exited == 1:
            elapsed = float(k - exited) * (float(save_every) * h)
            for i in range(n):
                x_out[s, i] = rigid_translation(x_exit_out[s, i], v_swarm_out[s, i], elapsed)
        sums = record_system(x_out, v_out, s, n, na, k, speed_limit[s], features)
        if sums.finite == 0.0:
            alive = 0
        # the exit conditions only while it can still exit (the tiled kernel reduces them at every
        # save point, since every lane of a block must join its gathers); the reach of the swarms
        # at every save point, k = 0 included, as that kernel decides it
        own_only = 0
        if early_exit != 0 and has_exited == 0 and alive == 1:
            fa1 = wp.max(float(na), 1.0)
            fb1 = wp.max(float(n - na), 1.0)
            spread = wp.vec4(0.0, 0.0, 0.0, 0.0)
            for i in range(n):
                com_own = wp.where(i < na, sums.sxa / fa1, sums.sxb / fb1)
                spread = wp.max(spread, agent_spread(x_out[s, i], v_out[s, i], com_own, i < na, alpha[s, i], bs))
            if early_exit == EARLY_EXIT_SKIP:
                if swarms_out_of_reach(sums, fa1, fb1, spread, exit_distance[s], float(save_every) * h):
                    own_only = 1
            if k > 0:
                kind, streak = exit_decision(sums, fa1, fb1, spread, exit_distance[s], settle_tol, streak)
            if kind != EXIT_NONE:
                has_exited = 1
                exited = k
                for i in range(n):
                    x_exit_out[s, i] = x_out[s, i]
                    v_swarm_out[s, i] = continuation_velocity(kind, sums, i < na, fa1, fb1)
        if slot >= 0:
            if k % snapshot_stride == 0:
                for i in range(n):
                    snap_x[slot, k / snapshot_stride, i] = x_out[s, i]
                    snap_v[slot, k / snapshot_stride, i] = v_out[s, i]
    exit_index[s] = wp.where(has_exited == 1, exited + k_start, -1)
    exit_kind_out[s] = kind
    exit_streak_out[s] = streak
