"""Search campaigns (sweepengine.search): lam_min by k-section against a dense lam grid, bad input, resume."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

from sweepengine.analysis.classify import Outcome, classify
from sweepengine.cli import main
from sweepengine.engine import simulate
from sweepengine.grid import batch_kwargs, cell_seeds
from sweepengine.outcomes import lam_min_counts
from sweepengine.search import CellState, bracket, parse_search, plan_round, run_search
from sweepengine.specs import CollisionBatch
from sweepengine.store import read_search_rounds

SEARCH = """\
name = "search-test"
[grid]
theta = [0.1]
C = [1.1111111111111112]
l = [0.75]
alpha = [1.0]
N = [10]

[search]
lam = {low = 0.1, high = 3.0, rel_tol = 0.1}
replicas = 4
theory_seed = false

[fixed]
beta = 5.0
D = 25.0
T = 100.0
dt = 0.02
save_interval = 1.0

[run]
device = "cpu"
"""
DENSE_LAM = np.geomspace(0.1, 3.0, 48)


def quiet(_: str) -> None:
    pass


def dense_mills(spec) -> np.ndarray:
    """The same cell on a dense lam grid, replica r with the search's seed for r at every lam:
    mills [lam, replica] bool by the analysis' rule (outcomes.lam_min_counts; every run counted)."""
    base = spec.base
    R = spec.replicas
    flat = np.tile(np.arange(R), len(DENSE_LAM))  # grid index: theta, lam, C, l, alpha, N all 0; seed r
    kwargs = batch_kwargs(base, flat, cell_seeds(base).reshape(-1)[flat])
    lam = np.repeat(DENSE_LAM, R)
    r = simulate(CollisionBatch(**kwargs | {"lam_a": lam, "lam_b": lam}))
    outcome = classify(r.features, r.times).reshape(len(DENSE_LAM), R)
    assert not (outcome == Outcome.DIVERGED).any()
    mills, counted = lam_min_counts(outcome)
    assert counted.all()
    return mills


def test_search_finds_the_dense_grid_lam_min_from_5x_fewer_collisions(tmp_path):
    spec = parse_search(SEARCH)
    report = run_search(spec, tmp_path / "s.zarr", classify, log=quiet)
    assert report.status.ravel()[0] == "converged"
    lo, hi = float(report.lam_lo.ravel()[0]), float(report.lam_hi.ravel()[0])
    assert (hi - lo) / np.sqrt(lo * hi) <= spec.rel_tol
    captured = dense_mills(spec)  # replicas that mill, per lam
    f = captured.mean(1)
    j = int(np.flatnonzero(f >= 0.5)[0])
    assert j > 0, "the dense grid must scatter at its low end"
    dense_lo, dense_hi = DENSE_LAM[j - 1], DENSE_LAM[j]
    step = DENSE_LAM[1] / DENSE_LAM[0]
    # A replica's outcome need not be monotonic in lam near the threshold (one that mills at
    # lam may not at 1.07 lam), so the dense fraction can cross 1/2 more than once and the search
    # finds one of those crossings: its interval holds one of the dense grid's to a grid step ...
    up = np.flatnonzero((f[:-1] < 0.5) & (f[1:] >= 0.5))
    assert any(DENSE_LAM[u] <= hi * step and lo / step <= DENSE_LAM[u + 1] for u in up), (DENSE_LAM[up], lo, hi)
    # ... and the dense lam_min (the first crossing's midpoint) is the search's to within a grid step
    assert lo / step <= np.sqrt(dense_lo * dense_hi) <= hi * step
    # the replica CI holds every replica's own first capture on the dense grid (to a grid step)
    ci_lo, ci_hi = float(report.ci_lo.ravel()[0]), float(report.ci_hi.ravel()[0])
    first = DENSE_LAM[np.argmax(captured, axis=0)]
    assert report.ci_level == 1 - 2.0 ** (1 - spec.replicas)
    assert ci_lo <= lo <= hi <= ci_hi and np.all((ci_lo < first) & (first <= ci_hi * step)), (ci_lo, ci_hi, first)
    dense_collisions = DENSE_LAM.size * spec.replicas
    assert report.collisions * 5 <= dense_collisions, (report.collisions, dense_collisions)
    # every collision is stored with its lam, round and outcome
    rounds = read_search_rounds(tmp_path / "s.zarr")
    assert sum(ds.sizes["run"] for ds in rounds) == report.collisions
    assert [ds.attrs["round"] for ds in rounds] == list(range(report.rounds))
    assert all(np.all(ds["round"].values == k) for k, ds in enumerate(rounds))
    assert set(np.concatenate([ds["outcome"].values for ds in rounds])) <= {int(o) for o in Outcome}
    np.testing.assert_array_equal(
        np.concatenate([ds["outcome"].values for ds in rounds]),
        np.concatenate([classify(ds["series"].values, ds["time"].values) for ds in rounds]),
    )


