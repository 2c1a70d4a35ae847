"""Newton's third law on the GPU as a pair-tiled decomposition: warp tiles against the engine's loop.

    python bench/newton_tiles.py --device cuda:0 --out bench/results/newton-tiles-gpu.json

The experiment of the early-exit issue's item 4 that the removed pair_loop "newton" did not make:
that loop evaluated each unordered pair once but sent the reaction through two global-memory
``atomicAdd`` per pair (0.24-0.29x the default in fast math, bench/README.md). Here the reaction
never leaves the streaming multiprocessor and no atomic is used, so the sums keep a fixed order:

- each system occupies W whole warps (agent i in lane i % 32 of warp i // 32; lanes past the
  system's n agents sit at a far position, where every pair force is exactly 0);
- warp w evaluates its **diagonal tile** (its c agents on a circle of c lanes, offsets
  1..(c - 1) // 2, and c / 2 for even c) and the off-diagonal tiles with warps w+1 .. w+D
  (mod W), D = (W - 1) // 2, plus w + W/2 for w < W/2 when W is even: each unordered pair of
  agents exactly once (offset c / 2 of a diagonal tile: once per direction, no reaction);
- in a tile, lane l holds its own agent's force and a **guest accumulator** for agent
  (l + s) % 32 of the other warp at step s, which moves one lane down after every step
  (``__shfl_sync``): after a full round it is back in its agent's lane;
- the guest sums are published once per stage through one shared tile (one barrier) and each
  agent adds the D sums addressed to it, in a fixed order.

Per unordered pair: one shared load, the pair force (two special-function ops: rsqrt, exp2), four
fused multiply-adds and two shuffles, instead of twice the pair force. Both kernels here run the
same harness: ``reps`` stages of (gather the scaled positions into a tile, sum every agent's pair
forces, x += eps f), fast math at the engine's 64-register cap, the exponent-ratio pair force at
l = 0.75 (u = 2^{-|d|}, e^{-r} = u^3, e^{-r/l} = u^4; kernels/forces.py). "direct" is the engine's
loop (each agent sums all of its pairs, eight per iteration, two positions per shared load, as
kernels/collide.py), at the engine's default block packing. Pairs are counted M (M - 1) per system
and stage for both, so the pairs the tiled kernel no longer computes count as done. Before timing,
both kernels' forces are checked against a float64 NumPy reference. CUDA only (the tiles use warp
shuffles; on a CPU, kernels/serial.py already applies the third law per thread).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

from sweepengine.bench import write_results
from sweepengine.kernels.forces import LOG2E, make_morse_force_ratio
from sweepengine.kernels.launch import cuda_launch_shape
from sweepengine.kernels.reference import interaction_forces

wp.config.enable_cpu_blocks = True  # cooperative CPU blocks for the emulated tiles (kernels/collide.py)

C, L = 10.0 / 9.0, 0.75  # the Fig.-4 cell; 1/l = 4/3: p = 4, q = 3
SCALE = LOG2E / 3.0  # positions are gathered scaled by log2(e)/q, as the engine's ratio form does
KINDS = ("direct", "tiles", "tiles_rotate")  # the engine's loop; warp tiles, guests read / rotated
FAR = 1.0e18  # position of a lane past a system's agents: its pair forces are exactly 0


#: the engine's exponent-ratio Morse force at p/q = 4/3 on scaled d (kernels/collide.py)
pair_force = make_morse_force_ratio(4, 3)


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
    ``own``, the warp's first thread, is ``shared_swap``'s)."""
    ...


