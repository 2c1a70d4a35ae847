###########################################################################
# Newton's third law in warp tiles: each unordered pair of a system evaluated once
#
# The pair loop of the integrator's pair_loop "tiles" (kernels/collide.py). A system occupies W
# whole warps of 32 lanes (agent i in lane i % 32 of warp i // 32; lanes past its n agents sit at
# FAR, where every pair force is exactly 0). At every RK4 stage warp w evaluates
#
#   - its diagonal tile: its c agents on a circle of c lanes, offsets 1 .. (c - 1) // 2 with the
#     reaction, and offset c / 2 (even c) once per direction;
#   - the off-diagonal tiles with warps w + 1 .. w + (W - 1) // 2 (mod W), and w + W / 2 for
#     w < W / 2 when W is even,
#
# so that every unordered pair is evaluated exactly once (offset c / 2: once per direction, as
# the plain loop does). A last warp of at most 16 agents takes part in its off-diagonal tiles in
# replicas (lane l: agent l % q, q the least power of two >= its count): q steps a tile, not 32.
# In a tile, lane l holds its own agent's force and a guest accumulator for
# the other warp's agent (l + s) % 32 at step s; accumulator and guest position move one lane down
# after every step (warp shuffles), so a tile needs no shared memory and no atomics, and the sums
# keep one fixed order. The guest sums of the off-diagonal tiles are published once per stage
# through one shared tile (one barrier) and each agent adds the ones addressed to it, in tile
# order. Per unordered pair: the pair force (two special-function ops in the exponent-ratio form),
# four fused multiply-adds and four shuffles, instead of twice the pair force
# (bench/README.md "Newton's third law in warp tiles").
#
# While a system's swarms are out of each other's reach (kernels/exit.py, early exit's
# own-swarm-only mode), tiles between warps of different swarms are skipped and the tiles of the
# warp holding both swarms' agents mask their cross-swarm pairs. ``emulate`` builds the same
# schedule with every lane exchange through shared memory, for a CPU: there a block's lanes run
# as one cooperative block, so nothing may branch per warp, and the masks stand in for branches.
#
# Systems of at most 32 agents (one warp) are instead packed as the default loop packs them and
# take ``make_slot_forces``: each agent evaluates its pairs at offsets 1 .. (n - 1) // 2 on the
# circle of its system's n agents, and the reactions go through one shared tile a stage.
#
# Reference publications
#   L. Nyland, M. Harris, J. Prins, "Fast N-body simulation with CUDA", GPU Gems 3, ch. 31 (2007).
#   J. Hindes, V. Edwards, M. A. Hsieh, I. B. Schwartz,
#   "Critical transition for colliding swarms", Phys. Rev. E 103, 062602 (2021).
###########################################################################
"""Pair sums with Newton's third law for the block integrator (kernels/collide.py): warp tiles, and
a packed loop for systems of one warp."""

from __future__ import annotations

import warp as wp

from sweepengine.kernels.forces import morse_force, morse_force_fast
from sweepengine.kernels.launch import MAX_BLOCK

__all__ = ["FAR", "MAX_WARPS", "TILE_ALL", "TILE_OWN", "TILE_SKIP", "make_newton_forces", "make_pair_force",
           "make_slot_forces",
           "tile_plan", "warps_of"]  # fmt: skip

FAR = 1.0e18  # position of a lane past a system's agents: its pair forces are exactly 0
MAX_WARPS = MAX_BLOCK // 32  # warps per system: the block integrator's limit (kernels/launch.py)
MAX_DIAGONAL_STEPS = 15  # (32 - 1) // 2: the diagonal tile's steps with the reaction in a full warp

#: what a warp does with a tile: nothing (a stopped system), every pair, or only the pairs of one
#: swarm (early exit's own-swarm-only mode)
TILE_SKIP, TILE_ALL, TILE_OWN = wp.constant(0), wp.constant(1), wp.constant(2)


