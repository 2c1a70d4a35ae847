"""Flock relaxation (FIRE) residuals and cost against a collision, per N (docs/physics.md §2).

For each N: relax ``--seeds`` swarms (one launch), report the kernel's max|F|, the same residual
recomputed in float64 by the NumPy reference, the FIRE iterations, and the seconds; then time a
short collision of two such swarms (``--steps`` RK4 steps) and scale it to a paper run of
T / dt steps (T = 300, dt = 0.02: 15000 steps), so the ratio is relaxation of both swarms / collision.
N above 256 per swarm exceeds the integrator's 512-agent block: only the relaxation is timed there.
``--fast-math`` adds, per N, a row of the fast-math builds (relaxation and collision, as a batch with
fast_math = true runs them); every row says which build (``fast_math``). The float64 re-check is
what keeps the fast build honest: its own residual comes from its approximate forces.

    python bench/relax_cost.py --device cpu --agents 100 200 400 [--fast-math]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sweepengine.engine import device_name, relax_flocks, simulate
from sweepengine.kernels.collide import MAX_BLOCK
from sweepengine.kernels.reference import interaction_forces
from sweepengine.specs import CollisionBatch

C, L = 10 / 9, 0.75


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--agents", type=int, nargs="+", default=[100, 200, 400])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--steps", type=int, default=100, help="RK4 steps of the timed collision")
    p.add_argument("--paper-steps", type=int, default=15000, help="steps of a paper run (T = 300, dt = 0.02)")
    p.add_argument("--fast-math", action="store_true", help="also the fast-math builds (one row each)")
    args = p.parse_args()
    builds = [False, True] if args.fast_math else [False]
    for n, fm in ((n, fm) for n in args.agents for fm in builds):
        K = args.seeds
        # compile, and let Warp's CPU backend set up blocks of this size, outside the clock
        relax_flocks(np.array([n]), np.array([C]), np.array([L]), np.array([0]), iterations=10, device=args.device,
                     fast_math=fm)  # fmt: skip
        t0 = time.perf_counter()
        x, res, used = relax_flocks(np.full(K, n), np.full(K, C), np.full(K, L), np.arange(K) + 7 * n,
                                    iterations=3000, device=args.device, fast_math=fm)  # fmt: skip
        t_relax = (time.perf_counter() - t0) / K  # one swarm
        f = interaction_forces(x.astype(np.float64), np.ones((K, n), bool), C, L, 1.0, 1.0)
        ref = np.sqrt((f * f).sum(-1)).max(-1)
        row = dict(N=n, fast_math=fm, residual_kernel_max=float(res.max()), residual_float64_max=float(ref.max()),
                   iterations=[int(i) for i in used], relax_seconds_per_swarm=t_relax)  # fmt: skip
        if 2 * n <= MAX_BLOCK:
            dt = 0.02
            batch = CollisionBatch(
                n_a=n, n_b=n, alpha_a=1.0, alpha_b=1.0, lam_a=0.1, lam_b=0.1, beta=5.0, C=C, l=L, theta=0.1,
                D=30.0, seed=1, T=args.steps * dt, dt=dt, save_interval=args.steps * dt, device=args.device,
                relax_iterations=0, fast_math=fm,
            )  # fmt: skip
            simulate(batch)
            t0 = time.perf_counter()
            simulate(batch)
            t_coll = (time.perf_counter() - t0) * args.paper_steps / args.steps
            row |= dict(collision_seconds_paper_run=t_coll, relax_over_collision=2 * t_relax / t_coll)
        print(json.dumps(row), flush=True)
    print(json.dumps({"device": device_name(args.device)}))


if __name__ == "__main__":
    main()
