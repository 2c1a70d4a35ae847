###########################################################################
# Batched two-swarm collisions (Morse swarms with Rayleigh self-propulsion)
#
# Integrates, for S independent systems at once, each holding two swarms,
#
#     r_i'' = (alpha_i - beta |r_i'|^2) r_i' - lam_i sum_{j != i} grad_{r_i} U(|r_j - r_i|)
#     U(r)  = C exp(-r / l) - exp(-r)
#
# with classical RK4. A thread per agent; on CUDA several small systems share a block
# (``launch_shape``: e.g. 8 systems of 20 agents in 160 threads), on CPU one system per block; or
# 2 or 4 lanes an agent (``lanes``, ``launch.lanes_per_agent``), each summing a part of its pairs.
# At every RK4 stage the block's stage positions are gathered into shared memory (one barrier)
# and each thread sums its system's pairs from there; the whole time loop runs inside one launch,
# and the per-system feature record (centres of mass, polarizations, angular momentum, speeds,
# finite flag) is reduced from the gathered state at every save point (kernels/record.py), where
# early exit also stops systems that are decided, and sums only each agent's own swarm while the
# swarms are out of each other's reach (kernels/exit.py). Two builds of the same
# source: accurate (IEEE exp/sqrt/division) and fast_math (CUDA --use_fast_math, rsqrt, exp2),
# the fast one also in an exponent-ratio form for 1/l = p/q: one exp2 per pair (docs/physics.md §1).
# Every ordered pair is evaluated by its receiving agent, or with pair_loop "tiles" each pair once
# in warp tiles (kernels/tiles.py); on the CPU, kernels/serial.py applies the third law per thread.
#
# Reference publications
#   J. Hindes, V. Edwards, M. A. Hsieh, I. B. Schwartz,
#   "Critical transition for colliding swarms", Phys. Rev. E 103, 062602 (2021).
#   C. Kolon, I. B. Schwartz, "The dynamics of interacting swarms", arXiv:1803.08817 (2018).
#   I. B. Schwartz, V. Edwards, J. Hindes, "Interacting swarm sensing and stabilization".
#
# Layout: batch axis first. Per-agent arrays are [S, M] (M = the batch's padded agent count);
# agents 0..n_a-1 of a system are swarm A, n_a..n_a+n_b-1 swarm B, the rest padding.
###########################################################################
"""Warp kernels: Morse forces, self-propulsion and the batched RK4 integrator (flock relaxation: kernels/relax.py)."""

from __future__ import annotations

import numpy as np
import warp as wp

from sweepengine.kernels import launch as launch_rules
from sweepengine.kernels import tiles
from sweepengine.kernels.buffers import (
    FEATURE_NAMES,
    N_FEATURES,
    bytes_per_system,
    device_array,
    device_vec2,
    leading_inputs,
    record_buffers,
)
from sweepengine.kernels.exit import (
    EARLY_EXIT_SKIP,
    EXIT_NONE,
    SETTLE_TOLERANCE,
    agent_spread,
    continuation_velocity,
    early_exit_mode,
    exit_decision,
    rigid_translation,
    swarms_out_of_reach,
)
from sweepengine.kernels.forces import (
    LOG2E,
    make_morse_force_ratio,
    rk4_coefficients,
    self_propulsion,
)
from sweepengine.kernels.launch import MAX_BLOCK, cuda_launch_shape, launch_shape, run_launch
from sweepengine.kernels.options import LANES, PAIR_LOOPS
from sweepengine.kernels.options import exponent_ratio as ratio_of
from sweepengine.kernels.record import record_features
from sweepengine.kernels.tiles import FAR, TILE_ALL, TILE_OWN, TILE_SKIP, make_pair_force, warps_of

__all__ = ["FEATURE_NAMES", "LANES", "MAX_BLOCK", "N_FEATURES", "PAIR_LOOPS", "bytes_per_system", "cuda_launch_shape",
           "device_array", "device_vec2", "integrate", "integrate_kernel", "launch_shape", "leading_inputs",
           "record_buffers", "register_cap", "run_launch"]  # fmt: skip

