"""Delay-kernel throughput at the default CUDA launch shape against the shape before it (GPU).

    python bench/delay_shape.py --device cuda:0 --out bench/results/delay-shape-gpu.json

On 2026-12-23 ``kernels.launch.cuda_launch_shape`` moved to larger blocks where they idle fewer
lanes and keep the agents resident per SM at the kernel's register cap (N = 100 per swarm: two
systems in 416 threads, not one in 224; N = 50: five in 512 with fast math, four in 416
accurate, not two in 224). That was measured on the tau = 0 kernel (``bench/block_shape.py``);
this times ``kernels/delay.py`` (tau = 0.5, delay_scope "all") in both builds at both shapes, on
the same initial state (``bench.initial_state``), calibrated as ``sweepengine.bench --delay``
does and timed in interleaved rounds (medians). N where both rules agree (N = 10) are skipped.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
from pathlib import Path

from sweepengine.bench import initial_state, write_results
from sweepengine.bench_delay import DelayWarp, calibrate, default_systems, timed
from sweepengine.kernels import launch


def earlier_shape(M: int) -> tuple[int, int]:
    """The rule before 2026-12-23: the fewest idle lanes among warp multiples up to 256 threads
    (512 when a system needs more), ties to the smaller block."""
    limit = 256 if M <= 256 else launch.MAX_BLOCK
    best = max(((B // M) * M / B, -B) for B in range(32, limit + 1, 32) if B >= M)
    return (-best[1]) // M, -best[1]


@contextlib.contextmanager
def shape_rule(earlier: bool):
    """Launch shapes by the earlier rule (True) or the default (False), for runners built inside."""
    default = launch.cuda_launch_shape
    if earlier:
        launch.cuda_launch_shape = lambda M, registers=64: earlier_shape(M)
    try:
        yield
    finally:
        launch.cuda_launch_shape = default


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--agents", type=int, nargs="+", default=[100, 50], help="agents per swarm N")
    p.add_argument("--tau", type=float, default=0.5)
    p.add_argument("--seconds", type=float, default=1.0, help="calibrated seconds per timing")
    p.add_argument("--repeat", type=int, default=3, help="interleaved rounds (the median counts)")
    p.add_argument("--systems", type=int, help="batch size S (default: sweepengine.bench --delay's)")
    a = p.parse_args(argv)
    cuda = a.device.startswith("cuda")
    rows = []
    for N in a.agents:
        M = 2 * N
        S = a.systems or default_systems(M, cuda, quick=False)
        state = initial_state(N, S)
        for fast in (False, True):
            runners = {}
            for earlier in (False, True):
                with shape_rule(earlier):
                    r = DelayWarp(state, device=a.device, tau=a.tau, noise=0.0, scope="all", fast_math=fast)
                B = int(r.launch["block_dim"])
                shape = (B // M, B)  # both rules hold as many whole systems as fit
                if any(row_shape == shape for row_shape, _ in runners.values()):
                    continue  # both rules give this shape
                runners["earlier" if earlier else "default"] = (shape, r)
            timing = {name: (shape, r, *calibrate(r, a.seconds)) for name, (shape, r) in runners.items()}
            times: dict[str, list[float]] = {name: [] for name in timing}
            for _ in range(a.repeat):
                for name, (_, r, steps, fixed) in timing.items():
                    times[name].append(timed(r, steps) - fixed)
            for name, (shape, r, steps, _fixed) in timing.items():
                t = statistics.median(times[name])
                pairs = 4.0 * S * M * (M - 1) * steps / t
                rows.append({"agents_per_swarm": N, "systems": S, "fast_math": fast, "rule": name, "tau": a.tau,
                             "systems_per_block": shape[0], "block_dim": shape[1], "steps": steps,
                             "seconds": times[name], "pairs_per_s_steps": pairs,
                             "all_finite": r.all_finite()})  # fmt: skip
                print(f"N={N:4d} fast={int(fast)} {name:8s} {shape[0]}x{shape[1]}: {pairs:.3e} pairs/s", flush=True)
    write_results(a.out, "delay_shape", rows, a.device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
