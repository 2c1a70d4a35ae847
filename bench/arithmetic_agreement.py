"""How often a collision's outcome changes with the float32 arithmetic alone (docs/physics.md §1).

    python bench/arithmetic_agreement.py --out bench/results/arithmetic-agreement-cpu.json   # ~2 min, CPU

One batch of 64 collisions (N = 10 per swarm, 8 theta in [0, 0.6] x 8 lam in [0.3, 3] around the
N = 10 threshold, T = 200, paper parameters) integrated three times from the same flocks: the
accurate build, the fast build's two-exponential pair force, and its exponent-ratio form (1/l =
4/3: one exponential per pair). Each run classified as `analyze` classifies; the JSON holds the
outcome counts of each and the fraction of collisions on which each pair of arithmetics agrees
(on the outcome, and on capture: scattered or not).
Chaotic trajectories near the threshold amplify float32 round-off, so the question is whether the
ratio form moves outcomes more than fast math as such does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from early_exit import PAPER, engine_as  # noqa: E402

from sweepengine.analysis.classify import Outcome, classify  # noqa: E402
from sweepengine.bench import environment  # noqa: E402
from sweepengine.engine import simulate  # noqa: E402
from sweepengine.specs import CollisionBatch  # noqa: E402

BUILDS = {"accurate": (False, True), "fast_two_exponentials": (True, True), "fast_exponent_ratio": (True, False)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    N = 10
    theta, lam = np.meshgrid(np.linspace(0, 0.6, 8), np.geomspace(0.3, 3, 8), indexing="ij")
    kw = PAPER | dict(n_a=N, n_b=N, lam_a=lam.ravel(), lam_b=lam.ravel(), theta=theta.ravel(), T=200.0, dt=0.02)
    kw |= dict(seed=np.arange(theta.size) + 1, save_interval=1.0, device=a.device)
    outcomes = {}
    for name, (fast, two) in BUILDS.items():
        with engine_as(two_exponentials=two):
            r = simulate(CollisionBatch(**kw, fast_math=fast))
        outcomes[name] = np.asarray(classify(r.features, r.times, flock_radius=r.flock_radius,
                                             relax_residual=r.relax_residual))  # fmt: skip
    names = list(BUILDS)
    record = {
        "benchmark": "arithmetic_agreement",
        "collisions": int(theta.size),
        "N": N,
        "T": 200.0,
        "outcomes": {n: {o.name.lower(): int((outcomes[n] == o).sum()) for o in Outcome} for n in names},
        "agree_fraction": {
            f"{x} vs {y}": float(np.mean(outcomes[x] == outcomes[y]))
            for i, x in enumerate(names)
            for y in names[i + 1 :]
        },
        # captured (anything but scatter) or not: the question lam_min asks first
        "capture_agree_fraction": {
            f"{x} vs {y}": float(np.mean((outcomes[x] == Outcome.SCATTER) == (outcomes[y] == Outcome.SCATTER)))
            for i, x in enumerate(names)
            for y in names[i + 1 :]
        },
        "environment": environment(a.device),
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({k: v for k, v in record.items() if k != "environment"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