# Tile-sharing kernels need cooperative CPU blocks: without this, Warp forces block_dim = 1 on the
# CPU and a CPU launch silently runs one thread per block (wrong sums, no error).
wp.config.enable_cpu_blocks = True
wp.config.quiet = True
wp.config.log_level = wp.LOG_WARNING  # no per-module load lines on stdout


def _make_integrate(
    fast: bool,
    ratio: tuple[int, int] | None = None,
    lanes: int = 1,
    warps: int = 0,
    emulate: bool = False,
    slot: int = 0,
):
    """The integrator's source; ``fast`` selects the approximate-arithmetic pair loop (fast_math),
    ``ratio`` = (p, q) (fast only, which ``integrate_kernel`` checks; kernels/options.py
    ``exponent_ratio``) its one-exponential form for systems with 1/l = p/q: u = e^{-r/q} by one
    exp2, e^{-r} = u^q and e^{-r/l} = u^p by max(p, q) - 1 multiplications, two special-function
    ops per pair instead of three. ``lanes`` (``LANES``): lanes per agent, each summing one
    contiguous part of the agent's pairs; the parts' forces are added in lane order through one
    more block-wide gather per stage, and every lane of an agent steps the same state. ``warps`` > 1:
    pair_loop "tiles" (kernels/tiles.py) for slots of 32 warps lanes, ``emulate`` its CPU build;
    ``warps`` = 1: its dense loop for systems of ``slot`` <= 32 agents (``make_slot_forces``)."""
    p_rep, q_att = ratio if ratio is not None else (1, 1)
    # the build's pair force f(d, pp) (kernels/tiles.py ``make_pair_force``), for both pair loops
    pair_force = make_pair_force(fast, make_morse_force_ratio(p_rep, q_att) if ratio is not None else None)
    tiled = warps > 0
    if tiled:
        if warps > 1:
            newton_forces = tiles.make_newton_forces(warps, pair_force, emulate)
        else:
            newton_forces = tiles.make_slot_forces(slot, pair_force)

    def _integrate_collisions(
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
        react: wp.array2d(dtype=wp.vec2),  # the serial kernel's scratch slot (kernels/serial.py); unused here
    ):
        """Advance systems_per_block systems per block n_saves-1 save intervals, recording features.

        Lane ``lane`` of block ``b`` is agent i = lane % slot_size of system
        s = b * systems_per_block + lane // slot_size (slot_size = M, the padded agent count); with
        lanes > 1, lane = (g lanes + part) M + i, and ``part`` sums the part-th run of i's pairs. Lanes
        of no system (s >= n_systems, or past the last full slot) hold n = 0 agents: they take part
        in the block-wide tile gathers but compute and write nothing. With early_exit != 0 a decided
        system (kernels/exit.py) stops integrating, its later records follow the rigid-translation
        continuation, exit_index[s] is its exit save point (-1: never), exit_kind_out[s] which
        continuation (each swarm's translation, or a merged flock's), and a block stops stepping
        once none of its systems integrates; with early_exit = EARLY_EXIT_SKIP (1) an agent whose
        swarms are out of each other's reach at a save point (``swarms_out_of_reach``) sums only
        its own swarm's pairs until the next one, with EARLY_EXIT_ONLY (2) always all of them;
        with early_exit = 0 nothing of this runs. A launch
        can resume a longer run: its save point 0 is the run's save point k_start, and a system
        with exit_start[s] >= 0 exited there earlier, continuing from x_exit_in / v_swarm_in / exit_kind_in
        (the previous launch's x_exit_out / v_swarm_out / exit_kind_out); a system still integrating
        continues its merged-flock streak from exit_streak_in (the previous exit_streak_out), so
        that resumed launches give the single launch's records and exits bit for bit; exit_index
        is then the run's save point too.
        """
        b, lane = wp.tid()
        span = slot_size * wp.static(lanes)  # lanes of one system, part-major
        g = lane / span
        i = lane - g * span
        part = int(0)  # which part of agent i's pairs this lane sums (lanes > 1)
        base = g * span  # the system's first lane; its agents' part-0 lanes
        if wp.static(lanes > 1):
            part = i / slot_size
            i = i - part * slot_size
            # where the lane reads its agent's part sums: part p at part_0 + p part_stride (a lane
            # of no system reads its own slot, which is in range)
            part_0 = wp.where(g < systems_per_block, base + i, lane)
            part_stride = wp.where(g < systems_per_block, slot_size, 0)
        lead = part == 0  # the lane that writes agent i's outputs
        stage_0 = 0  # the RK4 stage loop's start: a constant, so that Warp unrolls the loop ...
        if wp.static(tiled):  # ... except with tiles: a runtime 0 (save_every >= 1) keeps one copy of
            stage_0 = wp.min(save_every, 0)  # their ~7k-instruction stage body, not four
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
        nlog2e = wp.static(-LOG2E)  # e^{-r} = 2^{-r log2 e}
        nlog2e_l = nlog2e / ls
        pp = wp.vec3(Cl, wp.where(wp.static(fast), nlog2e, inv_l), nlog2e_l)  # pair_force's parameters
        bs = beta[sr]
        h = dt
        x = wp.vec2(0.0, 0.0)
        v = wp.vec2(0.0, 0.0)
        a_i = float(0.0)
        lam_i = float(0.0)
        if i < n:
            x = x0[sr, i]
            v = v0[sr, i]
            a_i = alpha[sr, i]
            lam_i = lam[sr, i]
        slot = int(-1)
        if valid:
            slot = snapshot_slot[sr]
        alive = int(1)
        has_exited = int(0)  # early exit: this system stopped integrating
        exited = int(0)  # this launch's save point of the exit (< 0: in an earlier launch)
        busy = int(1)  # some system of this block still integrates (block-uniform)
        kind = int(0)  # exit_kind (kernels/exit.py EXIT_KINDS)
        streak = int(0)  # save points in a row at which the system was a merged flock
        own_only = int(0)  # this save interval sums only the agent's own swarm (kernels/exit.py)
        x_exit = wp.vec2(0.0, 0.0)
        v_swarm = wp.vec2(0.0, 0.0)  # the continuation's velocity of this agent's swarm
        if valid:
            streak = exit_streak_in[sr]  # a resumed launch continues the previous one's streak
            if exit_start[sr] >= 0:
                has_exited = 1
                exited = exit_start[sr] - k_start
                kind = exit_kind_in[sr]
                if i < n:
                    x_exit = x_exit_in[sr, i]
                    v_swarm = v_swarm_in[sr, i]
        for k in range(n_saves):
            # With one system per block ``alive`` is uniform over the block and a diverged system
            # stops early; with several, every lane keeps joining the gathers and only the update
            # is masked (a barrier must be reached by the whole block).
            if k > 0 and busy == 1 and (alive == 1 or systems_per_block > 1):
                # the agents whose pairs this agent sums: its system's, or its own swarm's while
                # the swarms are out of each other's reach (kernels/exit.py)
                j0 = base
                nj = n
                if own_only == 1:
                    j0 = wp.where(i < na, base, base + na)
                    nj = wp.where(i < na, na, n - na)
                if has_exited == 1 or alive == 0:
                    nj = 0  # a stopped system of a shared block only joins the gathers
                if wp.static(lanes > 1):  # this lane's part: an even-sized run of the pairs
                    size = ((nj + wp.static(lanes) - 1) / wp.static(lanes) + 1) / 2 * 2
                    j0 = j0 + part * size
                    nj = wp.max(wp.min(nj - part * size, size), 0)
                tile_mode = wp.where(own_only == 1, TILE_OWN, TILE_ALL)  # pair_loop "tiles"
                if nj == 0:
                    tile_mode = TILE_SKIP
                for _step in range(save_every):
                    # classical RK4; stage positions gathered into a block-wide tile at each stage
                    # (one barrier-synchronised gather per stage, nothing else leaves registers).
                    # The pair loop is inline: passing a tile to a @wp.func copies it (~8x slower on
                    # CPU, measured). Self-pairs need no branch: d = 0 exactly, so they add 0; the
                    # 1e-30 keeps r > 0 and changes no force above |d| ~ 1e-12.
                    xk = x
                    vk = v
                    sum_kx = wp.vec2(0.0, 0.0)
                    sum_kv = wp.vec2(0.0, 0.0)
                    for stage in range(stage_0, 4):
                        # the ratio form gathers scaled positions xs = a x, a = log2(e)/q: then
                        # u = e^{-r/q} = 2^{-|xs_j - xs_i|} takes no multiplication, and the force
                        # d (e_att - C/l e_rep) / r is the same in scaled units (d/r = a d / (a r))
                        xs = xk
                        if wp.static(ratio is not None):
                            xs = xk * wp.static(LOG2E / float(q_att))
                        f = wp.vec2(0.0, 0.0)
                        if wp.static(tiled and warps == 1):  # each pair once, systems packed (kernels/tiles.py)
                            f = newton_forces(xs, i, base, n, na, tile_mode, pp)
                        elif wp.static(tiled):  # each pair once in warp tiles; padded lanes sit far away
                            xf = wp.where(i < n, xs, wp.vec2(wp.static(FAR), wp.static(FAR)))
                            f = newton_forces(xf, i & 31, i / 32, base, n, na, tile_mode, pp)
                        else:
                            xt = wp.tile(xs, preserve_type=True)
                            # tile_extract, not xt[...]: a subscript adds a negative-index wrap per pair
                            if wp.static(ratio is not None):
                                # eight pairs per iteration (spreading the loop's index arithmetic over
                                # them), in the order of the plain loop, from an even index on so that
                                # each octet starts on an even slot (16-byte aligned) and two positions
                                # come per shared load (LDS.128): 15.125 issue slots a pair on sm_90
                                # (18.75 a pair at a time, 15.75 with a load per pair; bench/README.md)
                                odd = j0 % 2
                                if odd == 1 and nj > 0:
                                    f += pair_force(wp.tile_extract(xt, j0) - xs, pp)
                                half = (j0 + odd) / 2
                                ne = wp.max(nj - odd, 0)
                                for octet in range(ne / 8):
                                    first = 2 * (half + 4 * octet)
                                    for step8 in range(8):
                                        f += pair_force(wp.tile_extract(xt, first + step8) - xs, pp)
                                for rest in range(ne - ne % 8, ne):
                                    f += pair_force(wp.tile_extract(xt, 2 * half + rest) - xs, pp)
                            else:
                                for j in range(nj):
                                    f += pair_force(wp.tile_extract(xt, j0 + j) - xs, pp)
                        if wp.static(lanes > 1):  # the parts' sums, added in part order by every lane
                            ft = wp.tile(f, preserve_type=True)
                            f = wp.tile_extract(ft, part_0)
                            for other in range(1, wp.static(lanes)):
                                f += wp.tile_extract(ft, part_0 + other * part_stride)
                        kv = self_propulsion(vk, a_i, bs) + lam_i * f
                        kx = vk
                        weight, c = rk4_coefficients(stage)
                        sum_kx += weight * kx
                        sum_kv += weight * kv
                        xk = x + (c * h) * kx
                        vk = v + (c * h) * kv
                    if i < n and alive == 1 and has_exited == 0:
                        x = x + (h / 6.0) * sum_kx
                        v = v + (h / 6.0) * sum_kv

            if has_exited == 1 and i < n:
                x = rigid_translation(x_exit, v_swarm, float(k - exited) * (float(save_every) * h))

            # ---- feature record at save point k (kernels/record.py; lane i = 0 writes it) ----
            sums = record_features(x, v, base, n, na, valid, valid and i == 0 and lead, s, k, speed_limit[sr], features)
            finite = sums.finite
            if finite == 0.0:
                alive = 0
            if early_exit != 0:
                # the exit conditions of kernels/exit.py from this record's reductions (+1 gather)
                fa1 = wp.max(float(na), 1.0)
                fb1 = wp.max(float(n - na), 1.0)
                spread_i = wp.vec4(0.0, 0.0, 0.0, 0.0)
                if i < n:
                    com_own = wp.where(i < na, sums.sxa / fa1, sums.sxb / fb1)
                    spread_i = agent_spread(x, v, com_own, i < na, a_i, bs)
                st = wp.tile(spread_i, preserve_type=True)
                spread = wp.vec4(0.0, 0.0, 0.0, 0.0)
                for j in range(n):
                    spread = wp.max(spread, wp.tile_extract(st, base + j))
                if valid and k > 0 and has_exited == 0 and alive == 1:
                    kind, streak = exit_decision(sums, fa1, fb1, spread, exit_distance[sr], settle_tol, streak)
                    if kind != EXIT_NONE:
                        has_exited = 1
                        exited = k
                        x_exit = x
                        v_swarm = continuation_velocity(kind, sums, i < na, fa1, fb1)
                still = float(0.0)
                if valid and alive == 1 and has_exited == 0:
                    still = 1.0
                # at every save point, k = 0 included, so that a resumed launch decides as the
                # single launch did at that save point
                reach = swarms_out_of_reach(sums, fa1, fb1, spread, exit_distance[sr], float(save_every) * h)
                own_only = wp.where(early_exit == wp.static(EARLY_EXIT_SKIP) and still > 0.0 and reach, 1, 0)
                busy = wp.where(wp.tile_max(wp.tile(still))[0] > 0.0, 1, 0)
            if slot >= 0 and i < n and lead:
                if k % snapshot_stride == 0:
                    snap_x[slot, k / snapshot_stride, i] = x
                    snap_v[slot, k / snapshot_stride, i] = v
        if i < n and lead:
            x_out[s, i] = x
            v_out[s, i] = v
            x_exit_out[s, i] = x_exit
            v_swarm_out[s, i] = v_swarm
        if valid and i == 0 and lead:
            exit_index[s] = wp.where(has_exited == 1, exited + k_start, -1)
            exit_kind_out[s] = kind
            exit_streak_out[s] = streak

    return _integrate_collisions