def warps_of(M: int) -> int:
    """Warps per system for systems of up to M agents: ceil(M / 32) (ValueError past MAX_WARPS)."""
    W = max(1, -(-int(M) // 32))
    if W > MAX_WARPS:
        raise ValueError(f"pair_loop='tiles' takes at most {32 * MAX_WARPS} agents per system, not {M}")
    return W


def tile_plan(W: int) -> list[tuple[int, bool]]:
    """Off-diagonal tiles of warp w of a W-warp system: (guest warp offset, only for w < W/2)."""
    plan = [(dd, False) for dd in range(1, (W - 1) // 2 + 1)]
    if W % 2 == 0 and W > 1:
        plan.append((W // 2, True))
    return plan


@wp.func_native(
    """
#if defined(__CUDA_ARCH__)
    return wp::vec_t<2, float>(__shfl_sync(0xffffffffu, v[0], src), __shfl_sync(0xffffffffu, v[1], src));
#else
    return v;
#endif
"""
)
def shuffle(v: wp.vec2, src: int, own: int) -> wp.vec2:
    """The value of v in lane ``src`` of the calling warp (CUDA; every lane of the warp must call;
    ``own``, the warp's first thread in the block, is ``shared_swap``'s)."""
    ...


@wp.func
def shared_swap(v: wp.vec2, src: int, own: int):
    """``shuffle`` through a shared tile (a barrier each): the same values on any device."""
    return wp.tile_extract(wp.tile(v, preserve_type=True), own + src)


def make_pair_force(fast: bool, ratio_force=None):
    """The build's pair force as f(d, pp): pp = (C/l, -log2 e, -log2(e)/l) in the fast build,
    (C/l, 1/l, 0) in the accurate one, (C/l, 0, 0) with the exponent-ratio force ``ratio_force``
    (kernels/forces.py; d then in its scaled units)."""

    @wp.func
    def pair_force(d: wp.vec2, pp: wp.vec3):
        if wp.static(ratio_force is not None):
            return ratio_force(d, pp[0])
        if wp.static(fast):
            return morse_force_fast(d, pp[0], pp[1], pp[2])
        return morse_force(d, pp[0], pp[1])

    return pair_force


@wp.func
def kept(mode: int, lane_a: int, split_a: int, lane_b: int, split_b: int):
    """1.0 if a tile in ``mode`` keeps the pair of lane_a of a warp whose swarm B starts at lane
    split_a and lane_b of one whose starts at split_b, else 0.0: TILE_SKIP keeps none, TILE_ALL
    every pair, TILE_OWN those of two agents of one swarm."""
    keep = wp.where(mode != TILE_SKIP, 1.0, 0.0)
    if mode == TILE_OWN and (lane_a < split_a) != (lane_b < split_b):
        keep = 0.0
    return keep


def _make_diagonal(pair_force, masked: bool, emulate: bool):
    """The diagonal tile of a warp: (force on this lane's agent, its reaction sums) on a circle of c."""
    swap = shared_swap if emulate else shuffle

    @wp.func
    def diagonal(x: wp.vec2, l: int, c: int, split: int, mode: int, pp: wp.vec3, own: int):
        H = (c - 1) / 2
        nxt = wp.where(l + 1 < c, l + 1, 0)
        if l >= c:
            nxt = l  # a padded lane keeps its own (far, force-free) values
        home = wp.where(l < c, (l + c - H - 1) % wp.max(c, 1), l)  # lane holding agent l's guest sum
        f = wp.vec2(0.0, 0.0)
        guest = wp.vec2(0.0, 0.0)
        xg = swap(x, nxt, own)
        jl = nxt  # the guest's lane
        n_steps = H
        if wp.static(emulate):  # every warp the most steps, masked past its own
            n_steps = wp.static(MAX_DIAGONAL_STEPS)
        for st in range(n_steps):
            force = pair_force(xg - x, pp)
            if wp.static(masked):
                force = wp.where(st < H, kept(mode, l, split, jl, split), 0.0) * force
            f += force
            moved = swap(guest - force, nxt, own)
            moved_x = swap(xg, nxt, own)
            if wp.static(emulate):  # past this warp's H steps nothing moves
                guest = wp.where(st < H, moved, guest)
                xg = wp.where(st < H, moved_x, xg)
            else:
                guest = moved
                xg = moved_x
            if wp.static(masked):
                if st < H:
                    jl = wp.where(jl + 1 < c, jl + 1, 0)
        if c % 2 == 0 and c > 0:  # offset c / 2: agent (l + c / 2) % c, once per direction
            force = pair_force(xg - x, pp)
            if wp.static(masked):
                force = kept(mode, l, split, jl, split) * force
            f += force
        return f + swap(guest, home, own)

    return diagonal


def _make_offdiagonal(pair_force, masked: bool, emulate: bool):
    """An off-diagonal tile: (force on this lane's agent from the guest warp, the guests' reactions)."""
    swap = shared_swap if emulate else shuffle

    @wp.func
    def offdiagonal(x: wp.vec2, xg: wp.vec2, l: int, hm: int, gm: int, split: int, split_g: int, mode: int,
                    pp: wp.vec3, own: int, q: int):  # fmt: skip
        # hm, gm: 31, or q - 1 for the side holding a remainder of at most q <= 16 agents in
        # replicas (lane l: agent l & (q - 1)); q: the tile's steps (32, or that q)
        down = (l + 1) & 31  # the lane the guest sums come from at each step
        f = wp.vec2(0.0, 0.0)
        guest = wp.vec2(0.0, 0.0)
        n_steps = q
        if wp.static(emulate):  # every warp the most steps, masked past its own
            n_steps = 32
        for st in range(n_steps):
            force = pair_force(xg - x, pp)
            if wp.static(masked):
                force = kept(mode, l & hm, split, ((l + st) & 31) & gm, split_g) * force
            if wp.static(emulate):
                force = wp.where(st < q, 1.0, 0.0) * force
            f += force
            moved = swap(guest - force, down, own)
            moved_x = swap(xg, down, own)
            if wp.static(emulate):
                guest = wp.where(st < q, moved, guest)
                xg = wp.where(st < q, moved_x, xg)
            else:
                guest = moved
                xg = moved_x
        if wp.static(emulate) or q < 32:  # a remainder tile: sum the replicas' parts
            for k in range(5):
                m = 16 >> k  # lanes l and l ^ m hold parts of one agent's sum for m >= q
                f_other = swap(f, l ^ m, own)
                g_other = swap(guest, l ^ m, own)
                if m >= q:
                    if hm != 31:
                        f = f + f_other
                    if gm != 31:
                        guest = guest + g_other
            # a full guest warp's sums after q steps sit q lanes below their home lane
            home = swap(guest, (l - q) & 31, own)
            if hm != 31:
                guest = home
        return f, guest

    return offdiagonal


@wp.func
def remainder_segment(n: int):
    """(r, q) of a system of n >= 1 agents: its last warp r holds c = n - 32 r agents, and q is
    the segment they are replicated in for its off-diagonal tiles: the least power of two >= c
    where c <= 16 (32 / q replicas; a tile with it takes q steps), else 32 (no replicas)."""
    r = wp.max(n - 1, 0) / 32
    c = n - 32 * r
    q = int(32)
    if c <= 16:
        q = int(1)
        for _k in range(4):
            if q < c:
                q = q * 2
    return r, q


@wp.func
def tile_mode(mode: int, w: int, g: int, na: int):
    """What warp w does with its tile with warp g: ``mode`` (TILE_SKIP / TILE_ALL / TILE_OWN) of
    the system, where own-swarm-only becomes TILE_SKIP between warps of different swarms, TILE_ALL
    inside one swarm and stays TILE_OWN for a warp holding agents of both."""
    if mode != TILE_OWN:
        return mode
    a_w = (w + 1) * 32 <= na  # warp w holds swarm-A agents only
    b_w = w * 32 >= na
    a_g = (g + 1) * 32 <= na
    b_g = g * 32 >= na
    if (a_w and b_g) or (b_w and a_g):
        return TILE_SKIP
    if (a_w and a_g) or (b_w and b_g):
        return TILE_ALL
    return TILE_OWN


def make_newton_forces(W: int, pair_force, emulate: bool = False):
    """The tile pair sum of systems of W warps as a Warp function
    ``newton_forces(xs, l, w, base, n, na, mode, pp) -> f``: the pair force on this lane's agent
    from all others of its system (vec2, the pair force's units). xs: this lane's position (scaled
    as the pair force wants; FAR past the system's n agents), l its lane in warp w of the system,
    base the system's first lane in the block, na its swarm-A agents, mode TILE_SKIP / TILE_ALL /
    TILE_OWN (uniform over the system), pp the parameters of ``pair_force`` (``make_pair_force``).
    Every lane of the block must call it (two block-wide gathers)."""
    plan = tile_plan(W)
    D = len(plan)
    halved = W // 2 if W % 2 == 0 and W > 1 else -1  # the offset whose tile only warps w < W/2 run
    guest_vec = wp.types.vector(length=2 * max(D, 1), dtype=float)
    diag_all = _make_diagonal(pair_force, False, emulate)
    diag_own = _make_diagonal(pair_force, True, emulate)
    off_all = _make_offdiagonal(pair_force, False, emulate)
    off_own = _make_offdiagonal(pair_force, True, emulate)

    @wp.func
    def newton_forces(xs: wp.vec2, l: int, w: int, base: int, n: int, na: int, mode: int, pp: wp.vec3):
        own = base + w * 32  # this warp's first lane
        split = na - w * 32  # the lane where this warp's swarm-B agents start
        c = wp.clamp(n - w * 32, 0, 32)
        xt = wp.tile(xs, preserve_type=True)
        f = wp.vec2(0.0, 0.0)
        m = tile_mode(mode, w, w, na)
        if wp.static(emulate):
            f = diag_own(xs, l, c, split, m, pp, own)
        else:  # warp-uniform branches
            if m == TILE_ALL:
                f = diag_all(xs, l, c, split, m, pp, own)
            elif m == TILE_OWN:
                f = diag_own(xs, l, c, split, m, pp, own)
        sums = guest_vec()
        r, q = remainder_segment(n)
        for t in range(wp.static(D)):
            g = (w + t + 1) % wp.static(W)
            m = tile_mode(mode, w, g, na)
            if (t + 1 == wp.static(halved) and w >= wp.static(W // 2)) or c == 0 or n <= g * 32:
                m = TILE_SKIP  # the halved tile's other half, or a warp of padding only
            # a remainder of at most 16 agents (warp r) takes part in replicas: q steps, not 32
            hm = wp.where(w == r and q < 32, q - 1, 31)
            gm = wp.where(g == r and q < 32, q - 1, 31)
            steps = wp.where(hm != 31 or gm != 31, q, 32)
            xh = wp.tile_extract(xt, own + (l & hm))
            xg = wp.tile_extract(xt, base + g * 32 + (l & gm))
            ft = wp.vec2(0.0, 0.0)
            guest = wp.vec2(0.0, 0.0)
            if wp.static(emulate):
                ft, guest = off_own(xh, xg, l, hm, gm, split, na - g * 32, m, pp, own, steps)
            else:
                if m == TILE_ALL:
                    ft, guest = off_all(xh, xg, l, hm, gm, split, na - g * 32, m, pp, own, steps)
                elif m == TILE_OWN:
                    ft, guest = off_own(xh, xg, l, hm, gm, split, na - g * 32, m, pp, own, steps)
            f += ft
            sums[2 * t] = guest[0]
            sums[2 * t + 1] = guest[1]
        if wp.static(D > 0):
            published = wp.tile(sums, preserve_type=True)
            for t in range(wp.static(D)):
                src = base + ((w - t - 1 + wp.static(W)) % wp.static(W)) * 32 + l  # the writer of my sums
                f += wp.vec2(wp.tile_extract(published, src, 2 * t), wp.tile_extract(published, src, 2 * t + 1))
        return wp.where(l < c, f, wp.vec2(0.0, 0.0))  # a replica's sums are not a padded lane's

    return newton_forces


def make_slot_forces(M: int, pair_force):
    """Newton's third law for systems of at most 32 agents packed as densely as the default loop
    packs them (slot M, several systems a warp), without warp shuffles, as a Warp function
    ``slot_forces(xs, i, base, n, na, mode, pp) -> f`` (arguments as ``newton_forces``'s, i the
    agent's index in its system; xs of a lane past the system's agents is not read).

    Agent i evaluates its pairs with agents (i + s) mod n for s = 1 .. (n - 1) // 2 and keeps
    each reaction in a register vector, and with (i + n/2) mod n for even n once in each
    direction (with TILE_OWN the circle is the agent's own swarm, so that it needs no masks). The
    vectors are published once a stage through one shared tile of vectors (one barrier), and
    agent j adds the reaction of offset s from agent (j - s) mod n, in offset order. One vector a
    lane keeps one base address, two components come per 64-bit load, and a stride of
    2 ((M - 1) // 2) words has no bank conflicts at M = 20 (offline sm_90: the integrator's stage
    at M = 20 is 325 instructions a lane; 1.016x the default loop's pairs/s on an H200,
    bench/README.md "Blosc store, rebalancing, the packed loop measured"). Every lane of the
    block must call it."""
    if M > 32:
        raise ValueError(f"slot_forces keeps (M - 1) // 2 reactions a lane: at most 32 agents, not {M}")
    HM = max((M - 1) // 2, 1)
    reactions = wp.types.vector(length=2 * HM, dtype=float)

    @wp.func
    def slot_forces(xs: wp.vec2, i: int, base: int, n: int, na: int, mode: int, pp: wp.vec3):
        xt = wp.tile(xs, preserve_type=True)
        # the circle: the system's n agents, or with TILE_OWN the agent's own swarm (its first
        # agent lo, c of them), so that own-swarm sums take no masks
        lo = int(0)
        c = n
        if mode == TILE_OWN:
            lo = wp.where(i < na, 0, na)
            c = wp.where(i < na, na, n - na)
        k = i - lo  # the agent's place on its circle
        first = base + lo
        active = i < n and mode != TILE_SKIP
        H = int(0)
        if active:
            H = (c - 1) / 2
        f = wp.vec2(0.0, 0.0)
        r = reactions()
        if H > 0:
            j = k
            for st in range(wp.static(HM)):
                j = wp.where(j + 1 < c, j + 1, 0)  # (k + st + 1) mod c
                # past H the partner is the agent itself: d = 0 exactly, so the pair adds 0
                fp = pair_force(wp.tile_extract(xt, first + wp.where(st < H, j, k)) - xs, pp)
                f += fp
                r[2 * st] = -fp[0]
                r[2 * st + 1] = -fp[1]
        if active and c % 2 == 0:  # offset c / 2: once in each direction, no reaction
            jh = wp.where(k + c / 2 < c, k + c / 2, k - c / 2)
            f += pair_force(wp.tile_extract(xt, first + jh) - xs, pp)
        published = wp.tile(r, preserve_type=True)
        if H > 0:  # the reactions addressed to agent i; past a writer's H they are 0
            src = k
            for st in range(wp.static(HM)):
                src = wp.where(src > 0, src - 1, c - 1)  # (k - st - 1) mod c
                f += wp.vec2(wp.tile_extract(published, first + src, 2 * st),
                             wp.tile_extract(published, first + src, 2 * st + 1))  # fmt: skip
        return f

    return slot_forces
