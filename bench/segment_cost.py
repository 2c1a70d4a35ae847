"""What segmenting the time loop costs (progress and Ctrl-C inside a batch): one launch against segmented launches.

``python3 bench/segment_cost.py --device cuda:0`` times ``engine.integrate`` on the same initial
states three ways: one launch for the whole time loop; segments of about 1 s (what the runner uses
in process, for progress and Ctrl-C); and the worst case, one launch per save interval. Each is
timed after a warm-up (compiles excluded), best of ``--repeat``; the features of the segmented
runs are compared with the single launch's bit for bit. Prints one JSON line per case.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sweepengine.engine import integrate, per_agent, prepare_initial_state
from sweepengine.specs import CollisionBatch


def batch(S: int, n: int, T: float, device: str) -> CollisionBatch:
    rng = np.random.default_rng(0)
    return CollisionBatch(
        n_a=n, n_b=n, alpha_a=1.0, alpha_b=1.0, lam_a=rng.uniform(0.3, 3.0, S), lam_b=rng.uniform(0.3, 3.0, S),
        beta=5.0, C=10 / 9, l=0.75, theta=0.1, D=25.0, seed=np.arange(S), T=T, dt=0.02, save_interval=1.0,
        device=device,
    )  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--systems", type=int, nargs="+", default=[8192])
    p.add_argument("--agents", type=int, nargs="+", default=[10])
    p.add_argument("--T", type=float, default=300.0)
    p.add_argument("--repeat", type=int, default=2)
    args = p.parse_args()
    for S in args.systems:
        for n in args.agents:
            b = batch(S, n, args.T, args.device)
            x0, v0, _, _ = prepare_initial_state(b)
            M = x0.shape[1]
            kw = dict(
                alpha=per_agent(b.alpha_a, b.alpha_b, b.n_a, M), lam=per_agent(b.lam_a, b.lam_b, b.n_a, M),
                n_a=b.n_a, n_b=b.n_b, beta=b.beta, C=b.C, l=b.l, dt=b.dt, n_steps=b.n_steps,
                save_every=b.save_every, speed_limit=10.0, device=args.device,
            )  # fmt: skip
            cases = {"one launch": {}, "segments of ~1 s": {"segment_seconds": 1.0}, "a launch per save": {}}
            cases["a launch per save"] = {"segment_seconds": 0.0}
            warm = kw | {"n_steps": 2 * b.save_every}  # compiles the kernel (the same for every case)
            per_system = ("alpha", "lam", "n_a", "n_b", "beta", "C", "l")
            integrate(x0[:64], v0[:64], **(warm | {k: kw[k][:64] for k in per_system}))
            ref = None
            for name, seg in cases.items():
                calls = []
                extra = {"on_segment": lambda d, t, calls=calls: calls.append(d), **seg} if seg else {}
                best = np.inf
                for _ in range(args.repeat):
                    calls.clear()
                    t0 = time.perf_counter()
                    out = integrate(x0, v0, **kw, **extra)
                    best = min(best, time.perf_counter() - t0)
                same = True if ref is None else bool(np.array_equal(out.features, ref, equal_nan=True))
                ref = out.features if ref is None else ref
                line = {"S": S, "agents_per_swarm": n, "saves": b.n_steps // b.save_every, "case": name}
                line |= {"launches": max(1, len(calls)), "seconds": round(best, 4), "bit_identical": same}
                print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