# The same source compiled twice: accurate (default) and fast_math: CUDA --use_fast_math and rsqrtf,
# three special-function ops a pair (rsqrt, 2 ex2), two in the exponent-ratio variants (rsqrt, 1
# ex2, max(p, q) - 1 multiplications); on CPU only the rearranged arithmetic applies.
# Registers per thread on CUDA: ptxas gives the uncapped kernel 85-90 (sm_90); capping at 72
# (accurate) / 64 (fast math) buys resident warps for a few spilled bytes and was the fastest of
# {launch-bounds 512, 64, 72} at every size in the H100 occupancy sweep of 2026-12-14 (accurate
# +25-30 %, fast math +5 %). The cap also keeps MAX_BLOCK-thread blocks launchable (72 x 512 <
# 64K registers per SM); Warp takes it instead of launch_bounds (not both). Ignored on CPU.
CUDA_MAX_REGISTERS = {False: 72, True: 64}


def register_cap(fast_math: bool, max_registers: int | None = None) -> int:
    """Registers per thread a CUDA build of the integrator is capped at: ``max_registers`` where
    given, else the build's ``CUDA_MAX_REGISTERS`` (the cap also decides the launch shape)."""
    return CUDA_MAX_REGISTERS[bool(fast_math)] if max_registers is None else int(max_registers)


