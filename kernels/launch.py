"""Launch shapes of the block-sharing integrators (kernels/collide.py, kernels/delay.py).

A thread per agent; on CUDA several small systems share a block (the fewest idle lanes), on CPU
one system per block. ``MAX_BLOCK`` is the most threads a block may hold (and so the most agents
per system). kernels/collide.py can also give each agent several lanes, each summing a part of its
pairs; ``lanes_per_agent`` chooses how many for a batch too small to fill a CUDA device.
"""

from __future__ import annotations

import warp as wp

from sweepengine.kernels.options import LANES

MAX_BLOCK = 512
#: per-SM limits of sm_80 / sm_90 (the CUDA occupancy calculator's): resident threads, 32-bit
#: registers (allocated per warp in units of 256) and resident blocks
SM_THREADS, SM_REGISTERS, SM_BLOCKS, REGISTER_UNIT = 2048, 65536, 32, 256


def launch_shape(
    M: int,
    device: str,
    systems_per_block: int | None = None,
    block_dim: int | None = None,
    *,
    registers: int,
) -> tuple[int, int]:
    """(systems per block, threads per block) for systems of M padded agents; ``registers``: the
    kernel's per-thread cap (``collide.register_cap``), which the CUDA default depends on.

    CPU: one system per block of M fibers (more systems per block buys nothing on one core).
    CUDA: ``cuda_launch_shape(M, registers)``, the fewest idle lanes that keep as many agents
    resident per SM at the kernel's ``registers`` per thread as the smaller blocks do. Either value
    can be forced.
    """
    if M > MAX_BLOCK:
        raise ValueError(f"M={M} agents per system exceeds the kernel's block limit {MAX_BLOCK}")
    cuda = wp.get_device(device).is_cuda
    if systems_per_block is None and block_dim is None:
        return cuda_launch_shape(M, registers) if cuda else (1, max(2, M))
    if systems_per_block is None:
        systems_per_block = block_dim // M
    if block_dim is None:
        block_dim = systems_per_block * M
        if cuda:
            block_dim = -(-block_dim // 32) * 32
        block_dim = max(2, block_dim)
    if systems_per_block < 1 or systems_per_block * M > block_dim or block_dim > MAX_BLOCK:
        raise ValueError(
            f"systems_per_block={systems_per_block} x M={M} does not fit block_dim={block_dim} (max {MAX_BLOCK})"
        )
    return int(systems_per_block), int(block_dim)


def blocks_per_sm(block_dim: int, registers: int) -> int:
    """Blocks of ``block_dim`` threads resident on one SM at ``registers`` per thread: the least
    of the thread, register (allocated per warp in units of 256) and block limits. Shared memory
    (a few kB of tiles per block) is not the limit at these sizes."""
    threads = -(-block_dim // 32) * 32
    per_warp = -(-32 * registers // REGISTER_UNIT) * REGISTER_UNIT
    return min(SM_THREADS // threads, SM_REGISTERS // (per_warp * threads // 32), SM_BLOCKS)


def cuda_launch_shape(M: int, registers: int = 64) -> tuple[int, int]:
    """Default CUDA (systems per block, block_dim) for M agents per system at ``registers`` per
    thread (the kernel's cap, ``collide.CUDA_MAX_REGISTERS``: 64 fast, 72 accurate).

    The block holding whole systems with the fewest idle lanes (an idle lane of a warp still
    issues every instruction of the pair loop) among warp multiples up to 256 threads (512 when a
    system needs more), ties going to the smaller block; then a larger block, up to MAX_BLOCK,
    only where it idles fewer lanes and keeps at least as many agents resident per SM
    (``blocks_per_sm``), since fewer resident warps cost more than idle lanes save (a 416-thread
    block at 80 registers, one per SM, ran at 0.66x; bench/results/block-shape-h100-registers.json).
    E.g. at 64 registers M = 20 -> 8 systems in 160 threads, M = 40 -> 4 in 160, M = 200 -> 2 in
    416 (800 agents per SM as with 1 in 224, but 4 % idle lanes instead of 11 %: 1.03x the pairs/s
    on an H100), M = 400 -> 1 in 416.
    """
    blocks = [B for B in range(32, MAX_BLOCK + 1, 32) if B >= M]

    def lanes(B: int) -> float:
        return (B // M) * M / B

    def resident(B: int) -> int:
        return blocks_per_sm(B, registers) * (B // M) * M

    first = max((B for B in blocks if B <= (256 if M <= 256 else MAX_BLOCK)), key=lambda B: (lanes(B), -B))
    B = max((B for B in blocks if resident(B) >= resident(first)), key=lambda B: (lanes(B), -B))
    return B // M, B


def resident_systems(M: int, sm_count: int, registers: int) -> int:
    """Systems of M agents that run at once on a CUDA device of ``sm_count`` SMs.

    Default launch shape (``cuda_launch_shape``) at ``registers`` per thread (the build's cap,
    ``collide.CUDA_MAX_REGISTERS``), ``blocks_per_sm`` of them per SM. E.g. M = 200 at 64
    registers: 2 systems in 416 threads, 2 blocks per SM (registers), 528 systems on 132 SMs
    (not the 2048 x 132 / 200 = 1351 that counting threads alone gives).
    """
    spb, B = cuda_launch_shape(M, registers)
    return int(sm_count) * int(blocks_per_sm(B, registers)) * int(spb)


def lanes_per_agent(S: int, M: int, device: str, registers: int) -> int:
    """Lanes per agent for a batch of S systems of M padded agents on ``device``: 1 on a CPU,
    ``cuda_lanes`` on CUDA."""
    dev = wp.get_device(device)
    return cuda_lanes(S, M, dev.sm_count, registers) if dev.is_cuda else 1


def cuda_lanes(S: int, M: int, sm_count: int, registers: int) -> int:
    """Lanes per agent on a CUDA device of ``sm_count`` SMs, for S systems of M padded agents.

    With L lanes an agent's pair sum is split in L parts, so a system steps faster while L times
    fewer systems are resident (``resident_systems`` of L M lanes). A batch that fills the device
    once or more gains nothing; one that fills it less steps each system faster (measured on an
    H200, N = 100 + 100, 264 systems: 1.31x the one-lane steps a second at two lanes; bench/README.md
    "Lanes per agent"). The largest L in ``LANES`` with L M <= MAX_BLOCK whose resident systems hold
    the batch in one wave. Not two: a λ_min search round of 512 such collisions at two lanes (two
    waves of 264) took as long as at one (1.37 s against 1.34 s), as more than half of a round's
    collisions are captured and run to T, so the early exits' slots cannot shorten it.
    """
    best = 1
    for L in LANES:
        if L * M <= MAX_BLOCK and S <= resident_systems(L * M, sm_count, registers):
            best = L
    return best


def run_launch(launch: dict) -> None:
    """Launch ``integrate``'s keyword arguments (``arrays=True``'s ``"launch"``) again: tiled, or a
    plain launch of one thread per system for pair_loop "serial"."""
    kw = dict(launch)
    (wp.launch_tiled if kw.pop("tiled", True) else wp.launch)(**kw)
