"""Delay/noise throughput in ``python -m sweepengine.bench --delay TAU ...`` (bench/README.md).

    python -m sweepengine.bench --delay 0.5 2.0 --device cuda:0 --agents 10 100 [--noise 0.01] [--out F.json]
    python -m sweepengine.bench --delay 0.5 --quick                # CPU smoke run (seconds)

For each N (``--agents``: agents per swarm, as in the main benchmark; M = 2N per system, so
``--agents 10 100`` is the issue's 20 and 200 agents per system) and batch size S it times, in
the same run and on the same resident initial state (``bench.initial_state``), the tau = 0 fused
kernel (``kernels/collide.py``, what the engine sends tau = 0, D = 0 systems to) and the delay
kernel (``kernels/delay.py``) at each tau with ``delay_scope`` "all" and "inter", with noise only
(tau = 0, D = ``--noise``) and with the first tau plus noise. Every configuration is compiled and
calibrated (``calibrate``: steps filling ``--seconds``), then timed ``--repeat`` times in
interleaved rounds (all configurations once per round, so drift of a shared machine hits them
alike), each round also timing an empty launch (0 steps: the launch's fixed cost); medians count.
Reports directed pair interactions per second (4 M (M - 1) per system-step) of the whole launch
(``pairs_per_s``) and of its steps alone (``pairs_per_s_steps``: less the fixed cost: on
Warp's CPU backend ~0.015 s per launch at M = 200, 16 systems; tiny on CUDA),
the ratios of both to the tau = 0 kernel at the same (N, S) (the issue asks >= 0.5 on the GPU at
20 and 200 agents) and the history bytes per system. The JSON (default bench/results/delay-<device>.json) holds the
environment (``bench.environment``), the plan, one row per configuration and, per "M:S", the
smallest ratio of any delay/noise configuration (``summary``).
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np

from sweepengine.bench import DT, REPO, FusedWarp, environment, initial_state


class DelayWarp:
    """``kernels/delay.integrate_delayed`` relaunched on resident device arrays (as ``bench.FusedWarp``)."""

    def __init__(self, state, *, device, tau, noise, scope, fast_math=False):
        import warp as wp

        from sweepengine.kernels import collide, delay

        self.wp, self.device, self.save_arg = wp, device, collide.SAVE_EVERY_ARG
        S = state["x0"].shape[0]
        args = [state[k] for k in ("x0", "v0", "alpha", "lam", "n_a", "n_b", "beta", "C", "l")]
        out = delay.integrate_delayed(
            *args, np.full(S, np.inf, np.float32), tau=tau, noise=noise, noise_seed=np.arange(S, dtype=np.int32),
            delay_scope=scope, dt=DT, n_saves=2, save_every=1, snapshot_slot=np.full(S, -1, np.int32),
            snapshot_stride=1, device=device, fast_math=fast_math, arrays=True,
        )  # fmt: skip
        self.out, self.launch = out, out["launch"]
        assert self.launch["inputs"][self.save_arg] == 1  # save_every sits where collide's does

    def step(self, n_steps: int = 1) -> None:
        self.launch["inputs"][self.save_arg] = int(n_steps)
        self.wp.launch_tiled(**self.launch)

    def synchronize(self) -> None:
        self.wp.synchronize_device(self.device)

    def all_finite(self) -> bool:
        return bool(np.all(self.out["features"].numpy()[:, -1, -1] == 1.0))


def timed(runner, n_steps: int) -> float:
    """Seconds of one launch of n_steps steps (0: the launch's fixed cost: set-up, pre-history, record)."""
    t0 = time.perf_counter()
    runner.step(n_steps)
    runner.synchronize()
    return time.perf_counter() - t0


def calibrate(runner, target_s: float, max_steps: int = 1_000_000) -> tuple[int, float]:
    """(steps, fixed seconds): compile, time an empty launch, then double the steps until they take
    a quarter of target_s beyond the fixed cost, and scale the count to fill target_s with steps."""
    timed(runner, 1)
    fixed = timed(runner, 0)
    n = 1
    while (took := timed(runner, n) - fixed) < target_s / 4 and n < max_steps:
        n *= 2
    return int(min(max(n, round(n * target_s / max(took, 1e-9))), max_steps)), fixed


def configurations(taus: list[float], noise: float) -> list[tuple[str, float, float, str]]:
    """(kernel, tau, D, delay_scope): tau = 0 first, then each tau (both scopes), noise, tau + noise."""
    rows = [("plain", 0.0, 0.0, "all")]
    for t in taus:
        rows += [("delay", t, 0.0, "all"), ("delay", t, 0.0, "inter")]
    return rows + [("delay", 0.0, noise, "all"), ("delay", taus[0], noise, "all")]


def default_systems(M: int, cuda: bool, quick: bool) -> int:
    """S per size: GPU 16384 (M <= 32) or 2048; CPU 64 (16 in --quick)."""
    if quick:
        return 16
    return (16384 if M <= 32 else 2048) if cuda else 64


def run(a, device: str) -> int:
    """The delay mode of ``sweepengine.bench`` (``a``: its parsed arguments, ``a.delay`` set)."""
    from sweepengine.specs import history_bytes_per_system

    cuda = device.startswith("cuda")
    taus = [float(t) for t in a.delay]
    agents = a.agents or ([5] if a.quick else [10, 100])
    seconds = a.seconds or (0.05 if a.quick else 0.3 if cuda else 0.5)
    repeat = a.repeat or (1 if a.quick else 3)
    configs = configurations(taus, a.noise)
    out = a.out or REPO / "bench" / "results" / f"delay-{device.replace(':', '')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    plan = dict(agents=agents, systems=a.systems, tau=taus, noise=a.noise, seconds=seconds, repeat=repeat, dt=DT)
    report = {"environment": environment(device), "plan": plan, "results": []}
    t_start = time.perf_counter()
    for N in agents:
        M = 2 * N
        for S in a.systems or [default_systems(M, cuda, a.quick)]:
            state = initial_state(N, S)
            runners, rows = [], []
            for kind, tau, noise, scope in configs:
                t0 = time.perf_counter()
                if kind == "plain":
                    r = FusedWarp(state, device=device)
                else:
                    r = DelayWarp(state, device=device, tau=tau, noise=noise, scope=scope)
                steps, fixed = calibrate(r, seconds)
                runners.append(r)
                rows.append(dict(agents_per_swarm=N, agents_per_system=M, systems=S, kernel=kind, tau=tau,
                                 noise=noise, delay_scope=scope, steps=steps, times=[], launch_times=[fixed],
                                 setup_s=time.perf_counter() - t0))  # fmt: skip
            for _ in range(repeat):  # interleaved rounds
                for r, row in zip(runners, rows, strict=True):
                    row["times"].append(timed(r, row["steps"]))
                    row["launch_times"].append(timed(r, 0))
            for r, row in zip(runners, rows, strict=True):
                sec, fixed = statistics.median(row["times"]), statistics.median(row["launch_times"])
                pairs = 4.0 * S * M * (M - 1) * row["steps"]
                row.update(seconds=sec, launch_s=fixed, pairs_per_s=pairs / sec)
                row["pairs_per_s_steps"] = pairs / max(sec - fixed, 1e-9)
                base = rows[0]
                row.update(ratio_to_tau0=row["pairs_per_s"] / base["pairs_per_s"], all_finite=r.all_finite())
                row["ratio_to_tau0_steps"] = row["pairs_per_s_steps"] / base["pairs_per_s_steps"]
                row["history_bytes_per_system"] = history_bytes_per_system(row["tau"], DT, M) if row["tau"] else 0
                report["results"].append(row)
                print(
                    f"N={N:<4} M={M:<4} S={S:<6} {row['kernel']:5s} tau={row['tau']:<4g} D={row['noise']:<5g} "
                    f"{row['delay_scope']:5s} {row['pairs_per_s']:.3e} pairs/s x{row['ratio_to_tau0']:.2f} "
                    f"(steps only x{row['ratio_to_tau0_steps']:.2f}; {row['steps']} steps, {sec:.3f} s, "
                    f"launch {fixed:.3f} s) history {row['history_bytes_per_system']} B/system",
                    flush=True,
                )
            del runners
            worst = min(row["ratio_to_tau0"] for row in rows[1:])
            report.setdefault("summary", {})[f"{M}:{S}"] = {"min_ratio_to_tau0": worst}
            report["wall_s"] = time.perf_counter() - t_start
            Path(out).write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {out} ({report['wall_s']:.0f} s)")
    return 0
