###########################################################################
# Batched two-swarm collisions with communication delay and additive noise
#
# Integrates, for S independent systems at once (docs/physics.md §1 for the undelayed model),
#
#     r_i'' = (alpha_i - beta |r_i'|^2) r_i' - lam_i sum_{j != i} grad_{r_i} U(|r_i(t) - r_j(t - tau)|) + xi_i(t)
#     <xi_i^a(t) xi_j^b(s)> = 2 D delta_ij delta_ab delta(t - s)
#
# with delay_scope "all" (every pair delayed) or "inter" (only pairs of agents of different
# swarms; pairs within a swarm see r_j(t)). Each agent sees its own position at t.
#
# Delay: every agent keeps its own past states (x, v) at the last ceil(tau/dt) + 1 step times in a
# per-system ring buffer in device memory; at each RK4 stage time t_n + c h it interpolates its own
# delayed position r_i(t_n + c h - tau) with the cubic Hermite interpolant of the two bracketing
# stored states (positions and velocities: O(h^4), the order of RK4), and the block gathers those
# into a tile, as the undelayed kernel gathers stage positions. tau >= h, so every stage needs only
# past, completed steps (method of steps). History for t < 0: each agent translates with its
# prepared velocity (a prepared flock translates rigidly). Stage times c = 0, 1/2, 1/2, 1: c = 1 of
# step n is c = 0 of step n + 1 (carried), so each step interpolates twice.
#
# Noise: the deterministic RK4 step, then v += sqrt(2 D h) N(0, 1) per component (additive noise:
# strong order 1, weak order 1; docs/delay-noise.md §2). Normal deviates from Warp's per-thread
# PCG hash, counter-based: agent key = rand_init(system seed, agent), step n draws from
# rand_init(agent key, n), so a rerun gives the same bits on one device, independently of batching.
#
# tau = 0 and D = 0 never come here: the engine sends those systems to
# kernels/collide.py:integrate_collisions, so their results are bit-identical to it.
#
# Reference publications
#   K. Szwaykowska, I. B. Schwartz, L. Mier-y-Teran Romero, C. R. Heckman, D. Mox, M. A. Hsieh,
#   "Collective motion patterns of swarms with delay coupling: theory and experiment",
#   Phys. Rev. E 93, 032307 (2016).
#   J. Hindes, V. Edwards, K. Kamimoto, I. Triandaf, I. B. Schwartz,
#   "Critical transition for colliding swarms", Phys. Rev. E 103, 062602 (2021).
#   A. Bellen, M. Zennaro, "Numerical Methods for Delay Differential Equations", OUP (2003), ch. 3-4
#   (continuous extensions; Hermite interpolation for the method of steps).
#   P. E. Kloeden, E. Platen, "Numerical Solution of Stochastic Differential Equations",
#   Springer (1992), §10.2 and §14.1 (additive noise: Euler-Maruyama strong order 1, weak order 1).
#
# Layout: batch axis first. Per-agent arrays [S, M]; history flat [sum_s L_s * M] of vec2 with
# system s's ring at hist_base[s], L_s = hist_len[s] entries of M agents (entry of step n: n mod L_s).
###########################################################################
"""Warp kernel for the delayed, noisy two-swarm equations, and its NumPy-in/NumPy-out launcher."""

from __future__ import annotations

import numpy as np
import warp as wp

from sweepengine.kernels.collide import (
    device_array,
    launch_shape,
    leading_inputs,
    record_buffers,
    register_cap,
)
from sweepengine.kernels.forces import morse_force, morse_force_fast, rk4_coefficients, self_propulsion
from sweepengine.kernels.options import history_bytes_per_system, history_length, lag_steps
from sweepengine.kernels.record import record_features

__all__ = ["delay_kernel", "history_bytes_per_system", "integrate_delayed"]

DELAY_SCOPES = ("all", "inter")


