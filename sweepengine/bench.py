"""Throughput benchmark of the batched RK4 integrator, with its baselines in the same run.

    python -m sweepengine.bench [--device cpu|cuda:0] [--agents 10 20 50 100 200]
                                [--systems 1024 4096 16384 65536] [--quick] [--out bench/results/NAME.json]
    python -m sweepengine.bench --delay 0.5 2.0 [--agents 10 100] ...   # delay kernel vs tau = 0 (bench_delay.py)

Measures, on one device, directed pair interactions per second (one per ordered pair i != j of a
system per force evaluation, four evaluations per RK4 step) and system-steps per second, for the
fused kernel (``sweepengine.kernels.collide``: one launch for the whole run, several systems per
block; ``warp_fused_serial``, the CPU path of a thread per system, evaluates each unordered pair
once and applies it to both agents: its pairs/s count the M(M-1) directed pairs as done, half of
them not computed, ``pairs_computed_per_s`` the computed ones; every
other implementation computes every pair it counts) and the baselines of
``sweepengine.kernels.baselines`` (batched NumPy over the (S, M, M) pair tensor, a naive
thread-per-agent Warp kernel with one launch per RK4 stage, and batched PyTorch eager /
``torch.compile`` where torch imports). ``--agents`` counts agents per swarm; every system holds
two full swarms, M = 2 N agents. The equations are those of docs/physics.md §1 (Hindes et al.,
Phys. Rev. E 103, 062602, 2021).

Time per configuration is adaptive: one calibration step, then as many steps as fill
``--seconds``. The JSON records device, versions, git sha (``provenance.code_version``) and the source digest of
``kernels/`` and ``sweepengine/`` (``provenance.source_digest``, as stores record them),
per-configuration results, the kernel's launch shape, bytes per system, an occupancy sweep
(block sizes) and the fast-math accuracy against the float64 NumPy reference. A PNG of
throughput vs agents per system is drawn by ``bench/plot_results.py`` (matplotlib lives there).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
DT = 0.02
PAIR_BYTES = 48  # (S, M, M) baselines: ~12 float32 temporaries per pair
NUMPY_PAIRS = 2_000_000  # the NumPy baseline's batch: S M^2 at most this (it runs on the host)


def initial_state(N: int, S: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Two swarms of N agents per system, near each other, flock-speed velocities: [S, 2N, 2].

    64 distinct systems tiled over S (throughput does not depend on which systems repeat).
    Agents are drawn in disks of the relaxed flocks' size, so forces are typical of a collision.
    """
    rng = np.random.default_rng(seed)
    M = 2 * N
    k = min(S, 64)
    radius = 0.3 * math.sqrt(N) + 0.5
    r = radius * np.sqrt(rng.random((k, M)))
    phi = 2 * np.pi * rng.random((k, M))
    x = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    x[:, :N, 0] -= radius
    x[:, N:, 0] += radius
    v = np.zeros_like(x)
    v[:, :N, 0] = 0.447
    v[:, N:, 0] = -0.447
    v += 0.01 * rng.standard_normal(v.shape)
    reps = -(-S // k)
    tile = lambda a: np.ascontiguousarray(np.tile(a, (reps,) + (1,) * (a.ndim - 1))[:S], dtype=np.float32)  # noqa: E731
    return {
        "x0": tile(x),
        "v0": tile(v),
        "alpha": np.ones((S, M), np.float32),
        "lam": np.full((S, M), 0.5, np.float32),
        "n_a": np.full(S, N, np.int32),
        "n_b": np.full(S, N, np.int32),
        "beta": np.full(S, 5.0, np.float32),
        "C": np.full(S, 10.0 / 9.0, np.float32),
        "l": np.full(S, 0.75, np.float32),
    }


class FusedWarp:
    """The production kernel (sweepengine.kernels.collide.integrate_collisions) on resident device arrays."""

    def __init__(
        self,
        state,
        *,
        device,
        fast_math=False,
        systems_per_block=None,
        block_dim=None,
        max_registers=None,
        pair_loop="all",
        exponent_ratio=None,
        lanes=1,
    ):
        import warp as wp

        import sweepengine.kernels.collide as kc

        self.wp, self.kc, self.device = wp, kc, device
        S = state["x0"].shape[0]
        out = kc.integrate(
            state["x0"],
            state["v0"],
            state["alpha"],
            state["lam"],
            state["n_a"],
            state["n_b"],
            state["beta"],
            state["C"],
            state["l"],
            np.full(S, np.inf, np.float32),
            dt=DT,
            n_saves=2,
            save_every=1,
            snapshot_slot=np.full(S, -1, np.int32),
            snapshot_stride=1,
            device=device,
            fast_math=fast_math,
            systems_per_block=systems_per_block,
            block_dim=block_dim,
            arrays=True,
            max_registers=max_registers,
            pair_loop=pair_loop,
            exponent_ratio=exponent_ratio,
            lanes=lanes,
        )
        self.out, self.launch = out, out["launch"]
        self.lanes = int(out["lanes"])
        self.systems_per_block = int(self.launch["inputs"][-1])
        self.block_dim = int(self.launch["block_dim"])
        build = "warp_fused_fastmath" if fast_math else "warp_fused"
        self.name = (
            build + ("" if pair_loop == "all" else "_" + pair_loop) + ("" if exponent_ratio is None else "_ratio")
        )
        self.max_registers, self.pair_loop = max_registers, pair_loop

    def step(self, n_steps: int = 1) -> None:
        self.launch["inputs"][self.kc.SAVE_EVERY_ARG] = int(n_steps)
        self.kc.run_launch(self.launch)

    def synchronize(self) -> None:
        self.wp.synchronize_device(self.device)

    def all_finite(self) -> bool:
        return bool(np.all(self.out["features"].numpy()[:, -1, -1] == 1.0))


#: the fused kernel's builds by implementation name ("_serial": its pairs/s still count all M(M-1)
#: directed pairs, half of them not computed but applied as the reaction)
FUSED = {
    "warp_fused": {},
    "warp_fused_fastmath": {"fast_math": True},
    # the fast build's one-exponential pair force at the benchmark's l = 0.75 (1/l = 4/3; kernels/options.py),
    # what campaigns with fast_math use there; "warp_fused_fastmath" is its two-exponential form
    "warp_fused_fastmath_ratio": {"fast_math": True, "exponent_ratio": (4, 3)},
    "warp_fused_serial": {"pair_loop": "serial"},  # CPU only: a thread per system (kernels/serial.py)
    # the same with pair_loop "tiles" (Newton's third law: warp tiles, or the packed loop up to 32
    # agents, kernels/tiles.py); its pairs/s count all M(M-1) directed pairs, half of them reactions
    "warp_fused_fastmath_tiles_ratio": {"fast_math": True, "exponent_ratio": (4, 3), "pair_loop": "tiles"},
}


def make_runner(impl: str, state, device: str, **kw):
    """A runner with step(n), synchronize() for one implementation name."""
    from sweepengine.kernels import baselines

    args = [state[k] for k in ("x0", "v0", "alpha", "lam", "n_a", "n_b", "beta", "C", "l")]
    if impl in FUSED:
        return FusedWarp(state, device=device, **FUSED[impl], **kw)
    if impl == "warp_naive":
        return baselines.NaiveWarpRK4(*args, dt=DT, device=device)
    if impl == "numpy":
        return baselines.NumpyRK4(*args, dt=DT)
    if impl in ("torch_eager", "torch_compile"):
        dev = "cuda:" + device.split(":")[1] if device.startswith("cuda") else "cpu"
        return baselines.TorchRK4(*args, dt=DT, device=dev, compile=impl == "torch_compile")
    raise ValueError(f"unknown implementation {impl!r}")


def time_runner(runner, target_s: float, max_steps: int = 1_000_000) -> tuple[int, float, float]:
    """(steps, seconds, warm-up seconds): warm up (compiles), double the step count until a run
    takes a quarter of target_s, then time one run scaled to fill target_s."""
    t0 = time.perf_counter()
    runner.step(1)
    runner.synchronize()
    warm = time.perf_counter() - t0
    n = 1
    while True:
        t0 = time.perf_counter()
        runner.step(n)
        runner.synchronize()
        took = time.perf_counter() - t0
        if took >= target_s / 4 or n >= max_steps:
            break
        n *= 2
    n = int(min(max(n, round(n * target_s / max(took, 1e-9))), max_steps))
    t0 = time.perf_counter()
    runner.step(n)
    runner.synchronize()
    return n, time.perf_counter() - t0, warm


def measure(impl, N, S, state, device, target_s, **kw) -> dict:
    """One configuration's record (pairs/s, system-steps/s, launch shape, memory per system)."""
    M = 2 * N
    t_build = time.perf_counter()
    runner = make_runner(impl, state, device, **kw)
    build = time.perf_counter() - t_build
    steps, seconds, warm = time_runner(runner, target_s)
    pairs = 4.0 * S * M * (M - 1) * steps
    rec = {
        "impl": runner.name,
        "agents_per_swarm": N,
        "agents_per_system": M,
        "systems": S,
        "steps": steps,
        "seconds": seconds,
        "pairs_per_s": pairs / seconds,
        "system_steps_per_s": S * steps / seconds,
        "setup_s": build + warm,
    }
    if isinstance(runner, FusedWarp):
        rec.update(
            systems_per_block=runner.systems_per_block,
            block_dim=runner.block_dim,
            lanes_per_agent=runner.lanes,
            lane_use=runner.systems_per_block * M * runner.lanes / runner.block_dim,
            max_registers=runner.max_registers,
            bytes_per_system=runner.kc.bytes_per_system(M, 2, runner.pair_loop),
            pair_loop=runner.pair_loop,
            pairs_computed_per_s=rec["pairs_per_s"] / (1 if runner.pair_loop == "all" else 2),
            all_finite=runner.all_finite(),
        )
    del runner
    if impl.startswith("torch"):
        import torch

        if torch.cuda.is_available():
            torch.cuda.empty_cache()  # hand the (S, M, M) temporaries back before the next configuration
    return rec


def fast_math_accuracy(device: str, N_list=(10, 100), S: int = 8, steps=(1, 100)) -> list[dict]:
    """Max |x - x_ref| (float64 NumPy reference) after 1 and 100 RK4 steps: accurate and fast math."""
    import sweepengine.kernels.collide as kc
    from sweepengine.kernels.reference import integrate_reference

    rows = []
    for N in N_list:
        st = initial_state(N, S, seed=1)
        for n_steps in steps:
            xr, vr = integrate_reference(
                st["x0"], st["v0"], st["alpha"], st["lam"], st["n_a"], st["n_b"], st["beta"], st["C"], st["l"],
                dt=DT, n_steps=n_steps,
            )  # fmt: skip
            row = {"agents_per_swarm": N, "steps": n_steps, "systems": S}
            for key, fm, pl in (("accurate", False, "all"), ("fast_math", True, "all")):
                out = kc.integrate(
                    st["x0"], st["v0"], st["alpha"], st["lam"], st["n_a"], st["n_b"], st["beta"], st["C"], st["l"],
                    np.full(S, np.inf, np.float32), dt=DT, n_saves=2, save_every=n_steps,
                    snapshot_slot=np.full(S, -1, np.int32), snapshot_stride=1, device=device, fast_math=fm,
                    pair_loop=pl,
                )  # fmt: skip
                row[f"{key}_max_abs_dx"] = float(np.abs(out["x"] - xr).max())
                row[f"{key}_max_abs_dv"] = float(np.abs(out["v"] - vr).max())
            rows.append(row)
    return rows


def tuning_shapes(M: int, cuda: bool) -> list[dict]:
    """Launch options to time besides the default, for the occupancy sweep (CUDA only).

    Block shapes (one system per warp-rounded block: the old layout; 64-512-thread packings) for
    the accurate build, and register caps 8 below and above the default
    ``collide.CUDA_MAX_REGISTERS`` (72 accurate, 64 fast math; 85-90 uncapped with ptxas for
    sm_90) for both builds.
    """
    from sweepengine.kernels.collide import CUDA_MAX_REGISTERS

    if not cuda:
        return []
    one = max(32, -(-M // 32) * 32)
    shapes = {(1, one)}
    for B in (64, 128, 256, 512):
        if B >= M and (B // M) * M / B > 0.6:
            shapes.add((B // M, B))
    out = [{"impl": "warp_fused", "systems_per_block": spb, "block_dim": B} for spb, B in sorted(shapes)]
    for impl, fast in (("warp_fused", False), ("warp_fused_fastmath", True)):
        caps = [CUDA_MAX_REGISTERS[fast] - 8, CUDA_MAX_REGISTERS[fast] + 8]  # one build per cap and N
        out += [{"impl": impl, "max_registers": r} for r in caps]
    return out


def environment(device: str) -> dict:
    import warp as wp

    env = {
        "device": device,
        "device_name": str(wp.get_device(device).name),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "warp": wp.__version__,
        "platform": platform.platform(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "loadavg": os.getloadavg(),
        "timestamp_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    try:
        import torch

        env["torch"] = torch.__version__
    except ImportError:
        env["torch"] = None
    from sweepengine.provenance import code_version, source_digest  # what a store records, too

    env["git_sha"] = code_version()
    env["source_sha256"] = source_digest()
    return env


def write_results(out: Path, benchmark: str, rows: list[dict], device: str) -> None:
    """Write a bench script's record to ``out``: {benchmark, results: rows, environment}."""
    record = {"benchmark": benchmark, "results": rows, "environment": environment(device)}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m sweepengine.bench", description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    p.add_argument("--agents", type=int, nargs="+", help="agents per swarm N (systems hold 2N agents)")
    p.add_argument("--systems", type=int, nargs="+", help="batch sizes S")
    p.add_argument("--quick", action="store_true", help="tiny CPU-sized run (about a minute)")
    p.add_argument("--seconds", type=float, help="timed seconds per configuration")
    p.add_argument("--impls", nargs="+", help="subset of implementations to run")
    p.add_argument("--max-pair-bytes", type=float, help="skip (S, M, M) baselines above this memory")
    p.add_argument("--compile-configs", nargs="*", help="N:S pairs for torch.compile (default 10:16384 100:4096)")
    p.add_argument("--no-tune", action="store_true", help="skip the block-size sweep")
    p.add_argument("--budget", type=float, help="stop starting new configurations after this many seconds")
    p.add_argument("--no-plot", action="store_true", help="do not draw the PNG")
    p.add_argument("--out", type=Path, help="JSON path (default bench/results/bench-<device>.json)")
    g = p.add_argument_group("delay mode (sweepengine.bench_delay: tau = 0 kernel vs kernels/delay.py)")
    g.add_argument("--delay", type=float, nargs="+", metavar="TAU", help="time the delay kernel at these tau")
    g.add_argument("--noise", type=float, default=0.01, help="D of the noise configurations (default 0.01)")
    g.add_argument("--repeat", type=int, help="timed rounds per configuration, median (default 3)")
    a = p.parse_args(argv)
    if a.delay is not None and (any(not t >= DT for t in a.delay) or not a.noise > 0):
        p.error(f"--delay: every tau must be >= dt = {DT} and --noise > 0, got {a.delay}, {a.noise}")
    if a.repeat is not None and a.repeat < 1:
        p.error(f"--repeat must be positive, got {a.repeat}")
    for name in ("agents", "systems"):
        vals = getattr(a, name)
        if vals is not None and any(v < 1 for v in vals):
            p.error(f"--{name} must be positive integers, got {vals}")
    if a.agents and max(a.agents) * 2 > 512:
        p.error(f"--agents: at most 256 per swarm (512 per system), got {max(a.agents)}")
    if a.seconds is not None and not a.seconds > 0:
        p.error(f"--seconds must be positive, got {a.seconds}")
    return a


def plan(a: argparse.Namespace, cuda: bool, have_torch: bool) -> dict:
    """Sizes and implementations for this run (GPU: the full grid; CPU: small S, few steps)."""
    if a.quick:
        cfg = dict(agents=[5, 10], systems=[4, 16], seconds=0.05, max_pair_bytes=2e8, tune=False)
    elif cuda:
        cfg = dict(
            agents=[10, 20, 50, 100, 200],
            systems=[1024, 4096, 16384, 65536],
            seconds=0.3,
            max_pair_bytes=2e10,
            budget=270.0,  # seconds: then no new configuration starts (tests + bench fit one call)
        )
    else:
        cfg = dict(agents=[10, 20, 50, 100], systems=[16, 64], seconds=1.0, max_pair_bytes=2e9)
    cfg.setdefault("tune", cuda)
    cfg.setdefault("budget", None)
    if a.budget is not None:
        cfg["budget"] = a.budget
    impls = ["warp_fused", "warp_naive", "numpy"]
    if cuda:
        impls[1:1] = ["warp_fused_fastmath", "warp_fused_fastmath_ratio"]
    else:  # the CPU path (kernels/serial.py)
        impls.insert(1, "warp_fused_serial")
    if have_torch:
        impls += ["torch_eager", "torch_compile"]
    cfg["impls"] = impls
    for key in ("agents", "systems", "seconds", "impls", "max_pair_bytes"):
        if getattr(a, key) is not None:
            cfg[key] = getattr(a, key)
    if a.no_tune:
        cfg["tune"] = False
    compile_cfgs = a.compile_configs if a.compile_configs is not None else ["10:16384", "100:4096"]
    if a.quick:
        compile_cfgs = a.compile_configs if a.compile_configs is not None else []
    cfg["compile_configs"] = [tuple(int(t) for t in c.split(":")) for c in compile_cfgs]
    return cfg


def main(argv=None) -> int:
    a = parse_args(argv)
    from sweepengine.engine import resolve_device

    try:
        device = resolve_device(a.device)
    except ValueError as exc:
        print(f"error: --device: {exc}", file=sys.stderr)
        return 2
    if a.delay is not None:
        from sweepengine.bench_delay import run

        return run(a, device)
    from sweepengine.kernels.baselines import torch_available

    cuda = device.startswith("cuda")
    cfg = plan(a, cuda, torch_available())
    out = a.out or REPO / "bench" / "results" / f"bench-{device.replace(':', '')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    report = {"environment": environment(device), "plan": {k: v for k, v in cfg.items()}, "results": []}
    report["plan"]["dt"] = DT
    t_start = time.perf_counter()

    def over_budget(impl, N, S) -> bool:
        if cfg["budget"] is None or time.perf_counter() - t_start < cfg["budget"]:
            return False
        report["results"].append({"impl": impl, "agents_per_swarm": N, "systems": S, "skipped": "time budget"})
        return True

    def save() -> None:
        report["summary"] = summarise(report["results"])
        report["wall_s"] = time.perf_counter() - t_start
        out.write_text(json.dumps(report, indent=1))

    def record(rec: dict) -> None:
        report["results"].append(rec)
        extra = f" block {rec['systems_per_block']}x{rec['block_dim']}" if "block_dim" in rec else ""
        if rec.get("max_registers"):
            extra += f" maxreg {rec['max_registers']}"
        print(
            f"{rec['impl']:>20} N={rec['agents_per_swarm']:<4} S={rec['systems']:<6} "
            f"{rec['pairs_per_s']:.3e} pairs/s {rec['system_steps_per_s']:.3e} sys-steps/s"
            f" ({rec['steps']} steps, {rec['seconds']:.2f} s){extra}",
            flush=True,
        )

    for N in cfg["agents"]:
        M = 2 * N
        for S in cfg["systems"]:
            state = initial_state(N, S)
            for impl in cfg["impls"]:
                if impl == "torch_compile" and (N, S) not in cfg["compile_configs"]:
                    continue
                pair_mem = PAIR_BYTES * S * M * M
                if impl in ("numpy", "torch_eager", "torch_compile") and pair_mem > cfg["max_pair_bytes"]:
                    continue
                if over_budget(impl, N, S):
                    continue
                run_S, run_state = S, state
                if impl == "numpy":
                    # the host baseline once per N, on at most NUMPY_PAIRS pairs per force evaluation
                    if S != cfg["systems"][0]:
                        continue
                    run_S = max(1, min(S, NUMPY_PAIRS // (M * M)))
                    run_state = state if run_S == S else initial_state(N, run_S)
                try:
                    record(measure(impl, N, run_S, run_state, device, cfg["seconds"]))
                except Exception as exc:  # a baseline that cannot run here is reported, not fatal
                    report["results"].append({"impl": impl, "agents_per_swarm": N, "systems": S, "error": repr(exc)})
                    print(f"{impl:>20} N={N} S={S} failed: {exc!r}", file=sys.stderr, flush=True)
        save()
    for N in cfg["agents"] if cfg["tune"] else []:
        M = 2 * N
        S = 16384 if 16384 in cfg["systems"] else max(cfg["systems"])
        state = initial_state(N, S)
        for opt in tuning_shapes(M, cuda):
            opt = dict(opt)
            impl = opt.pop("impl")
            if over_budget(impl, N, S):
                continue
            try:
                rec = measure(impl, N, S, state, device, cfg["seconds"], **opt)
            except Exception as exc:
                report["results"].append({"impl": impl, "agents_per_swarm": N, "systems": S, "error": repr(exc)})
                print(f"{impl:>20} N={N} S={S} {opt} failed: {exc!r}", file=sys.stderr, flush=True)
                continue
            rec["tuning"] = True
            record(rec)
        save()
    if not a.quick:
        try:
            report["fast_math_accuracy"] = fast_math_accuracy(device)
        except Exception as exc:
            report["fast_math_accuracy"] = {"error": repr(exc)}
    save()
    print(f"wrote {out} ({report['wall_s']:.0f} s)")
    if not a.no_plot:
        plot = REPO / "bench" / "plot_results.py"
        if not plot.is_file():  # an installed package: bench/ is part of the repository, not of the wheel
            print("no plot: bench/plot_results.py is in the repository checkout, not in an install", file=sys.stderr)
            return 0
        r = subprocess.run([sys.executable, str(plot), str(out)], capture_output=True, text=True)
        print(r.stdout.strip() or r.stderr.strip())
        if r.returncode != 0:
            print(f"bench/plot_results.py failed (exit {r.returncode}); the results are in {out}", file=sys.stderr)
            return 1
    return 0


def summarise(results: list[dict]) -> dict:
    """Best pairs/s per (implementation, agents per system) over batch sizes and block shapes."""
    best: dict[str, dict[str, float]] = {}
    for r in results:
        if "pairs_per_s" in r:
            row = best.setdefault(r["impl"], {})
            key = str(r["agents_per_system"])
            row[key] = max(row.get(key, 0.0), r["pairs_per_s"])
    return best


if __name__ == "__main__":
    sys.exit(main())
