"""Launch shapes of the block-sharing integrators (kernels/collide.py, kernels/delay.py).

A thread per agent; on CUDA several small systems share a block (the fewest idle lanes), on CPU
one system per block. ``MAX_BLOCK`` is the most threads a block may hold (and so the most agents
per system).
"""

from __future__ import annotations

import warp as wp

MAX_BLOCK = 512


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