@pytest.mark.parametrize("outcome, status", [(Outcome.SCATTER, "scatters_at_high"), (Outcome.MILL, "captures_at_low")])
def test_cells_without_a_crossing_are_reported_not_clipped(tmp_path, outcome, status):
    spec = parse_search(SEARCH.replace("T = 100.0", "T = 2.0"))

    def always(series, times, **context):
        return np.full(series.shape[0], outcome, dtype=np.int8)

    report = run_search(spec, tmp_path / "s.zarr", always, log=quiet)
    assert report.status.ravel()[0] == status
    assert np.all(np.isnan(report.lam_min))  # no lam_min at the range's end
    # round 0 runs the interior point only; the end on the crossing's side is run (not assumed)
    # in round 1 beside the next interior point, and the cell closes there
    assert report.rounds == 2 and report.collisions == 3 * spec.replicas
    end = spec.high if outcome == Outcome.SCATTER else spec.low
    lam = [sorted(set(ds["lam"].values)) for ds in read_search_rounds(tmp_path / "s.zarr")]
    assert end not in lam[0] and end in lam[1]


def test_search_resumes_after_a_kill_at_round_granularity(tmp_path):
    spec = parse_search(SEARCH)
    whole = run_search(spec, tmp_path / "whole.zarr", classify, log=quiet)
    part = tmp_path / "part.zarr"
    run_search(spec, part, classify, max_new_rounds=2, log=quiet)
    # a kill during the next round's write leaves its staging folder (beside the store): replaced
    stray = part.parent / f".{part.name}.round-0002.creating"
    shutil.copytree(part / "rounds" / "0001", stray)
    resumed = run_search(spec, part, classify, log=quiet)
    assert not stray.exists()
    assert resumed.rounds == whole.rounds and resumed.collisions == whole.collisions
    np.testing.assert_array_equal(resumed.lam_lo, whole.lam_lo)
    np.testing.assert_array_equal(resumed.lam_hi, whole.lam_hi)
    a, b = read_search_rounds(part), read_search_rounds(tmp_path / "whole.zarr")
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x["series"].values, y["series"].values)
        np.testing.assert_array_equal(x["lam"].values, y["lam"].values)


def test_canonical_text_parses_back_to_the_same_search():
    spec = parse_search(SEARCH)
    again = parse_search(spec.canonical)
    assert again.campaign_hash == spec.campaign_hash
    assert (again.low, again.high, again.rel_tol, again.replicas) == (0.1, 3.0, 0.1, 4)


def tree_digest(path: Path) -> dict[str, str]:
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest() for p in path.rglob("*") if p.is_file()
    }


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("search")
    good = folder / "good.toml"
    good.write_text(SEARCH.replace("T = 100.0", "T = 2.0"))
    store = folder / "s.zarr"
    assert main(["run", str(good), "--store", str(store)]) == 0
    return folder, store


