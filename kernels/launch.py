"""Launch shapes of the block-sharing integrators (kernels/collide.py, kernels/delay.py).

A thread per agent; on CUDA several small systems share a block (the fewest idle lanes), on CPU
one system per block. ``MAX_BLOCK`` is the most threads a block may hold (and so the most agents
per system).
"""

from __future__ import annotations

import warp as wp

MAX_BLOCK = 512
#: per-SM limits of sm_80 / sm_90 (the CUDA occupancy calculator's): resident threads, 32-bit
#: registers (allocated per warp in units of 256) and resident blocks
SM_THREADS, SM_REGISTERS, SM_BLOCKS, REGISTER_UNIT = 2048, 65536, 32, 256


def launch_shape(
    M: int, device: str, systems_per_block: int | None = None, block_dim: int | None = None
) -> tuple[int, int]:
    """(systems per block, threads per block) for systems of M padded agents.

    CPU: one system per block of M fibers (more systems per block buys nothing on one core).
    CUDA: the block holding the most whole systems per thread, i.e. the fewest idle lanes
    (systems_per_block * M / block_dim largest), among warp multiples up to 256 (512 when a
    system needs more), ties going to the smaller block; e.g. M = 20 -> 8 systems in 160 threads,
    M = 40 -> 4 in 160, M = 200 -> 1 in 224, M = 400 -> 1 in 416. Either value can be forced.
    """
    if M > MAX_BLOCK:
        raise ValueError(f"M={M} agents per system exceeds the kernel's block limit {MAX_BLOCK}")
    cuda = wp.get_device(device).is_cuda
    if systems_per_block is None and block_dim is None:
        return cuda_launch_shape(M) if cuda else (1, max(2, M))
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


def cuda_launch_shape(M: int) -> tuple[int, int]:
    """Default CUDA (systems per block, block_dim) for M agents per system (see launch_shape)."""
    limit = 256 if M <= 256 else MAX_BLOCK
    best = max(((B // M) * M / B, -B) for B in range(32, limit + 1, 32) if B >= M)
    B = -best[1]
    return B // M, B


def resident_systems(M: int, sm_count: int, registers: int) -> int:
    """Systems of M agents that run at once on a CUDA device of ``sm_count`` SMs.

    Default launch shape (``cuda_launch_shape``) and ``registers`` per thread (the build's cap,
    ``collide.CUDA_MAX_REGISTERS``). Blocks per SM are limited by threads, registers and the block
    count; shared memory (a few kB of tiles per block) is not the limit at these sizes. E.g.
    M = 200 at 64 registers: blocks of 224 threads, 4 per SM, 528 systems on 132 SMs (not the
    2048 x 132 / 200 = 1351 that counting threads alone gives).
    """
    spb, B = cuda_launch_shape(M)
    threads = -(-B // 32) * 32
    per_warp = -(-32 * registers // REGISTER_UNIT) * REGISTER_UNIT
    blocks = min(SM_THREADS // threads, SM_REGISTERS // (per_warp * threads // 32), SM_BLOCKS)
    return int(sm_count) * int(blocks) * int(spb)
