"""Throughput of the delayed/noisy kernel (kernels/delay.py) against today's kernel (issue 15, item 5).

    python3 -P bench/delay_bench.py --device cuda:0 [--agents 20 200] [--tau 0.5 2.0] [--out FILE.json]
    python3 bench/delay_bench.py --quick            # CPU smoke run (seconds)

For M agents per system (two swarms of M/2) it times one launch of ``--steps`` RK4 steps for S
systems with: ``integrate_collisions`` (tau = 0, D = 0: what the engine dispatches such systems
to), and ``integrate_delayed`` with each tau (delay_scope "all" and "inter"), with noise only, and
with tau plus noise. Each configuration is compiled and warmed up first, then timed ``--repeat``
times (median). Reports directed pair interactions per second (4 M (M - 1) per system-step), the
ratio to tau = 0 (the issue asks >= 0.5 on the GPU at 20 and 200 agents) and the history bytes per
system. The JSON goes to ``--out`` (default bench/results/delay-<device>.json).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def state(M: int, S: int, seed: int = 0) -> tuple:
    """Two swarms of M/2 agents colliding head-on, paper parameters, float32 [S, M, 2]."""
    rng = np.random.default_rng(seed)
    N = M // 2
    radius = 0.3 * np.sqrt(N) + 0.5
    r = radius * np.sqrt(rng.random((S, M)))
    phi = 2 * np.pi * rng.random((S, M))
    x = np.stack([r * np.cos(phi), r * np.sin(phi)], -1).astype(np.float32)
    x[:, :N, 0] -= radius
    x[:, N:, 0] += radius
    v = np.zeros_like(x)
    v[:, :N, 0], v[:, N:, 0] = 0.447, -0.447
    alpha, lam = np.ones((S, M), np.float32), np.full((S, M), 2.0, np.float32)
    per = lambda value: np.full(S, value)  # noqa: E731
    return x, v, alpha, lam, per(N), per(M - N), per(5.0), per(10 / 9), per(0.75), per(1e30)


def run_once(kind: str, args: tuple, *, tau: float, noise: float, scope: str, steps: int, device: str) -> float:
    from sweepengine.kernels import collide, delay

    S = args[0].shape[0]
    timing = dict(dt=0.02, n_saves=2, save_every=steps, snapshot_slot=np.full(S, -1), snapshot_stride=1, device=device)
    t0 = time.perf_counter()
    if kind == "plain":
        collide.integrate(*args, **timing)
    else:
        delay.integrate_delayed(
            *args, tau=tau, noise=noise, noise_seed=np.arange(S, dtype=np.int32), delay_scope=scope, **timing
        )
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--agents", type=int, nargs="+", default=[20, 200], help="agents per system M")
    p.add_argument("--systems", type=int, nargs="+", default=None, help="systems S per size (default by M)")
    p.add_argument("--tau", type=float, nargs="+", default=[0.5, 2.0])
    p.add_argument("--noise", type=float, default=0.01)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="small sizes for a CPU smoke run")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    if a.quick:
        a.agents, a.systems, a.steps, a.repeat, a.tau = [20], [16], 50, 1, [0.5]
    from sweepengine.engine import resolve_device
    from sweepengine.kernels.delay import history_bytes_per_system

    device = resolve_device(a.device)
    import warp as wp

    configs = [("plain", 0.0, 0.0, "all")]
    for t in a.tau:
        configs += [("delay", t, 0.0, "all"), ("delay", t, 0.0, "inter")]
    configs += [("delay", 0.0, a.noise, "all"), ("delay", a.tau[0], a.noise, "all")]
    results = []
    for k, M in enumerate(a.agents):
        S = a.systems[k] if a.systems else (16384 if M <= 32 else 2048)
        if wp.get_device(device).is_cpu and not a.quick:
            S = min(S, 64)
        args = state(M, S)
        base = None
        for kind, tau, noise, scope in configs:
            kw = dict(tau=tau, noise=noise, scope=scope, device=device)
            run_once(kind, args, steps=2, **kw)  # compile + warm up
            times = [run_once(kind, args, steps=a.steps, **kw) for _ in range(a.repeat)]
            sec = statistics.median(times)
            rate = 4 * M * (M - 1) * S * a.steps / sec
            base = rate if kind == "plain" else base
            row = dict(M=M, S=S, kernel=kind, tau=tau, noise=noise, delay_scope=scope, steps=a.steps, seconds=sec)
            row |= dict(pairs_per_s=rate, ratio_to_plain=rate / base, history_bytes_per_system=0)
            if tau > 0:
                row["history_bytes_per_system"] = history_bytes_per_system(tau, 0.02, M)
            results.append(row)
            print(
                f"M={M:4d} S={S:6d} {kind:5s} tau={tau:<4g} D={noise:<5g} {scope:5s} {sec:8.3f} s "
                f"{rate:.3e} pairs/s  x{rate / base:.2f}  history {row['history_bytes_per_system']} B/system",
                flush=True,
            )
    out = Path(a.out or REPO / "bench" / "results" / f"delay-{device.replace(':', '')}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    env = dict(device=device, device_name=str(wp.get_device(device).name), warp=wp.__version__)
    env |= dict(python=sys.version.split()[0], host=platform.node())
    out.write_text(json.dumps(dict(environment=env, dt=0.02, results=results), indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