@wp.func
def hermite_position(x0: wp.vec2, v0: wp.vec2, x1: wp.vec2, v1: wp.vec2, h: float, th: float):
    """Cubic Hermite interpolant at fraction th of a step h between states (x0, v0) and (x1, v1)."""
    th2 = th * th
    th3 = th2 * th
    h00 = 2.0 * th3 - 3.0 * th2 + 1.0
    h10 = th3 - 2.0 * th2 + th
    h01 = 3.0 * th2 - 2.0 * th3
    h11 = th3 - th2
    return h00 * x0 + (h10 * h) * v0 + h01 * x1 + (h11 * h) * v1


@wp.func
def ring_entry(step: int, length: int):
    """Ring-buffer slot of step ``step`` (negative steps: the prepared pre-history)."""
    return ((step % length) + length) % length


@wp.func
def delayed_position(
    hist_x: wp.array(dtype=wp.vec2),
    hist_v: wp.array(dtype=wp.vec2),
    base: int,
    length: int,
    M: int,
    i: int,
    step: int,
    lag: int,
    lag_frac: float,
    c: float,
    h: float,
):
    """r_i(t_step + c h - tau), tau = (lag + lag_frac) h, from agent i's stored past states."""
    q = c - lag_frac
    k = step - lag
    if q < 0.0:
        k = k - 1
        q = q + 1.0
    a = base + ring_entry(k, length) * M + i
    b = base + ring_entry(k + 1, length) * M + i
    return hermite_position(hist_x[a], hist_v[a], hist_x[b], hist_v[b], h, q)