SAVE_EVERY_ARG = 12  # position of save_every among the kernel's inputs
integrate_collisions = wp.kernel(
    _make_integrate(False),
    enable_backward=False,
    cuda_max_registers=CUDA_MAX_REGISTERS[False],
)
integrate_collisions_fast = wp.kernel(
    _make_integrate(True),
    enable_backward=False,
    cuda_max_registers=CUDA_MAX_REGISTERS[True],
    module="unique",
    module_options={"fast_math": True},
)
_VARIANTS: dict[tuple, wp.Kernel] = {
    (False, None): integrate_collisions,
    (True, None): integrate_collisions_fast,
}


def integrate_kernel(
    fast_math: bool = False,
    max_registers: int | None = None,
    pair_loop: str = "all",
    exponent_ratio: tuple[int, int] | None = None,
    lanes: int = 1,
    warps: int | None = None,
    emulate: bool = False,
    slot: int = 0,
) -> wp.Kernel:
    """The integrator kernel: accurate or fast-math, capped at max_registers per thread on CUDA
    (None: ``CUDA_MAX_REGISTERS`` of the build; other caps are a benchmark tuning knob), with the
    pair loop ``pair_loop`` (``PAIR_LOOPS``); ``exponent_ratio`` (p, q) selects the fast build's
    one-exponential pair force, for systems whose 1/l is p/q (kernels/options.py); ``lanes``
    (``LANES``) lanes per agent; ``warps``: pair_loop "tiles" only, warps per system (kernels/tiles.py
    ``warps_of``), ``emulate`` its CPU build (lane exchanges through shared memory), ``slot`` the
    agents a system of one warp is packed in (its dense loop)."""
    if lanes not in LANES:
        raise ValueError(f"lanes={lanes!r} is not one of {', '.join(map(str, LANES))}")
    if pair_loop not in PAIR_LOOPS:
        raise ValueError(f"pair_loop={pair_loop!r} is not one of {', '.join(map(repr, PAIR_LOOPS))}")
    if pair_loop == "serial":  # one build, CPU only (kernels/serial.py)
        if exponent_ratio is not None or lanes != 1:
            raise ValueError("pair_loop='serial' has no exponent-ratio form and one thread per system")
        from sweepengine.kernels.serial import integrate_serial

        return integrate_serial
    if pair_loop == "tiles" and lanes != 1:
        raise ValueError(f"pair_loop='tiles' runs one lane per agent, not lanes={lanes}")
    if pair_loop == "tiles" and warps is None:
        raise ValueError("pair_loop='tiles' needs warps, the warps per system (kernels/tiles.py warps_of)")
    fast = bool(fast_math)
    ratio = None if exponent_ratio is None else (int(exponent_ratio[0]), int(exponent_ratio[1]))
    if ratio is not None and not fast:
        raise ValueError("exponent_ratio needs fast_math=True (the accurate build keeps both exponentials)")
    key = (fast, max_registers) if ratio is None else (fast, max_registers, ratio)
    key += () if lanes == 1 else (("lanes", lanes),)
    tiled = int(warps) if pair_loop == "tiles" else 0
    key += () if not tiled else (("tiles", tiled, bool(emulate), int(slot) if tiled == 1 else 0),)
    if key not in _VARIANTS:
        cap = register_cap(fast, max_registers)
        tag = ("" if ratio is None else f"_p{ratio[0]}q{ratio[1]}") + ("" if lanes == 1 else f"_l{lanes}")
        tag += "" if not tiled else f"_tiles{tiled}{'e' if emulate else ''}" + (f"s{slot}" if tiled == 1 else "")
        _VARIANTS[key] = wp.kernel(
            _make_integrate(fast, ratio, lanes, tiled, bool(emulate), int(slot)),
            name=f"integrate_collisions_f{int(fast)}_r{cap}{tag}",
            enable_backward=False,
            cuda_max_registers=cap,
            module="unique",
            module_options={"fast_math": fast},
        )
    return _VARIANTS[key]