def make_direct():
    """The engine's pair loop in the harness: a thread per agent, systems of slot M packed per block."""

    def direct(
        xs: wp.array2d(dtype=wp.vec2),
        n_agents: wp.array(dtype=int),
        slot: int,
        systems_per_block: int,
        n_systems: int,
        reps: int,
        eps: float,
        C_over_l: float,
        f_out: wp.array2d(dtype=wp.vec2),
    ):
        b, lane = wp.tid()
        g = lane / slot
        i = lane - g * slot
        s = b * systems_per_block + g
        valid = g < systems_per_block and s < n_systems
        sr = wp.where(valid, s, 0)
        n = int(0)
        if valid:
            n = n_agents[sr]
        x = wp.vec2(0.0, 0.0)
        if i < n:
            x = xs[sr, i]
        j0 = g * slot
        f = wp.vec2(0.0, 0.0)
        for _rep in range(reps):
            xt = wp.tile(x, preserve_type=True)
            f = wp.vec2(0.0, 0.0)
            odd = j0 % 2
            if odd == 1 and n > 0:
                f += pair_force(wp.tile_extract(xt, j0) - x, C_over_l)
            half = (j0 + odd) / 2
            ne = wp.max(n - odd, 0)
            for octet in range(ne / 8):
                first = 2 * (half + 4 * octet)
                for step8 in range(8):
                    f += pair_force(wp.tile_extract(xt, first + step8) - x, C_over_l)
            for rest in range(ne - ne % 8, ne):
                f += pair_force(wp.tile_extract(xt, 2 * half + rest) - x, C_over_l)
            if i < n:
                x = x + eps * f
        if i < n:
            f_out[sr, i] = f

    return wp.kernel(direct, name="newton_tiles_direct", enable_backward=False, cuda_max_registers=64, module="unique",
                     module_options={"fast_math": True})  # fmt: skip


