"""Do relaxed flocks stay flocks? Isolated swarms (D huge) over a long run, N = 10 ... 200.

docs/physics.md §2: relaxing positions with velocities pinned to consensus should give flocks that stay
flocks (seen: N = 100 at lam = 0.05-0.13, P = 1.000 after T = 200). This runs that check through
the engine and prints, per (N, lam), the relaxation residual, the relaxed radius and the smallest
per-swarm polarization over the run.

    python bench/flock_stability.py --device cuda:0 [--T 200]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from sweepengine.engine import device_name, simulate
from sweepengine.specs import CollisionBatch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--T", type=float, default=200.0)
    p.add_argument("--agents", type=int, nargs="+", default=[10, 40, 100, 200])
    p.add_argument("--lam", type=float, nargs="+", default=[0.05, 0.09, 0.13])
    p.add_argument("--seeds", type=int, default=4)
    args = p.parse_args()
    rows = []
    for n in args.agents:
        lam = np.repeat(args.lam, args.seeds)
        seed = np.tile(np.arange(args.seeds), len(args.lam)) + 1000 * n
        batch = CollisionBatch(
            n_a=n, n_b=n, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75,
            theta=np.pi / 2, D=400.0, seed=seed, T=args.T, dt=0.02, save_interval=args.T / 20,
            snapshot_systems=(0,), snapshot_interval=args.T, device=args.device,
        )  # fmt: skip
        r = simulate(batch)
        radius = np.linalg.norm(r.snapshot_x[0, 0, :n] - r.snapshot_x[0, 0, :n].mean(0), axis=-1).max()
        for k, lam_k in enumerate(args.lam):
            sel = slice(k * args.seeds, (k + 1) * args.seeds)
            pmin = min(r.feature("polarization_a")[sel].min(), r.feature("polarization_b")[sel].min())
            rows.append(
                dict(N=n, lam=lam_k, residual_max=float(r.relax_residual[sel].max()), radius_seed0=float(radius),
                     min_swarm_polarization=float(pmin), diverged=int(r.diverged[sel].sum()))
            )  # fmt: skip
            print(json.dumps(rows[-1]))
    print(json.dumps({"device": device_name(args.device), "T": args.T}))


if __name__ == "__main__":
    main()