def _make_integrate(fast: bool, inter: bool):
    """The delayed/noisy integrator's source; ``inter``: delay only pairs across the two swarms."""

    def _integrate_delayed(
        x0: wp.array2d(dtype=wp.vec2),
        v0: wp.array2d(dtype=wp.vec2),
        alpha: wp.array2d(dtype=float),
        lam: wp.array2d(dtype=float),
        n_a: wp.array(dtype=int),
        n_b: wp.array(dtype=int),
        beta: wp.array(dtype=float),
        C: wp.array(dtype=float),
        l: wp.array(dtype=float),
        speed_limit: wp.array(dtype=float),
        dt: float,
        n_saves: int,
        save_every: int,
        snapshot_slot: wp.array(dtype=int),
        snapshot_stride: int,
        n_systems: int,
        slot_size: int,
        systems_per_block: int,
        hist_base: wp.array(dtype=int),
        hist_len: wp.array(dtype=int),
        lag: wp.array(dtype=int),
        lag_frac: wp.array(dtype=float),
        noise_amp: wp.array(dtype=float),
        noise_seed: wp.array(dtype=int),
        hist_x: wp.array(dtype=wp.vec2),
        hist_v: wp.array(dtype=wp.vec2),
        features: wp.array3d(dtype=float),
        snap_x: wp.array3d(dtype=wp.vec2),
        snap_v: wp.array3d(dtype=wp.vec2),
        x_out: wp.array2d(dtype=wp.vec2),
        v_out: wp.array2d(dtype=wp.vec2),
    ):
        """As ``integrate_collisions`` (lanes, tiles, save points), plus delay history and noise.

        hist_len[s] = 0: system s has no delay (D > 0 only); noise_amp[s] = sqrt(2 D dt).
        """
        b, lane = wp.tid()
        g = lane / slot_size
        i = lane - g * slot_size
        base = g * slot_size
        s = b * systems_per_block + g
        valid = g < systems_per_block and s < n_systems
        sr = wp.where(valid, s, 0)
        na = int(0)
        n = int(0)
        if valid:
            na = n_a[sr]
            n = na + n_b[sr]
        ls = l[sr]
        Cl = C[sr] / ls
        inv_l = 1.0 / ls
        nlog2e = -1.4426950408889634
        nlog2e_l = nlog2e / ls
        bs = beta[sr]
        h = dt
        hb = hist_base[sr]
        hl = hist_len[sr]
        m = lag[sr]
        phi = lag_frac[sr]
        amp = noise_amp[sr]
        key = int(wp.rand_init(noise_seed[sr], i))
        x = wp.vec2(0.0, 0.0)
        v = wp.vec2(0.0, 0.0)
        a_i = float(0.0)
        lam_i = float(0.0)
        if i < n:
            x = x0[sr, i]
            v = v0[sr, i]
            a_i = alpha[sr, i]
            lam_i = lam[sr, i]
            # prepared pre-history: steps -(L-1) .. 0 of a rigid translation at the initial velocity
            for q in range(hl):
                step_q = -q
                e = hb + ring_entry(step_q, hl) * slot_size + i
                hist_x[e] = x + (float(step_q) * h) * v
                hist_v[e] = v
        own_x = i < n and hl > 0
        side = i < na
        slot = int(-1)
        if valid:
            slot = snapshot_slot[sr]
        alive = int(1)
        xd_next = x
        if own_x:
            xd_next = delayed_position(hist_x, hist_v, hb, hl, slot_size, i, 0, m, phi, 0.0, h)
        for k in range(n_saves):
            if k > 0 and (alive == 1 or systems_per_block > 1):
                for _step in range(save_every):
                    step = (k - 1) * save_every + _step
                    xk = x
                    vk = v
                    xd = xd_next
                    sum_kx = wp.vec2(0.0, 0.0)
                    sum_kv = wp.vec2(0.0, 0.0)
                    for stage in range(4):
                        weight, c = rk4_coefficients(stage)
                        # delayed own position at this stage's time (c = 0 carried, c = 1/2 reused)
                        if stage == 1 or stage == 3:
                            if own_x:
                                c_eval = wp.where(stage == 1, 0.5, 1.0)
                                xd = delayed_position(hist_x, hist_v, hb, hl, slot_size, i, step, m, phi, c_eval, h)
                            else:
                                xd = xk
                        elif hl == 0:
                            xd = xk
                        xdt = wp.tile(xd, preserve_type=True)
                        f = wp.vec2(0.0, 0.0)
                        if wp.static(inter):
                            xt = wp.tile(xk, preserve_type=True)
                            for j in range(n):
                                xj = wp.tile_extract(xdt, base + j)
                                if (j < na) == side:
                                    xj = wp.tile_extract(xt, base + j)
                                if wp.static(fast):
                                    f += morse_force_fast(xj - xk, Cl, nlog2e, nlog2e_l)
                                else:
                                    f += morse_force(xj - xk, Cl, inv_l)
                        else:
                            for j in range(n):
                                if j != i:
                                    d = wp.tile_extract(xdt, base + j) - xk
                                    if wp.static(fast):
                                        f += morse_force_fast(d, Cl, nlog2e, nlog2e_l)
                                    else:
                                        f += morse_force(d, Cl, inv_l)
                        kv = self_propulsion(vk, a_i, bs) + lam_i * f
                        kx = vk
                        sum_kx += weight * kx
                        sum_kv += weight * kv
                        xk = x + (c * h) * kx
                        vk = v + (c * h) * kv
                    if own_x:
                        xd_next = xd  # r_i(t_{n+1} - tau): the next step's c = 0
                    if i < n and alive == 1:
                        x = x + (h / 6.0) * sum_kx
                        v = v + (h / 6.0) * sum_kv
                        if amp > 0.0:
                            rng = wp.rand_init(key, step)
                            v = v + amp * wp.vec2(wp.randn(rng), wp.randn(rng))
                    if own_x:
                        e = hb + ring_entry(step + 1, hl) * slot_size + i
                        hist_x[e] = x
                        hist_v[e] = v

            finite = record_features(x, v, base, n, na, valid, valid and i == 0, s, k, speed_limit[sr], features).finite
            if finite == 0.0:
                alive = 0
            if slot >= 0 and i < n:
                if k % snapshot_stride == 0:
                    snap_x[slot, k / snapshot_stride, i] = x
                    snap_v[slot, k / snapshot_stride, i] = v
        if i < n:
            x_out[s, i] = x
            v_out[s, i] = v

    return _integrate_delayed


