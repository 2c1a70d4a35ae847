"""Does early exit for settled mills pay? (docs/search.md, "Mills never exit") How settled captured swarms are.

A continuation that is accurate to a tolerance needs a *settled* mill: the common centre of mass
at rest, every agent on a circle about it at its free speed v0 = sqrt(alpha/beta), all in one
sense of rotation. This integrates captured collisions of two N-agent swarms (paper parameters,
theta = 0.05, T = 400, dt = 0.02, as campaigns/fig4_timing.toml) and reports, at snapshot times,
the quantities such an exit would have to bound:

* P: polarization |sum v| / sum |v| (a settled mill: ~0; the exit would need <= tol);
* radial: the largest and 90th-percentile |v . rho| / (|rho| v0) about the common centre;
* speed: the largest | |v| - v0 | / v0;
* against: the fraction of agents whose rho x v has the opposite sign of the total.

    python bench/mill_settling.py --out bench/results/mill-settling-cpu.json   # CPU, ~1-2 min

With the early-exit tolerance of 1e-2 (kernels/exit.py) every one of these would have to be below
0.01 (against: 0) at two save points in a row.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sweepengine.analysis.classify import Outcome, classify
from sweepengine.engine import simulate
from sweepengine.features import INDEX
from sweepengine.specs import CollisionBatch


def settling(x: np.ndarray, v: np.ndarray, v0: float) -> dict:
    """The settled-mill quantities of one state x, v [M, 2] (see the module doc)."""
    x, v = x.astype(np.float64), v.astype(np.float64)
    rho = x - x.mean(0)
    r = np.linalg.norm(rho, axis=1)
    speed = np.linalg.norm(v, axis=1)
    radial = np.abs((v * rho).sum(1)) / (r * v0)
    lz = rho[:, 0] * v[:, 1] - rho[:, 1] * v[:, 0]
    return {
        "P": float(np.linalg.norm(v.sum(0)) / speed.sum()),
        "radial_max": float(radial.max()),
        "radial_p90": float(np.quantile(radial, 0.9)),
        "speed_dev_max": float(np.abs(speed / v0 - 1).max()),
        "against": float(np.mean(np.sign(lz) != np.sign(lz.sum()))),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--agents", type=int, nargs="+", default=[100], help="agents per swarm")
    p.add_argument("--lam", type=float, nargs="+", default=[0.15, 0.3], help="at N = 100; scaled by 100 / N")
    p.add_argument("--T", type=float, default=400.0)
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    alpha, beta = 1.0, 5.0
    v0 = float(np.sqrt(alpha / beta))
    rows = []
    for N in args.agents:
        lam = np.asarray(args.lam) * 100.0 / N  # lam_min ~ 1/N (docs/physics.md §4): the same depth past it
        batch = CollisionBatch(
            n_a=N, n_b=N, alpha_a=alpha, alpha_b=alpha, lam_a=lam, lam_b=lam, beta=beta, C=10 / 9, l=0.75,
            theta=0.05, D=25.0, seed=np.arange(lam.size) + 1, T=args.T, dt=0.02, save_interval=1.0,
            snapshot_systems=tuple(range(lam.size)), snapshot_interval=50.0, device=args.device,
            early_exit=True, pair_loop="serial",
        )  # fmt: skip
        t0 = time.perf_counter()
        r = simulate(batch)
        seconds = time.perf_counter() - t0
        outcome = classify(r.features, r.times)
        P = r.features[..., INDEX["polarization"]]
        late = r.times >= 0.75 * args.T
        for s in range(lam.size):
            row = {
                "N": N, "lam": float(lam[s]), "outcome": Outcome(int(outcome[s])).name,
                "exit_kind": int(r.exit_kind[s]), "P_late_mean": float(P[s, late].mean()),
                "snapshots": [{"t": float(t), **settling(r.snapshot_x[s, k], r.snapshot_v[s, k], v0)}
                              for k, t in enumerate(r.snapshot_times) if t > 0],
            }  # fmt: skip
            rows.append(row)
            worst = min(row["snapshots"], key=lambda q: max(q["P"], q["radial_max"], q["speed_dev_max"]))
            print(
                f"N={N} lam={lam[s]}: {row['outcome']}, exit_kind {row['exit_kind']}, "
                f"P(late) {row['P_late_mean']:.3f}; "
                f"most settled snapshot t={worst['t']:.0f}: P {worst['P']:.3f} radial {worst['radial_max']:.2f} "
                f"speed {worst['speed_dev_max']:.2f} against {worst['against']:.2f}",
                flush=True,
            )
        print(f"N={N}: {lam.size} collisions in {seconds:.1f} s", flush=True)
    if args.out:
        args.out.write_text(json.dumps({"benchmark": "mill_settling", "device": args.device, "tolerance": 1e-2,
                                        "rows": rows}, indent=1) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