def tile_plan(W: int) -> list[tuple[int, bool]]:
    """Off-diagonal tiles of warp w of a W-warp system: (guest offset dd, only for w < W/2)."""
    plan = [(dd, False) for dd in range(1, (W - 1) // 2 + 1)]
    if W % 2 == 0 and W > 1:
        plan.append((W // 2, True))
    return plan


@wp.func
def shared_swap(v: wp.vec2, src: int, own: int):
    """``shuffle`` through a shared tile (a barrier each): the same values on any device."""
    return wp.tile_extract(wp.tile(v, preserve_type=True), own + src)


def make_tiles(W: int, rotate: bool = False, emulate: bool = False):
    """The warp-tile kernel for systems of W warps (``tile_plan``; the module docstring). ``rotate``:
    the guests' positions travel with their sums (two more shuffles a pair, no shared load and no
    index arithmetic) instead of being read from the positions' tile at lane (l + s) % 32.
    ``emulate``: every lane exchange through shared memory (``shared_swap``) instead of warp
    shuffles, so that the tile schedule can be checked on a CPU."""
    plan = tile_plan(W)
    assert [dd for dd, _ in plan] == list(range(1, len(plan) + 1))
    halved = W // 2 if W % 2 == 0 and W > 1 else -1  # the offset whose tile only warps w < W/2 run
    guest_vec = wp.types.vector(length=2 * max(len(plan), 1), dtype=float)
    lane_swap = shared_swap if emulate else shuffle

    def tiles(
        xs: wp.array2d(dtype=wp.vec2),
        n_agents: wp.array(dtype=int),
        systems_per_block: int,
        n_systems: int,
        reps: int,
        eps: float,
        C_over_l: float,
        f_out: wp.array2d(dtype=wp.vec2),
    ):
        b, lane = wp.tid()
        warp_id = lane / 32
        l = lane - warp_id * 32  # noqa: E741
        g = warp_id / wp.static(W)
        w = warp_id - g * wp.static(W)
        i = w * 32 + l
        s = b * systems_per_block + g
        valid = s < n_systems
        sr = wp.where(valid, s, 0)
        n = int(0)
        if valid:
            n = n_agents[sr]
        x = wp.vec2(FAR, FAR)
        if i < n:
            x = xs[sr, i]
        base = g * wp.static(32 * W)
        own = base + w * 32  # this warp's first lane
        down = (l + 1) & 31  # the lane the guest sums come from at each step
        # diagonal tile: the warp's c agents on a circle of c lanes, offsets 1..H = (c - 1) // 2
        # with the guest's reaction, and offset c / 2 (even c) once per direction; the guest's
        # position travels with its sum (one system per warp at N = 10 uses 10 steps, not 16)
        c = wp.clamp(n - w * 32, 0, 32)
        H = (c - 1) / 2
        nxt = wp.where(l + 1 < c, l + 1, 0)
        if l >= c:
            nxt = l  # a padded lane keeps its own (far, force-free) values
        home = wp.where(l < c, (l + c - H - 1) % wp.max(c, 1), l)  # lane holding agent l's guest sum
        f = wp.vec2(0.0, 0.0)
        for _rep in range(reps):
            xt = wp.tile(x, preserve_type=True)
            f = wp.vec2(0.0, 0.0)
            guest = wp.vec2(0.0, 0.0)
            xg = lane_swap(x, nxt, own)
            if wp.static(emulate):  # block-wide swaps: every warp takes the most steps, masked
                for st in range(15):
                    on = st < H
                    force = wp.where(on, pair_force(xg - x, C_over_l), wp.vec2(0.0, 0.0))
                    f += force
                    guest = wp.where(on, lane_swap(guest - force, nxt, own), guest)
                    xg = wp.where(on, lane_swap(xg, nxt, own), xg)
            else:
                for _st in range(H):  # warp-uniform
                    force = pair_force(xg - x, C_over_l)
                    f += force
                    guest = lane_swap(guest - force, nxt, own)
                    xg = lane_swap(xg, nxt, own)
            if c % 2 == 0 and c > 0:
                f += pair_force(xg - x, C_over_l)  # offset c / 2: agent (l + c / 2) % c
            f += lane_swap(guest, home, own)
            sums = guest_vec()
            for t in range(wp.static(len(plan))):
                # tile_plan's entry t: offset t + 1; the halved one (even W) only for warps w < W/2,
                # masked rather than branched around, since the shared swap is block-wide
                keep = wp.where(t + 1 == wp.static(halved) and w >= wp.static(W // 2), 0.0, 1.0)
                gw = base + ((w + t + 1) % wp.static(W)) * 32
                guest = wp.vec2(0.0, 0.0)
                xg = wp.tile_extract(xt, gw + l)
                for st in range(32):
                    if wp.static(not rotate):
                        xg = wp.tile_extract(xt, gw + ((l + st) & 31))
                    force = keep * pair_force(xg - x, C_over_l)
                    f += force
                    guest = lane_swap(guest - force, down, own)
                    if wp.static(rotate):
                        xg = lane_swap(xg, down, own)
                sums[2 * t] = guest[0]
                sums[2 * t + 1] = guest[1]
            if wp.static(len(plan) > 0):
                published = wp.tile(sums, preserve_type=True)
                for t in range(wp.static(len(plan))):
                    src = base + ((w - t - 1 + wp.static(W)) % wp.static(W)) * 32 + l  # the writer of my sums
                    f += wp.vec2(wp.tile_extract(published, src, 2 * t), wp.tile_extract(published, src, 2 * t + 1))
            if i < n:
                x = x + eps * f
        if i < n:
            f_out[sr, i] = f

    name = f"newton_tiles_w{W}{'_rotate' if rotate else ''}{'_shared' if emulate else ''}"
    return wp.kernel(tiles, name=name, enable_backward=False, cuda_max_registers=64, module="unique",
                     module_options={"fast_math": True})  # fmt: skip


def reference_forces(xs: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Float64 forces [S, M, 2] on the agents of scaled positions xs [S, M, 2] (n [S] agents each):
    the NumPy reference ``kernels.reference.interaction_forces`` in unscaled units, whose unit
    vectors and magnitudes the kernels' scaled-unit forces are."""
    mask = np.arange(xs.shape[1])[None, :] < np.asarray(n)[:, None]
    return interaction_forces(xs.astype(np.float64) / SCALE, mask, C, L)


def flock_positions(S: int, M: int, rng: np.random.Generator) -> np.ndarray:
    """Scaled positions [S, M, 2] of M agents uniform in a disk of a relaxed flock's density."""
    radius = 0.55 * np.sqrt(M)
    rr = radius * np.sqrt(rng.random((S, M)))
    phi = 2 * np.pi * rng.random((S, M))
    return (SCALE * np.stack([rr * np.cos(phi), rr * np.sin(phi)], -1)).astype(np.float32)


class Case:
    """One kernel at one system size: its launch and its arrays on the device."""

    def __init__(self, kind: str, M: int, S: int, device: str, rng: np.random.Generator, emulate: bool = False):
        self.kind, self.M, self.S = kind, M, S
        W = -(-M // 32)
        if kind == "direct":
            spb, B = cuda_launch_shape(M, 64)
            slot = M
            self.kernel = make_direct()
        else:
            spb = max(1, 256 // (32 * W))
            B, slot = spb * 32 * W, 32 * W
            self.kernel = make_tiles(W, rotate=kind == "tiles_rotate", emulate=emulate)
        self.spb, self.block_dim, self.slot = spb, B, slot
        x = np.full((S, slot, 2), FAR, np.float32)
        x[:, :M] = flock_positions(S, M, rng)
        self.x_host = x
        self.n_host = np.full(S, M, np.int32)
        self.x = wp.array(x, dtype=wp.vec2, device=device)
        self.n = wp.array(self.n_host, dtype=int, device=device)
        self.f = wp.zeros((S, slot), dtype=wp.vec2, device=device)
        self.device = device

    def launch(self, reps: int, eps: float) -> None:
        head = [self.x, self.n] + ([self.slot] if self.kind == "direct" else [])
        wp.launch_tiled(self.kernel, dim=[-(-self.S // self.spb)], block_dim=self.block_dim, device=self.device,
                        inputs=[*head, self.spb, self.S, reps, eps, C / L], outputs=[self.f])  # fmt: skip

    def error(self, check: int) -> float:
        """Max |f - reference| / max |reference| over the first ``check`` systems, one stage."""
        self.launch(1, 0.0)
        f = self.f.numpy()[:check, : self.M]
        ref = reference_forces(self.x_host[:check], self.n_host[:check])[:, : self.M]
        return float(np.abs(f - ref).max() / np.abs(ref).max())

    def time(self, seconds: float, repeats: int = 3) -> dict:
        """Best of ``repeats`` launches of about ``seconds`` each (reps doubled from 16 until a
        launch takes a quarter of it, then scaled), compile and first touch before the clock."""
        self.launch(2, 1e-7)
        reps = 16
        while True:
            wp.synchronize_device(self.device)
            t0 = time.perf_counter()
            self.launch(reps, 1e-7)
            wp.synchronize_device(self.device)
            elapsed = time.perf_counter() - t0
            if elapsed >= seconds / 4:
                break
            reps *= 2
        reps = max(2, int(reps * seconds / elapsed))
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            self.launch(reps, 1e-7)
            wp.synchronize_device(self.device)
            best = min(best, time.perf_counter() - t0)
        pairs = self.S * self.M * (self.M - 1) * reps
        return {"reps": reps, "seconds": best, "pairs_per_s": pairs / best}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--agents", type=int, nargs="+", default=[20, 200], help="agents per system")
    p.add_argument("--systems", type=int, default=16384)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--check", type=int, default=16, help="systems checked against the NumPy reference")
    a = p.parse_args(argv)
    wp.config.quiet = True
    if not wp.get_device(a.device).is_cuda:
        print(f"bench/newton_tiles.py: --device {a.device} is not a CUDA device (the tiles use warp shuffles)")
        return 2
    rng = np.random.default_rng(7)
    rows = []
    for M in a.agents:
        for kind in KINDS:
            case = Case(kind, M, a.systems, a.device, rng)
            err = case.error(a.check)
            r = case.time(a.seconds)
            row = {"kernel": kind, "agents_per_system": M, "systems": a.systems, "systems_per_block": case.spb,
                   "block_dim": case.block_dim, "max_error_relative": err, **r}  # fmt: skip
            rows.append(row)
            print(f"M={M:4d} {kind:6s} {case.spb}x{case.block_dim}: {r['pairs_per_s']:.3e} pairs/s "
                  f"(M(M-1) a system and stage), error {err:.1e}", flush=True)  # fmt: skip
        d = rows[-len(KINDS)]["pairs_per_s"]
        for row in rows[-len(KINDS) + 1 :]:
            print(f"M={M:4d} {row['kernel']} / direct = {row['pairs_per_s'] / d:.3f}", flush=True)
    write_results(a.out, "newton_tiles", rows, a.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