_VARIANTS: dict[tuple[bool, bool], wp.Kernel] = {}


def delay_kernel(fast_math: bool = False, inter: bool = False) -> wp.Kernel:
    """The delayed/noisy integrator: accurate or fast-math, delay on all pairs or inter-swarm only."""
    key = (bool(fast_math), bool(inter))
    if key not in _VARIANTS:
        _VARIANTS[key] = wp.kernel(
            _make_integrate(*key),
            name=f"integrate_delayed_f{int(key[0])}_i{int(key[1])}",
            enable_backward=False,
            cuda_max_registers=register_cap(key[0]),
            module="unique",
            module_options={"fast_math": key[0]},
        )
    return _VARIANTS[key]


def integrate_delayed(
    x0: np.ndarray,
    v0: np.ndarray,
    alpha: np.ndarray,
    lam: np.ndarray,
    n_a: np.ndarray,
    n_b: np.ndarray,
    beta: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,  # noqa: E741
    speed_limit: np.ndarray,
    *,
    tau: np.ndarray,
    noise: np.ndarray,
    noise_seed: np.ndarray,
    delay_scope: str,
    dt: float,
    n_saves: int,
    save_every: int,
    snapshot_slot: np.ndarray,
    snapshot_stride: int,
    device: str = "cpu",
    fast_math: bool = False,
    arrays: bool = False,
) -> dict[str, np.ndarray]:
    """Launch the delayed/noisy integrator once for the whole batch (shapes as ``collide.integrate``).

    tau, noise (D) [S] >= 0 with tau = 0 or tau >= dt; noise_seed [S] int32; delay_scope "all" or
    "inter". Returns the same dictionary as ``collide.integrate``; ``arrays=True``, as there, the
    Warp device arrays unsynchronised and under ``"launch"`` the ``wp.launch_tiled`` keywords, to
    launch again on the resident inputs (benchmarks: each launch rebuilds the pre-history from x0).
    """
    if delay_scope not in DELAY_SCOPES:
        raise ValueError(f"delay_scope={delay_scope!r} is not one of {DELAY_SCOPES}")
    S, M = x0.shape[:2]
    tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), (S,))
    noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), (S,))
    lag, frac = lag_steps(tau, dt)
    hist_len = history_length(tau, dt).astype(np.int32)
    hist_base = np.concatenate([[0], np.cumsum(hist_len.astype(np.int64) * M)[:-1]]).astype(np.int64)
    total = int(hist_len.astype(np.int64).sum() * M)
    if total >= 2**31:
        raise ValueError(f"history of {total} agent states exceeds the kernel's 32-bit indexing; split the batch")
    spb, B = launch_shape(M, device, registers=register_cap(fast_math))
    kernel = delay_kernel(fast_math, delay_scope == "inter")
    with wp.ScopedDevice(device):
        out = record_buffers(S, M, n_saves, snapshot_slot, snapshot_stride)
        hist_x = wp.empty(max(total, 1), dtype=wp.vec2)
        hist_v = wp.empty(max(total, 1), dtype=wp.vec2)
        first = leading_inputs(x0, v0, alpha, lam, n_a, n_b, beta, C, l, speed_limit,
                               dt, n_saves, save_every, snapshot_slot, snapshot_stride)  # fmt: skip
        launch = dict(
            kernel=kernel,
            dim=[-(-S // spb)],
            inputs=[
                *first,
                int(spb),
                device_array(hist_base, np.int32),
                device_array(hist_len, np.int32),
                device_array(lag, np.int32),
                device_array(frac),
                device_array(np.sqrt(2.0 * noise * dt)),
                device_array(noise_seed, np.int32),
            ],
            outputs=[hist_x, hist_v, *out.values()],
            block_dim=B,
            device=device,
        )
        wp.launch_tiled(**launch)
        if arrays:
            return {**out, "launch": launch}
        return {name: a.numpy() for name, a in out.items()}