BAD = {
    "low >= high": ("lam = {low = 0.1, high = 3.0,", "lam = {low = 3.0, high = 3.0,", "[search].lam: low = 3.0"),
    "rel_tol 0": ("rel_tol = 0.1}", "rel_tol = 0.0}", "[search].lam.rel_tol: must be in (0, 0.5)"),
    "rel_tol 0.5": ("rel_tol = 0.1}", "rel_tol = 0.5}", "[search].lam.rel_tol: must be in (0, 0.5)"),
    "lam grid and search": ("N = [10]", "N = [10]\nlam = [0.5, 1.0]", "[grid].lam: a campaign has a lam grid or"),
    "no replicas": ("replicas = 4\n", "", "[search].replicas: missing"),
    "unknown key": ("replicas = 4", "replicas = 4\ntolerance = 0.1", "[search].tolerance: unknown key"),
    "unknown lam key": ("rel_tol = 0.1}", "rel_tol = 0.1, step = 2}", "[search].lam.step: unknown key"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_search_input_is_one_line_exit_2_and_changes_nothing_stored(stored, case, capsys):
    folder, store = stored
    old, new, message = BAD[case]
    text = SEARCH.replace("T = 100.0", "T = 2.0")
    assert old in text
    bad = folder / "bad.toml"
    bad.write_text(text.replace(old, new))
    before = tree_digest(store)
    capsys.readouterr()
    for target in (store, folder / "absent.zarr"):
        assert main(["run", str(bad), "--store", str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err
    assert tree_digest(store) == before
    assert not (folder / "absent.zarr").exists()


def test_analyze_shows_lam_min_per_cell(stored, capsys):
    _, store = stored
    capsys.readouterr()
    assert main(["analyze", str(store)]) == 0
    out = capsys.readouterr().out
    assert "theta=0.1" in out and "collisions in" in out


@pytest.mark.parametrize("k", [1, 3, 7])
@pytest.mark.parametrize("lam_star", [0.13, 0.9, 2.7])
def test_k_section_brackets_a_sharp_threshold_to_rel_tol(k, lam_star):
    """The bracket logic alone (no engine): f(lam) = [lam >= lam_star] for every replica."""
    spec = parse_search(SEARCH.replace("rel_tol = 0.1", "rel_tol = 0.01"))
    states = [CellState()]
    rounds = 0
    while plan := plan_round(spec, states, k, None):
        for _, lam in plan:
            for _ in range(spec.replicas):
                states[0].add(lam, lam >= lam_star, True)
        rounds += 1
    status, lo, hi, _ = bracket(states[0], spec)
    assert status == "converged" and lo < lam_star <= hi
    assert (hi - lo) / np.sqrt(lo * hi) <= spec.rel_tol
    # each round shrinks log(hi/lo) by k + 1: ln(30) / ln(1.01) = 342 -> rounds = ceil(log_{k+1} 342)
    assert rounds == int(np.ceil(np.log(np.log(30) / np.log1p(0.01)) / np.log(k + 1)))


@pytest.mark.parametrize("band", [True, False], ids=["bound-band", "no-band"])
def test_a_bound_band_below_the_mill_crossing_is_flagged_at_the_lower_end(band):
    """The Fig.-4 cell at theta = 0.5 (bench/README.md): captured from lam = 0.086 up, but bound and
    unsettled in [0.093, 0.1), mills on both sides. A k = 2 section seeded at [0.0742, 0.1484] (as
    the GPU search of that cell ran) steps over the first crossing; the report says its lower end
    is mostly bound. Without the band (those
    replicas scatter) it says nothing."""
    import xarray as xr

    from sweepengine.search import search_result
    from sweepengine.search_text import format_report

    def outcome(lam: float) -> int:
        if lam < 0.086 or (not band and lam < 0.1):
            return int(Outcome.SCATTER)
        return int(Outcome.BOUND if 0.093 <= lam < 0.1 else Outcome.MILL)

    spec = parse_search(
        SEARCH.replace("low = 0.1, high = 3.0, rel_tol = 0.1", "low = 0.01, high = 1.0, rel_tol = 0.01")
    )
    states, rounds = [CellState()], []
    while plan := plan_round(spec, states, 2, lambda c: 0.0742):
        lam = np.repeat([x for _, x in plan], spec.replicas)
        codes = np.array([outcome(x) for x in lam], dtype=np.int8)
        rounds.append(
            xr.Dataset({"cell": ("run", np.zeros(lam.size, int)), "lam": ("run", lam), "outcome": ("run", codes)})
        )
        for x, o in zip(lam, codes, strict=True):
            states[0].add(x, o == Outcome.MILL, True, o == Outcome.BOUND)
    report = search_result(spec, rounds)
    lo, hi = report.lam_lo.ravel()[0], report.lam_hi.ravel()[0]
    assert report.status.ravel()[0] == "converged" and lo < 0.1 <= hi  # the second crossing
    assert bool(report.bound_at_lo.ravel()[0]) == band
    assert ("capture may set in lower" in format_report(spec, report)) == band


def test_round_limit_reports_the_open_bracket(tmp_path):
    spec = parse_search(SEARCH.replace("T = 100.0", "T = 60.0").replace("replicas = 4", "replicas = 2\nmax_rounds = 2"))
    report = run_search(spec, tmp_path / "s.zarr", classify, log=quiet)
    assert report.rounds == 2 and report.status.ravel()[0] == "round_limit"
    lo, hi = report.lam_lo.ravel()[0], report.lam_hi.ravel()[0]
    assert lo < report.lam_min.ravel()[0] < hi and (hi - lo) / np.sqrt(lo * hi) > spec.rel_tol


def test_each_round_records_and_logs_where_its_time_went(tmp_path):
    """A round's store attributes hold the wall seconds of its phases (flock relaxation, the
    integration, the classification), the phases lie inside the round's own start and finish, and
    the round's log line names them with the store write."""
    from sweepengine.store import read_search_rounds

    spec = parse_search(SEARCH.replace("T = 100.0", "T = 60.0").replace("replicas = 4", "replicas = 2\nmax_rounds = 1"))
    lines: list[str] = []
    run_search(spec, tmp_path / "s.zarr", classify, log=lines.append)
    (attrs,) = [r.attrs for r in read_search_rounds(tmp_path / "s.zarr", ["cell"])]
    phases = [attrs[f"{name}_seconds"] for name in ("flocks", "integrate", "classify")]
    assert all(t > 0 for t in phases)
    assert sum(phases) <= attrs["finished"] - attrs["started"] + 1e-3
    (line,) = [s for s in lines if s.startswith("round 0:")]
    assert "flocks" in line and "integrate" in line and "classify" in line and "store" in line


def test_round_writer_stores_in_order_off_the_main_thread_and_raises_a_failed_write(tmp_path):
    """``store.RoundWriter`` (run_search writes round r while round r + 1 integrates): each
    round lands whole, in order, on the writer thread, which reports its seconds; a write that
    fails (here: a round index already stored) raises when the loop next waits, and leaves the
    stored round as it was."""
    import threading

    from sweepengine.search import store_attrs
    from sweepengine.store import RoundWriter, StoreError, create_search_store

    spec = parse_search(SEARCH)
    store = tmp_path / "w.zarr"
    create_search_store(store, store_attrs(spec, "cpu"))
    rng = np.random.default_rng(3)
    data = [{"cell": (("collision",), np.full(5, r)), "lam": (("collision",), rng.random(5))} for r in range(3)]
    done: list[tuple[int, float, str]] = []
    with RoundWriter(store) as writer:
        for r in range(3):
            writer.submit(r, data[r], {"round": r}, lambda t, r=r: done.append((r, t, threading.current_thread().name)))
    assert [d[0] for d in done] == [0, 1, 2] and all(t > 0 for _, t, _ in done)
    assert all(name.startswith("sweepengine-store") for *_, name in done)
    stored = read_search_rounds(store)
    assert [ds.attrs["round"] for ds in stored] == [0, 1, 2]
    for ds, d in zip(stored, data, strict=True):
        np.testing.assert_array_equal(ds["lam"].values, d["lam"][1])
    with pytest.raises(StoreError, match="round 1 is already stored"):
        with RoundWriter(store) as writer:
            writer.submit(1, data[0], {"round": 9}, lambda t: None)
    again = read_search_rounds(store)
    assert again[1].attrs["round"] == 1
    np.testing.assert_array_equal(again[1]["lam"].values, data[1]["lam"][1])


def test_the_fig4_search_campaign_parses_and_seeds_from_theory():
    from sweepengine.analysis.theory import symmetric_threshold
    from sweepengine.search import load_search, theory_seeds

    spec = load_search(Path(__file__).parent.parent / "campaigns" / "fig4_search.toml")
    assert spec.n_cells == 64 and spec.replicas == 4 and spec.rel_tol == 0.01
    lam_th = theory_seeds(spec, symmetric_threshold)(0)
    assert spec.low < lam_th < spec.high  # docs/physics.md §4: about 0.07 for N = 100
    # its CPU-sized stand-in: the same cell at N = 10, with the theory's seed inside its bracket too
    small = load_search(Path(__file__).parent.parent / "campaigns" / "cpu" / "fig4_search.toml")
    assert small.base.device == "cpu" and small.n_cells == 4
    assert small.low < theory_seeds(small, symmetric_threshold)(0) < small.high


def test_search_killed_with_sigkill_resumes_to_the_uninterrupted_result(tmp_path):
    """``sweepengine run`` in a subprocess, SIGKILLed once its first round is stored, then rerun."""
    import os
    import signal
    import subprocess
    import sys
    import time

    text = SEARCH
    campaign = tmp_path / "search.toml"
    campaign.write_text(text)
    whole = run_search(parse_search(text, source=str(campaign)), tmp_path / "whole.zarr", classify, log=quiet)
    store = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "sweepengine", "run", str(campaign), "--store", str(store)]
    env = os.environ | {"PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (store / "rounds" / "0000").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    stored = len(read_search_rounds(store))
    assert 1 <= stored < whole.rounds, "killed after its first round and before its last"
    assert main(["run", str(campaign), "--store", str(store)]) == 0
    rounds, reference = read_search_rounds(store), read_search_rounds(tmp_path / "whole.zarr")
    assert len(rounds) == len(reference)
    for x, y in zip(rounds, reference, strict=True):
        for name in ("cell", "lam", "replica", "seed", "outcome", "series"):
            np.testing.assert_array_equal(x[name].values, y[name].values, err_msg=name)


def test_resident_systems_follow_threads_registers_and_blocks_per_sm():
    """The occupancy arithmetic by hand (sm_90: 2048 threads, 65536 registers, 32 blocks per SM)."""
    from sweepengine.kernels.launch import cuda_launch_shape, resident_systems

    assert cuda_launch_shape(40) == (4, 160) and cuda_launch_shape(20) == (8, 160)
    # M = 200: 1 in 224 threads has 11 % idle lanes; 2 in 416 has 4 %, and 416 x 64 = 26624
    # registers per block -> 2 blocks (registers), 800 agents per SM, as 4 blocks of 224 x 64 = 14336
    assert cuda_launch_shape(200) == (2, 416) and resident_systems(200, 132, 64) == 132 * 2 * 2
    # 72 registers: 32 x 72 = 2304 per warp (a multiple of 256), 13 warps = 29952 -> still 2 blocks
    assert cuda_launch_shape(200, 72) == (2, 416) and resident_systems(200, 132, 72) == 132 * 2 * 2
    # 96 registers: 416 threads -> 1 block (400 agents per SM), 224 -> 3 (600): the smaller block stays
    assert cuda_launch_shape(200, 96) == (1, 224) and resident_systems(200, 132, 96) == 132 * 3
    # M = 100: 5 in 512 threads at 64 registers (2 blocks, 1000 agents per SM, 2 % idle lanes);
    # at 72 registers one 512-thread block fits (500 agents), so 4 in 416 (2 blocks, 800 agents)
    assert cuda_launch_shape(100) == (5, 512) and cuda_launch_shape(100, 72) == (4, 416)
    # M = 40: 4 systems in 160 threads; 160 x 64 = 10240 registers -> 6 blocks of 4 systems
    assert resident_systems(40, 132, 64) == 132 * 6 * 4
    # M = 4: 8 systems per 32-thread block; the 32-block limit binds (2048 / 32 = 64 by threads)
    assert cuda_launch_shape(4) == (8, 32) and resident_systems(4, 1, 32) == 32 * 8


def test_a_cuda_round_fills_the_resident_systems_once(monkeypatch):
    """k per round: as many lam per cell as fit the device's resident systems in one wave."""
    import sweepengine.search as search

    spec = parse_search(SEARCH.replace("N = [10]", "N = [100]").replace("rel_tol = 0.1", "rel_tol = 0.01"))
    monkeypatch.setattr(search, "sm_count", lambda device: 132)
    cells = 64 * spec.replicas  # 64 open cells of 4 replicas: 256 systems per lam value
    assert search.choose_points(spec, "cuda:0", cells, widest=2.0) == 528 // 256
    assert search.choose_points(spec, "cuda:0", 4 * spec.replicas, widest=2.0) == 15  # few cells: capped
    assert search.choose_points(spec, "cuda:0", 4 * spec.replicas, widest=1.03) == 2  # what 1 % still needs
    assert search.choose_points(spec, "cpu", cells, widest=2.0) == 1


def test_the_search_plan_brackets_a_sharp_threshold_in_every_cell(tmp_path):
    """bench/search_plan.py replays the planner against thresholds lam_true per cell (replicas that
    agree): every cell converges to a bracket lo < lam_true <= hi of width <= rel_tol, and the
    collisions it counts are the rounds' points x replicas."""
    import json
    import subprocess
    import sys

    rng = np.random.default_rng(1)
    lam_true = rng.uniform(0.06, 0.5, 64)  # inside the fig4 search's range [0.01, 1], some outside [th, 2 th]
    step = 1.001
    dense = {
        "dense_lam_min_interval": [[x / step, x * step] for x in lam_true],
        "collisions_dense": 16384,
        "dense_no_early_exit_seconds": 62.0,
    }
    (tmp_path / "dense.json").write_text(json.dumps(dense))
    repo = Path(__file__).resolve().parent.parent
    cmd = [sys.executable, "bench/search_plan.py", str(tmp_path / "dense.json"), "--out", str(tmp_path / "p.json")]
    r = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "p.json").read_text())
    assert out["status"] == {"converged": 64}
    truth = np.array(out["lam_true"])
    lo, hi = np.array(out["brackets"]).T
    assert np.all((lo < truth) & (truth <= hi)) and np.all((hi - lo) / np.sqrt(lo * hi) <= 0.01)
    rounds = out["rounds"]
    assert out["collisions"] == sum(x["collisions"] for x in rounds) and all(x["collisions"] % 4 == 0 for x in rounds)
    assert out["waves"] == sum(-(-x["collisions"] // 528) for x in rounds)
    assert rounds[0]["k"] == 528 // 256 and out["fixed_k"]["1"]["collisions"] < out["fixed_k"]["8"]["collisions"]


def test_a_search_classifies_with_the_flocks_it_relaxed_and_leaves_unrelaxed_cells_out(tmp_path):
    """Each round's outcome is the analysis classifier's with the collisions' own flock radii and
    relaxation residuals (stored beside them). With the relaxation cut to 5 iterations every flock
    keeps a residual far above tolerance: every replica is UNRELAXED, so the cell has no mill
    fraction at any lam and ends 'unrelaxed' after one round, with no lam_min (not 'scatters_at_high')."""
    for name, iterations in (("relaxed", 3000), ("cut", 5)):
        text = SEARCH.replace("T = 100.0", f"T = 100.0\nrelax_iterations = {iterations}")
        report = run_search(parse_search(text), tmp_path / f"{name}.zarr", classify, log=quiet)
        rounds = read_search_rounds(tmp_path / f"{name}.zarr", ("outcome", "relax_residual", "flock_radius", "series"))
        for ds in rounds:
            again = classify(
                ds["series"].values, ds["time"].values,
                flock_radius=ds["flock_radius"].values, relax_residual=ds["relax_residual"].values,
            )  # fmt: skip
            np.testing.assert_array_equal(ds["outcome"].values, again)
        residual = np.concatenate([ds["relax_residual"].values for ds in rounds])
        outcomes = np.concatenate([ds["outcome"].values for ds in rounds])
        if name == "relaxed":
            assert residual.max() < 1e-3 and not np.any(outcomes == Outcome.UNRELAXED)
            assert report.status.ravel()[0] == "converged" and np.isfinite(report.lam_min).all()
        else:
            assert residual.min() > 1e-3 and np.all(outcomes == Outcome.UNRELAXED)
            assert report.status.ravel()[0] == "unrelaxed" and report.rounds == 1
            assert np.isnan(report.lam_min).all()
            from sweepengine.analysis import search_pipeline

            text = search_pipeline.run(tmp_path / f"{name}.zarr")
            assert "not determined: no replica's flocks relaxed (unrelaxed" in text
            assert "cells without a crossing in [0.1, 3]: 0" in text
            assert "cells left out, no replica's flocks relaxed: 1 (NaN)" in text


def test_a_round_leaves_its_lanes_to_the_engine(monkeypatch):
    """A round's batch asks for lanes=None (the engine chooses for the round's size,
    kernels/launch.py); the stored collisions are what the engine returned for that batch."""
    import sweepengine.engine as engine
    from sweepengine import search

    spec = parse_search(SEARCH.replace("T = 100.0", "T = 2.0"))
    seen = []
    real = engine.simulate

    def spy(batch, **kw):
        seen.append(batch.lanes)
        return real(batch, **kw)

    monkeypatch.setattr(engine, "simulate", spy)
    plan = [(0, 0.2), (0, 0.3)]
    out = search.run_round(spec, plan, 0, lambda series, times, **kw: np.zeros(series.shape[0], np.int8))
    assert seen == [None]
    assert out["data"]["lam"][1].tolist() == [0.2] * spec.replicas + [0.3] * spec.replicas
