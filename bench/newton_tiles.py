"""Newton's third law on the GPU as a pair-tiled decomposition: warp tiles against the engine's loop.

    python bench/newton_tiles.py --device cuda:0 --out bench/results/newton-tiles-gpu.json

The experiment of the early-exit issue's item 4 that the removed pair_loop "newton" did not make:
that loop evaluated each unordered pair once but sent the reaction through two global-memory
``atomicAdd`` per pair (0.24-0.29x the default in fast math, bench/README.md). The warp tiles of
kernels/tiles.py (the integrator's pair_loop "tiles") keep the reaction in registers, moved
between lanes by warp shuffles, with no atomic and a fixed summation order: each system in W whole
warps, each warp evaluating its diagonal tile and the off-diagonal tiles with the next warps, so
that each unordered pair is evaluated once (the schedule: kernels/tiles.py's banner).

Per unordered pair: the pair force (two special-function ops: rsqrt, exp2), four fused
multiply-adds and four shuffles, instead of twice the pair force. Both kernels here run the
same harness: ``reps`` stages of (gather the scaled positions into a tile, sum every agent's pair
forces, x += eps f), fast math at the engine's 64-register cap, the exponent-ratio pair force at
l = 0.75 (u = 2^{-|d|}, e^{-r} = u^3, e^{-r/l} = u^4; kernels/forces.py). "tiles" is the engine's
tile function itself, "direct" a copy of the engine's default loop (each agent sums all of its
pairs, eight per iteration, two positions per shared load, as kernels/collide.py), at the
engine's default block packing. "slots" (at most 32 agents) is the engine's pair_loop "tiles" for
systems of one warp since 2026-12-24 (kernels/tiles.py ``make_slot_forces``): each pair once
without warp shuffles, the systems packed as densely as "direct" packs them, the reactions through
one shared tile a stage; "tiles" at 20 agents is the one-warp warp tile it replaced. Pairs are
counted M (M - 1) per system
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
from sweepengine.kernels.tiles import FAR, TILE_ALL, TILE_SKIP, make_newton_forces, make_pair_force, make_slot_forces

wp.config.enable_cpu_blocks = True  # cooperative CPU blocks for the emulated tiles (kernels/collide.py)

C, L = 10.0 / 9.0, 0.75  # the Fig.-4 cell; 1/l = 4/3: p = 4, q = 3
SCALE = LOG2E / 3.0  # positions are gathered scaled by log2(e)/q, as the engine's ratio form does
KINDS = ("direct", "tiles", "slots")  # the engine's "all"; its "tiles" in warp tiles, and packed (<= 32 agents)
SLOTS_MAX = 32  # "slots" keeps (M - 1) // 2 reactions in registers: small systems only


def kinds_for(M: int) -> tuple[str, ...]:
    """The kernels timed at M agents per system ("slots" only up to SLOTS_MAX)."""
    return tuple(k for k in KINDS if k != "slots" or M <= SLOTS_MAX)


#: the engine's exponent-ratio Morse force at p/q = 4/3 on scaled d (kernels/collide.py)
pair_force = make_morse_force_ratio(4, 3)


@wp.func
def packed_lane(b: int, lane: int, slot: int, systems_per_block: int, n_systems: int,
                n_agents: wp.array(dtype=int), xs: wp.array2d(dtype=wp.vec2)):  # fmt: skip
    """(system in the block g, agent i, system row sr, its agents n, the agent's position x) of
    ``lane`` of block b, systems of ``slot`` agents packed per block (n = 0 past the last)."""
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
    return g, i, sr, n, x


def make_packed(slots_of: int | None = None):
    """The harness for systems of slot M packed per block at the engine's default packing, a
    thread per agent: "direct" (None), the engine's default pair loop, each agent summing all of
    its pairs; or "slots" (M = ``slots_of`` <= 32), the engine's packed pair sum for one-warp systems
    (kernels/tiles.py ``make_slot_forces``: pair_loop "tiles"; each pair once without warp shuffles,
    the reactions through one shared tile a stage)."""
    direct = slots_of is None
    slot_forces = make_slot_forces(2 if direct else slots_of, make_pair_force(True, pair_force))

    def packed(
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
        g, i, sr, n, x = packed_lane(b, lane, slot, systems_per_block, n_systems, n_agents, xs)
        j0 = g * slot
        f = wp.vec2(0.0, 0.0)
        for _rep in range(reps):
            if wp.static(direct):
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
            else:
                mode = wp.where(n > 0, TILE_ALL, TILE_SKIP)
                f = slot_forces(x, i, j0, n, n, mode, wp.vec3(C_over_l, 0.0, 0.0))
            if i < n:
                x = x + eps * f
        if i < n:
            f_out[sr, i] = f

    name = "newton_tiles_direct" if direct else f"newton_tiles_slots{slots_of}"
    return wp.kernel(packed, name=name, enable_backward=False, cuda_max_registers=64, module="unique",
                     module_options={"fast_math": True})  # fmt: skip


def make_tiles(W: int, emulate: bool = False):
    """The engine's tile pair sum (kernels/tiles.py ``make_newton_forces``, every pair of the
    system: TILE_ALL) for systems of W warps in the harness; ``emulate``: its CPU build."""
    newton_forces = make_newton_forces(W, make_pair_force(True, pair_force), emulate)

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
        g = lane / wp.static(32 * W)
        i = lane - g * wp.static(32 * W)
        s = b * systems_per_block + g
        valid = s < n_systems
        sr = wp.where(valid, s, 0)
        n = int(0)
        if valid:
            n = n_agents[sr]
        x = wp.vec2(FAR, FAR)
        if i < n:
            x = xs[sr, i]
        pp = wp.vec3(C_over_l, 0.0, 0.0)
        mode = wp.where(n > 0, TILE_ALL, TILE_SKIP)
        f = wp.vec2(0.0, 0.0)
        for _rep in range(reps):
            f = newton_forces(x, i & 31, i / 32, g * wp.static(32 * W), n, n, mode, pp)
            if i < n:
                x = x + eps * f
        if i < n:
            f_out[sr, i] = f

    name = f"newton_tiles_w{W}{'_shared' if emulate else ''}"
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
        if kind in ("direct", "slots"):
            spb, B = cuda_launch_shape(M, 64)
            slot = M
            self.kernel = make_packed(None if kind == "direct" else M)
        else:
            spb = max(1, 256 // (32 * W))
            B, slot = spb * 32 * W, 32 * W
            self.kernel = make_tiles(W, emulate=emulate)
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
        head = [self.x, self.n] + ([self.slot] if self.kind in ("direct", "slots") else [])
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
        kinds = kinds_for(M)
        for kind in kinds:
            case = Case(kind, M, a.systems, a.device, rng)
            err = case.error(a.check)
            r = case.time(a.seconds)
            row = {"kernel": kind, "agents_per_system": M, "systems": a.systems, "systems_per_block": case.spb,
                   "block_dim": case.block_dim, "max_error_relative": err, **r}  # fmt: skip
            rows.append(row)
            print(f"M={M:4d} {kind:6s} {case.spb}x{case.block_dim}: {r['pairs_per_s']:.3e} pairs/s "
                  f"(M(M-1) a system and stage), error {err:.1e}", flush=True)  # fmt: skip
        d = rows[-len(kinds)]["pairs_per_s"]
        for row in rows[-len(kinds) + 1 :]:
            print(f"M={M:4d} {row['kernel']} / direct = {row['pairs_per_s'] / d:.3f}", flush=True)
    write_results(a.out, "newton_tiles", rows, a.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
