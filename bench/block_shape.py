"""Pair throughput of the fast build at other CUDA block packings than the default (GPU).

    python bench/block_shape.py --device cuda:0 --out bench/results/block-shape-gpu.json

The default launch (``kernels.launch.cuda_launch_shape``) packs whole systems into blocks of at
most 256 threads: at N = 100 per swarm (M = 200 agents) one system in 224 threads, so the
seventh warp holds 8 agents and 24 idle lanes, which still issue every instruction of the pair
loop (11 % of the issue slots). Two systems in 416 threads waste 4 %, at the same 4 systems
resident per SM under the 64-register cap. This times the fast build's exponent-ratio kernel
(l = 0.75) at such packings, S = 16384 systems, as ``sweepengine.bench`` times it, and, with
``--registers``, at other per-thread register caps than the build's 64 (``collide.integrate_kernel``
max_registers; a higher cap gives ptxas room to overlap two pairs' dependency chains, at fewer
resident warps). ``--lanes 2 4`` also times the default shape with that many lanes per agent
(``kernels.launch.lanes_per_agent``; with ``--systems`` below one wave, the latency it buys).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sweepengine.bench import initial_state, measure, write_results

#: agents per swarm -> (systems per block, threads per block) to time besides the default
SHAPES = {50: [(2, 224), (3, 320), (4, 416), (5, 512)], 100: [(1, 224), (2, 416)], 10: [(8, 160), (12, 256)]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--systems", type=int, default=16384)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--registers", type=int, nargs="+", default=[None], help="register caps (default: the build's)")
    p.add_argument("--agents", type=int, nargs="+", default=list(SHAPES), help="agents per swarm (keys of SHAPES)")
    p.add_argument("--lanes", type=int, nargs="+", default=[], help="also: the default shape at these lanes per agent")
    a = p.parse_args(argv)
    rows = []
    for N in a.agents:
        state = initial_state(N, a.systems)
        shapes = [(spb, B, 1) for spb, B in SHAPES[N]] + [(None, None, L) for L in a.lanes]
        for spb, B, L in shapes:
            for cap in a.registers:
                r = measure("warp_fused_fastmath_ratio", N, a.systems, state, a.device, a.seconds,
                            systems_per_block=spb, block_dim=B, max_registers=cap, lanes=L)  # fmt: skip
                rows.append(r)
                print(f"N={N:4d} {r['systems_per_block']}x{r['block_dim']} x {r['lanes_per_agent']} lanes/agent "
                      f"regs {r['max_registers']}: {r['pairs_per_s']:.3e} pairs/s (lanes in use "
                      f"{r['lane_use']:.2f})", flush=True)  # fmt: skip
    write_results(a.out, "block_shape", rows, a.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