def integrate(
    x0: np.ndarray,
    v0: np.ndarray,
    alpha: np.ndarray,
    lam: np.ndarray,
    n_a: np.ndarray,
    n_b: np.ndarray,
    beta: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,
    speed_limit: np.ndarray,
    *,
    dt: float,
    n_saves: int,
    save_every: int,
    snapshot_slot: np.ndarray,
    snapshot_stride: int,
    device: str = "cpu",
    fast_math: bool = False,
    systems_per_block: int | None = None,
    block_dim: int | None = None,
    arrays: bool = False,
    max_registers: int | None = None,
    exit_distance: np.ndarray | None = None,
    settle_tol: float = SETTLE_TOLERANCE,
    resume: dict[str, np.ndarray] | None = None,
    k_start: int = 0,
    pair_loop: str = "all",
    exponent_ratio: tuple[int, int] | None = None,
    lanes: int | None = 1,
) -> dict[str, np.ndarray]:
    """Launch ``integrate_collisions`` once for the whole batch; NumPy in, NumPy out.

    Shapes: x0, v0 [S, M, 2]; alpha, lam [S, M]; n_a, n_b, beta, C, l, speed_limit,
    snapshot_slot [S] (slot -1: no snapshots). Returns ``features`` [S, n_saves, N_FEATURES],
    ``snap_x``/``snap_v`` [n_slots, n_snap_times, M, 2], ``x``/``v`` [S, M, 2] (final state).
    ``fast_math`` uses the --use_fast_math build on CUDA (same as the accurate one on CPU);
    ``systems_per_block`` / ``block_dim`` override ``launch_shape``; ``arrays=True`` returns the
    Warp device arrays instead of NumPy copies, without synchronising, and under ``"launch"`` the
    ``wp.launch_tiled`` keyword arguments, to launch again on the resident inputs (benchmarks;
    ``launch["inputs"][SAVE_EVERY_ARG]`` is save_every). ``max_registers`` caps registers per
    thread on CUDA (``integrate_kernel``). ``exit_distance`` [S] (kernels/exit.py's
    ``interaction_cutoff``) turns early exit on with tolerance ``settle_tol``; None integrates every
    system to the end. ``exit_index`` [S] is each system's exit save point (-1: never),
    ``exit_kind`` [S] its continuation (kernels/exit.py ``EXIT_KINDS``: apart or merged flock).
    ``resume`` (a previous launch's outputs, x0/v0 its ``x``/``v``) and ``k_start`` (the run's
    save point of this launch's first record) continue a longer run in several launches, bit for
    bit as one launch; ``x_exit``/``v_swarm`` [S, M, 2] and ``exit_streak`` [S] (save points in a
    row as a merged flock) are returned for that. ``pair_loop``
    "serial" integrates each system in one CPU thread (kernels/serial.py; ``fast_math`` and the
    launch-shape arguments do not apply to it). ``exponent_ratio`` (p, q), fast_math only: the
    one-exponential pair force, valid when every system's 1/l is p/q (ValueError naming the first
    system that is not; kernels/options.py ``exponent_ratio``). ``lanes``: lanes per agent
    (``LANES``); None takes ``launch.lanes_per_agent`` for the batch, or 1 where
    ``systems_per_block`` or ``block_dim`` is given (CPU: 1). More than one lane changes the order in which an
    agent's pairs are summed, so records agree with one lane's to round-off, not bit for bit.
    """
    S, M = x0.shape[:2]
    if exponent_ratio is not None:  # checked once per distinct l, not per system
        want = tuple(int(t) for t in exponent_ratio)
        l_all = np.broadcast_to(np.asarray(l, dtype=np.float64), (S,))
        for l_s in np.unique(l_all):
            found = ratio_of(float(l_s))
            if found != want:
                s_ = int(np.flatnonzero(l_all == l_s)[0])
                raise ValueError(f"exponent_ratio={want} does not hold for system {s_}: l={l_s} gives {found}")
    if pair_loop == "serial":  # a thread per system (kernels/serial.py), CPU only
        if wp.get_device(device).is_cuda:
            raise ValueError(f"pair_loop='serial' runs on the CPU only, not on {device}")
        from sweepengine.kernels.serial import SCRATCH_ROWS

        lanes = lanes or 1
        kernel = integrate_kernel(pair_loop=pair_loop, exponent_ratio=exponent_ratio, lanes=lanes)
        spb, B = 1, 1
    else:
        cap = register_cap(fast_math, max_registers)
        if lanes is None:
            forced = systems_per_block is not None or block_dim is not None or pair_loop == "tiles"
            lanes = 1 if forced else launch_rules.lanes_per_agent(S, M, device, cap)
        if lanes * M > MAX_BLOCK:
            raise ValueError(f"lanes={lanes} x M={M} agents exceeds the kernel's block limit {MAX_BLOCK}")
        if pair_loop == "tiles":  # systems in whole warps, or packed up to 32 agents (kernels/tiles.py)
            W = warps_of(M)
            emulate = W > 1 and not wp.get_device(device).is_cuda  # warp tiles on a CPU (the packed loop runs as is)
            kernel = integrate_kernel(fast_math, max_registers, pair_loop, exponent_ratio, lanes, W, emulate, M)
            spb, B = launch_shape(32 * W if W > 1 else M, device, systems_per_block, block_dim, registers=cap)
            B = spb * 32 * W if W > 1 else B
        else:
            kernel = integrate_kernel(fast_math, max_registers, pair_loop, exponent_ratio, lanes)
            spb, B = launch_shape(lanes * M, device, systems_per_block, block_dim, registers=cap)
    with wp.ScopedDevice(device):
        out = record_buffers(S, M, n_saves, snapshot_slot, snapshot_stride)  # in the kernel's output order
        out["exit_index"] = wp.full(S, -1, dtype=int)
        out["exit_kind"] = wp.zeros(S, dtype=int)
        out["exit_streak"] = wp.zeros(S, dtype=int)
        out["x_exit"] = wp.zeros((S, M), dtype=wp.vec2)
        out["v_swarm"] = wp.zeros((S, M), dtype=wp.vec2)
        # the serial kernel's scratch; the block kernel takes a (1, 1) placeholder in that slot
        react = wp.zeros((S, M * SCRATCH_ROWS) if pair_loop == "serial" else (1, 1), dtype=wp.vec2)
        start = np.full(S, -1, np.int32) if resume is None else np.asarray(resume["exit_index"], np.int32)
        kind_in = np.zeros(S, np.int32) if resume is None else np.asarray(resume["exit_kind"], np.int32)
        streak_in = np.zeros(S, np.int32) if resume is None else np.asarray(resume["exit_streak"], np.int32)
        zeros = np.zeros((S, M, 2), np.float32)
        x_exit_in = zeros if resume is None else resume["x_exit"]
        v_swarm_in = zeros if resume is None else resume["v_swarm"]
        cutoff = np.zeros(S) if exit_distance is None else np.minimum(exit_distance, np.finfo(np.float32).max)
        first = leading_inputs(x0, v0, alpha, lam, n_a, n_b, beta, C, l, speed_limit,
                               dt, n_saves, save_every, snapshot_slot, snapshot_stride)  # fmt: skip
        if pair_loop == "tiles" and W > 1:
            first[-1] = 32 * W  # the kernel's slot: whole warps (the arrays stay [S, M])
        launch = dict(
            kernel=kernel,
            dim=[-(-S // spb)],
            inputs=[
                *first,
                early_exit_mode(exit_distance is not None),
                device_array(cutoff),
                device_array(start, np.int32),
                device_array(kind_in, np.int32),
                device_array(streak_in, np.int32),
                int(k_start),
                device_vec2(x_exit_in),
                device_vec2(v_swarm_in),
                float(settle_tol),
                int(spb),  # last: benchmarks read it back as inputs[-1]
            ],
            outputs=[*out.values(), react],
            block_dim=B,
            device=device,
            tiled=pair_loop != "serial",
        )
        run_launch(launch)
        if arrays:
            return {**out, "launch": launch, "lanes": lanes}
        return {name: a.numpy() for name, a in out.items()}
