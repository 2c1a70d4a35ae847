"""Benchmark harness and baselines (issue 6).

Every baseline of ``sweepengine.kernels.baselines`` and the fused kernel (one and several systems per block,
accurate and fast-math) take the same RK4 step as the float64 NumPy reference
(``sweepengine.kernels.reference``); the harness runs end to end in --quick mode in a real subprocess and
writes a JSON whose numbers are consistent with its own pair count; bad options fail cleanly.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import device_params, warp_devices

from sweepengine.kernels import reference

REPO = Path(__file__).resolve().parent.parent
M = 12  # padded agents; systems hold 2..12 real agents


@pytest.fixture(scope="module")
def systems():
    """5 systems of unequal, padded swarms with per-agent alpha, lam and per-system beta, C, l."""
    rng = np.random.default_rng(7)
    S = 5
    n_a = np.array([3, 5, 6, 4, 1])
    n_b = np.array([4, 5, 6, 3, 1])
    mask = reference.agent_mask(n_a, n_b, M)
    x0 = rng.normal(size=(S, M, 2)) * 1.5 * mask[..., None]
    v0 = rng.normal(size=(S, M, 2)) * 0.4 * mask[..., None]
    p = dict(
        x0=x0.astype(np.float32),
        v0=v0.astype(np.float32),
        alpha=rng.uniform(0.5, 1.5, (S, M)).astype(np.float32),
        lam=rng.uniform(0.1, 2.0, (S, M)).astype(np.float32),
        n_a=n_a,
        n_b=n_b,
        beta=rng.uniform(1.0, 5.0, S).astype(np.float32),
        C=rng.uniform(0.8, 1.5, S).astype(np.float32),
        l=rng.uniform(0.5, 0.9, S).astype(np.float32),
    )
    dt = 0.05
    args = [p[k].astype(np.float64) for k in ("x0", "v0", "alpha", "lam")]
    xr, vr = reference.integrate_reference(*args, n_a, n_b, p["beta"], p["C"], p["l"], dt=dt, n_steps=1)
    # the step is not trivial: it moves every real agent
    assert np.all(np.linalg.norm(xr - x0, axis=-1)[mask] > 1e-4)
    return p, dt, (xr, vr), mask


def _check(x, v, ref, mask, tol):
    xr, vr = ref
    assert np.abs(x - xr)[mask].max() < tol
    assert np.abs(v - vr)[mask].max() < tol


def _args(p):
    return [p[k] for k in ("x0", "v0", "alpha", "lam", "n_a", "n_b", "beta", "C", "l")]


def test_numpy_baseline_one_step(systems):
    from sweepengine.kernels.baselines import NumpyRK4

    p, dt, ref, mask = systems
    b = NumpyRK4(*_args(p), dt=dt)
    b.step(1)
    _check(*b.state(), ref, mask, 2e-5)


@pytest.mark.parametrize("device", device_params())
def test_naive_warp_baseline_one_step(systems, device):
    from sweepengine.kernels.baselines import NaiveWarpRK4

    p, dt, ref, mask = systems
    b = NaiveWarpRK4(*_args(p), dt=dt, device=device, graph_steps=1)
    b.step(1)
    b.synchronize()
    _check(*b.state(), ref, mask, 2e-5)


def test_torch_baselines_one_step(systems):
    pytest.importorskip("torch")
    from sweepengine.kernels.baselines import TorchRK4

    p, dt, ref, mask = systems
    for compile_ in (False, True):
        b = TorchRK4(*_args(p), dt=dt, device="cuda" if _cuda_torch() else "cpu", compile=compile_)
        b.step(1)
        b.synchronize()
        _check(*b.state(), ref, mask, 2e-5)


def _cuda_torch() -> bool:
    import torch

    return torch.cuda.is_available()


@pytest.mark.parametrize("device", device_params())
@pytest.mark.parametrize("layout", ["default", "packed3", "maxreg64"])
@pytest.mark.parametrize("fast_math", [False, True], ids=["accurate", "fastmath"])
def test_fused_kernel_one_step(systems, device, layout, fast_math):
    """The production kernel, one system per block and three per block (lanes of no system
    included: 5 systems -> 2 blocks), capped at 64 registers (CUDA), accurate and fast-math
    builds, against the reference."""
    import sweepengine.kernels.collide as kc

    p, dt, ref, mask = systems
    S = p["x0"].shape[0]
    out = kc.integrate(
        *_args(p),
        np.full(S, np.inf, np.float32),
        dt=dt,
        n_saves=2,
        save_every=1,
        snapshot_slot=np.array([-1, 0, -1, -1, 1], np.int32),
        snapshot_stride=1,
        device=device,
        fast_math=fast_math,
        systems_per_block=3 if layout == "packed3" else None,
        max_registers=64 if layout == "maxreg64" else None,
    )
    tol = 2e-4 if fast_math else 2e-5
    _check(out["x"], out["v"], ref, mask, tol)
    # snapshots and the feature record of systems in the second, half-empty block
    np.testing.assert_allclose(out["snap_x"][1, 1], out["x"][4], atol=0)
    assert np.all(out["features"][:, :, -1] == 1.0)
    com_a = (ref[0][4, :1]).mean(axis=0)
    np.testing.assert_allclose(out["features"][4, 1, 0:2], com_a, atol=tol)


def test_cuda_launch_shapes_pack_small_systems():
    """Default CUDA layout: whole systems per block, warp multiples, never fewer lanes in use
    than one system per warp-rounded block (the old layout)."""
    import sweepengine.kernels.collide as kc

    for m in range(2, 513):
        spb, B = kc.cuda_launch_shape(m)
        one = max(32, -(-m // 32) * 32)
        assert B % 32 == 0 and spb * m <= B <= kc.MAX_BLOCK
        assert spb * m / B >= m / one - 1e-12
    assert kc.cuda_launch_shape(20) == (8, 160)
    with pytest.raises(ValueError, match="block"):
        kc.launch_shape(20, warp_devices()[0], systems_per_block=3, block_dim=40, registers=64)


def test_bench_quick_end_to_end(tmp_path):
    out = tmp_path / "b.json"
    device = warp_devices()[0]  # cpu where Warp has it (the GPU machine's kit has no CPU compiler)
    cmd = [sys.executable, "-m", "sweepengine.bench", "--quick", "--agents", "3", "6", "--systems", "2", "5"]
    cmd += ["--device", device]
    r = subprocess.run(
        [*cmd, "--seconds", "0.02", "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(out.read_text())
    env = report["environment"]
    assert env["device"] == device and env["warp"] and env["numpy"] and len(env["git_sha"]) >= 7
    impls = {rec["impl"] for rec in report["results"]}
    assert {"warp_fused", "warp_naive", "numpy"} <= impls
    for rec in report["results"]:
        assert "error" not in rec, rec
        m = rec["agents_per_system"]
        pairs = 4 * rec["systems"] * m * (m - 1) * rec["steps"]
        assert rec["pairs_per_s"] == pytest.approx(pairs / rec["seconds"])
        assert rec["system_steps_per_s"] == pytest.approx(rec["systems"] * rec["steps"] / rec["seconds"])
        if rec["impl"] == "warp_fused":
            assert rec["all_finite"] and rec["bytes_per_system"] > 0
    assert {(r["agents_per_swarm"], r["systems"]) for r in report["results"] if r["impl"] == "warp_fused"} == {
        (3, 2),
        (3, 5),
        (6, 2),
        (6, 5),
    }
    assert set(report["summary"]["warp_fused"]) == {"6", "12"}
    assert out.with_suffix(".png").stat().st_size > 1000


def test_bench_delay_mode_quick(tmp_path):
    """``--delay``: the tau = 0 fused kernel and the delay kernel (each tau, both scopes, noise,
    tau + noise) timed in one run; pairs/s consistent with the pair count, ratios to tau = 0,
    history bytes per system (kernels/delay.py's ring buffer)."""
    from sweepengine.specs import history_bytes_per_system

    out = tmp_path / "d.json"
    cmd = [sys.executable, "-m", "sweepengine.bench", "--delay", "0.5", "1.0", "--quick", "--agents", "3"]
    cmd += ["--systems", "2", "--seconds", "0.02", "--repeat", "2", "--device", warp_devices()[0], "--out", str(out)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["environment"]["git_sha"] and report["plan"]["tau"] == [0.5, 1.0]
    rows = report["results"]
    got = [(row["kernel"], row["tau"], row["noise"], row["delay_scope"]) for row in rows]
    assert got == [("plain", 0.0, 0.0, "all"), ("delay", 0.5, 0.0, "all"), ("delay", 0.5, 0.0, "inter"),
                   ("delay", 1.0, 0.0, "all"), ("delay", 1.0, 0.0, "inter"), ("delay", 0.0, 0.01, "all"),
                   ("delay", 0.5, 0.01, "all")]  # fmt: skip
    for row in rows:
        assert row["agents_per_system"] == 6 and row["systems"] == 2 and len(row["times"]) == 2
        assert row["pairs_per_s"] == pytest.approx(4 * 2 * 6 * 5 * row["steps"] / row["seconds"])
        assert 0 <= row["launch_s"] < row["seconds"] and row["pairs_per_s_steps"] >= row["pairs_per_s"]
        assert row["ratio_to_tau0"] == pytest.approx(row["pairs_per_s"] / rows[0]["pairs_per_s"])
        assert row["ratio_to_tau0_steps"] == pytest.approx(row["pairs_per_s_steps"] / rows[0]["pairs_per_s_steps"])
        assert row["all_finite"]
        assert row["history_bytes_per_system"] == (history_bytes_per_system(row["tau"], 0.02, 6) if row["tau"] else 0)
    assert rows[3]["history_bytes_per_system"] > rows[1]["history_bytes_per_system"] > 0
    assert set(report["summary"]) == {"6:2"}


@pytest.mark.parametrize(
    "bad", [["--agents", "0"], ["--seconds", "-1"], ["--device", "tpu"], ["--delay", "0.01"], ["--repeat", "0"]]
)
def test_bench_bad_options_fail_cleanly(tmp_path, bad):
    r = subprocess.run(
        [sys.executable, "-m", "sweepengine.bench", "--quick", *bad, "--out", str(tmp_path / "x.json")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0
    assert bad[0] in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.json").exists()


@pytest.mark.cuda
@pytest.mark.parametrize("device", [d for d in device_params() if d.id == "cuda:0"])
def test_64k_systems_of_200_agents_run(device):
    """Memory: a 64k-system batch at 200 agents per system runs; sampled systems match the reference."""
    import sweepengine.kernels.collide as kc
    from sweepengine.bench import initial_state

    S, N = 65536, 100
    st = initial_state(N, S)
    out = kc.integrate(
        *[st[k] for k in ("x0", "v0", "alpha", "lam", "n_a", "n_b", "beta", "C", "l")],
        np.full(S, np.inf, np.float32),
        dt=0.02,
        n_saves=3,
        save_every=1,
        snapshot_slot=np.full(S, -1, np.int32),
        snapshot_stride=1,
        device=device,
    )
    assert out["features"].shape == (S, 3, 17) and np.all(out["features"][:, :, -1] == 1.0)
    pick = np.array([0, 1, 63, S - 1])  # initial_state tiles 64 systems: S-1 repeats system 63
    args = [st[k][pick].astype(np.float64) for k in ("x0", "v0", "alpha", "lam")]
    xr, _ = reference.integrate_reference(
        *args, st["n_a"][pick], st["n_b"][pick], st["beta"][pick], st["C"][pick], st["l"][pick], dt=0.02, n_steps=2
    )
    assert np.abs(out["x"][pick] - xr).max() < 1e-4


@pytest.mark.parametrize("device", device_params())
def test_fast_math_switch_reaches_the_kernel(device):
    """CollisionBatch(fast_math=...) is validated and selects the fast build: a different
    rounding of the same equations (on CPU too: one division per pair instead of two), so close
    to, but not bitwise, the accurate build over this short run."""
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    kw = dict(n_a=5, n_b=5, alpha_a=1.0, alpha_b=1.0, lam_a=1.0, lam_b=1.0, beta=5.0, C=10 / 9, l=0.75)
    kw.update(theta=[0.1, 0.3], D=6.0, seed=[1, 2], T=2.0, dt=0.02, save_interval=1.0, device=device)
    with pytest.raises(ValueError, match="fast_math"):
        CollisionBatch(**kw, fast_math="yes")
    acc = simulate(CollisionBatch(**kw, relax_iterations=50))
    fast = simulate(CollisionBatch(**kw, relax_iterations=50, fast_math=True))
    assert 0 < np.abs(fast.x - acc.x).max() < 1e-3
    assert not fast.diverged.any()


def test_fig4_timing_script_smoke(tmp_path):
    """The campaign-level timing script (shrunk grid) runs the real runner with compute
    overlapped with writes and leaves a complete store."""
    from sweepengine.status import status

    store, out = tmp_path / "s.zarr", tmp_path / "t.json"
    cmd = [sys.executable, "bench/fig4_timing.py", "--smoke", "--device", warp_devices()[0]]
    r = subprocess.run([*cmd, "--store", str(store), "--out", str(out)], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    rec = json.loads(out.read_text())
    assert rec["complete"] and rec["cells"] == 4 and "overlapped" in rec["scheduler"]
    assert 0 < rec["device_busy_s"] <= rec["wall_s"] and rec["driver_write_s"] > 0
    st = status(store)
    assert st["cells_done"] == st["cells_total"] == 4


def test_dask_scaling_script_smoke(tmp_path):
    """The CPU Dask-scaling script runs the real runner on LocalClusters of 1 and 2 worker
    processes (model time shrunk) and reports every cell written by each."""
    out = tmp_path / "d.json"
    cmd = [sys.executable, "bench/dask_scaling.py", "--workers", "1", "2", "--T", "2.0", "--out", str(out)]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    runs = json.loads(out.read_text())["runs"]
    assert [run["workers"] for run in runs] == [1, 2]
    assert all(run["cells"] == 64 and 0 < run["busy_s"] <= run["wall_s"] for run in runs)
    assert runs[0]["speedup_vs_first"] == 1.0
