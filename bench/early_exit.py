"""Time early exit (docs/search.md): the same collisions with and without it, and a lam_min search.

    python bench/early_exit.py cpu --out bench/results/early-exit-cpu.json          # CPU batch
    python bench/early_exit.py cpu-capture --repeats 1 --out bench/results/early-exit-cpu-capture.json
    python bench/early_exit.py fig4 --device cuda:0 --out bench/results/early-exit-h100.json

``cpu``: one engine batch (``engine.simulate``, no store) of scatter-heavy collisions sized for a
CPU (N = 20 per swarm, 8 angles x 4 couplings, T = 400, dt = 0.02), run with early_exit off and
on after a compile warm-up; records both wall times, the speed-up, outcomes of both runs, how
many systems exited, when and how (``exit_kind``). ``cpu-capture``: the same at lam in [0.6, 4]
(above the N = 20 threshold), where the swarms mill or merge into one flock: only merged flocks
can exit there.

``fig4`` (for the GPU): ``campaigns/fig4_timing.toml`` (64 theta x 64 lam x 4 seeds, N = 100,
T = 400, stored) end to end through ``runner.run_campaign`` into fresh stores, dense with
early_exit off and on, then the lam_min(theta) search over the same cell (``[search]``, rel_tol
1 %, 4 replicas, ``sweepengine.search``) unless ``--no-search``; kernel compilation is done
before the clock starts. ``--smoke`` shrinks everything (N = 10, 4 x 4 x 1, lam up to 3, T = 100) to check the
script on a CPU. The JSON holds every wall time, the outcome agreement of the two dense runs,
the search's collision count and its lam_min per theta, and the environment.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sweepengine.bench import environment
from sweepengine.campaign import parse_campaign
from sweepengine.outcomes import Outcome, lam_min_counts

REPO = Path(__file__).resolve().parent.parent  # campaigns/ (the package itself comes installed)

PAPER = dict(alpha_a=1.0, alpha_b=1.0, beta=5.0, C=10 / 9, l=0.75, D=25.0)


#: the engine variants timed side by side (``--variants``): key suffix -> (two-exponential pair
#: force, CUDA launch shape override: systems of shape[0] agents, shape[1] per shape[2]-thread
#: block). "" is the engine of the earlier records (bench/README.md): two exponentials, one N = 100
#: system per 224-thread block; "_ratio" the engine as `sweepengine run` runs it now at l = 0.75
#: (the exponent-ratio pair force, kernels/options.py, and the default launch shape,
#: kernels/launch.py: two N = 100 systems per 416-thread block since 2026-12-23); "_ratio_b224"
#: the ratio form at the earlier shape. (A "_ratio_compact" variant, compaction of the live
#: systems between launches, was timed on 2026-12-15 and removed: it bought nothing; the variant
#: "_ratio_b416" of 2026-12-23 is "_ratio" now.) "_ratio_noskip" is "_ratio" with every pair
#: integrated until the exit (``exit.SKIP_OUT_OF_RANGE`` off: the engine before out-of-range
#: swarms left their cross-swarm pairs out, 2026-12-23). "_ratio_l1" is "_ratio" with one lane per
#: agent in every batch, "_ratio_l2" with two in every batch. (A "_ratio_auto" variant, the
#: search's rounds at ``launch.lanes_per_agent`` while rounds ran one lane, timed on 2026-12-24
#: under the two-wave rule since dropped, is "_ratio" now that rounds take the engine's choice.)
#: "_tiles" is "_ratio" with pair_loop "tiles" in every block-loop batch (Newton's third law in warp
#: tiles, kernels/tiles.py), "_tiles72" the same at 72 registers a thread (a W = 7 block of 224
#: threads keeps four blocks an SM up to 72). (Variants "_ratio_one" and "_tiles_one", timed on
#: 2026-12-24 at 14:53, were "_ratio" and "_tiles" with every batch in one launch while one-wave
#: batches were rebalanced over four; rebalancing bought nothing and is gone, so they are "_ratio"
#: and "_tiles" now.) The fourth field forces the lanes per agent of every batch (None: the
#: engine's choice), the fifth the pair loop (None: the campaign's), a sixth where given the
#: register cap (None: the build's, kernels/collide.py ``CUDA_MAX_REGISTERS``).
VARIANTS = {
    "": (True, (200, 1, 224), True, 1, None),
    "_ratio": (False, None, True, None, None),
    "_ratio_b224": (False, (200, 1, 224), True, 1, None),
    "_ratio_noskip": (False, None, False, None, None),
    "_ratio_l1": (False, None, True, 1, None),
    "_ratio_l2": (False, None, True, 2, None),
    "_tiles": (False, None, True, None, "tiles"),
    "_tiles72": (False, None, True, None, "tiles", 72),
}
VARIANT_NAMES = {"prior": "", "ratio": "_ratio", "ratio_b224": "_ratio_b224", "ratio_noskip": "_ratio_noskip",
                 "ratio_l1": "_ratio_l1", "ratio_l2": "_ratio_l2", "tiles": "_tiles",
                 "tiles72": "_tiles72"}  # fmt: skip


@contextlib.contextmanager
def engine_as(
    two_exponentials: bool = False,
    shape: tuple[int, int, int] | None = None,
    skip: bool = True,
    lanes: int | None = None,
    pair_loop: str | None = None,
    registers: int | None = None,
):
    """The engine with the two-exponential pair force for every system (its ratio lookup patched
    to find none), and/or, for systems of shape[0] agents, the CUDA launch shape (shape[1]
    systems per shape[2]-thread block), and/or (``skip`` False) every pair integrated until a
    system exits, and/or ``lanes`` lanes per agent in every batch, and/or ``pair_loop`` instead of
    "all" in every block-loop batch, and/or ``registers`` per thread as those launches' cap.
    Benchmark switches only."""
    from sweepengine import engine
    from sweepengine.kernels import collide
    from sweepengine.kernels import exit as exit_rules

    integrate = collide.integrate
    if lanes is not None or pair_loop is not None or registers is not None:

        def forced(*args, **kw):  # every block-loop launch of the engine, whatever its batch asks
            if kw.get("pair_loop", "all") == "all":
                if pair_loop is not None:
                    kw["pair_loop"] = pair_loop
                if lanes is not None:
                    kw["lanes"] = lanes
                if registers is not None:
                    kw["max_registers"] = registers
            return integrate(*args, **kw)

        collide.integrate = forced

    skipping = exit_rules.SKIP_OUT_OF_RANGE
    exit_rules.SKIP_OUT_OF_RANGE = skip
    found = engine.exponent_ratio
    launch = None
    if shape is not None:
        from sweepengine.kernels import launch

        default = launch.cuda_launch_shape
        launch.cuda_launch_shape = lambda M, registers=64: shape[1:] if M == shape[0] else default(M, registers)
    if two_exponentials:
        engine.exponent_ratio = lambda l: None  # noqa: E731, E741
    try:
        yield
    finally:
        engine.exponent_ratio = found
        exit_rules.SKIP_OUT_OF_RANGE = skipping
        collide.integrate = integrate
        if launch is not None:
            launch.cuda_launch_shape = default


def warm_up(
    device: str, N: int, fast_math: bool = False, pair_loop: str = "all", tags: tuple[str, ...] = ("_ratio",)
) -> float:
    """Compile the relax and integrate kernels that the engine variants ``tags`` run, for N-agent
    swarms (one tiny collision each, early exit off and on). A variant that leaves the lanes per
    agent to the engine is warmed at one and two: a full batch takes one, a small round (and this
    one collision) two."""
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    t0 = time.time()
    builds = []
    for tag in dict.fromkeys(tags):
        two, shape, skip, lanes, loop, *cap = VARIANTS[tag]
        builds += [(two, shape, skip, k, loop, *cap) for k in ((1, 2) if lanes is None and loop is None else (lanes,))]
    for ee, build in itertools.product((False, True), builds):
        kw = PAPER | dict(lam_a=0.1, lam_b=0.1, theta=0.1, seed=0, early_exit=ee, fast_math=fast_math,
                          pair_loop=pair_loop)  # fmt: skip
        with engine_as(*build):
            simulate(CollisionBatch(n_a=N, n_b=N, T=0.04, dt=0.02, save_interval=0.02, device=device, **kw))
    return time.time() - t0


#: lam ranges of the CPU batches at N = 20 (lam_min ~ 0.35-0.5): the scatter side, and the capture side
CPU_LAM = {"cpu": (0.02, 0.4), "cpu-capture": (0.6, 4.0)}


def cpu_batch(device: str, repeats: int = 2, lam_range: tuple[float, float] = CPU_LAM["cpu"]) -> dict:
    from sweepengine.analysis.classify import Outcome, classify
    from sweepengine.engine import simulate
    from sweepengine.kernels.exit import EXIT_KINDS
    from sweepengine.specs import CollisionBatch

    N = 20
    theta, lam = np.meshgrid(np.linspace(0.0, 0.6, 8), np.geomspace(*lam_range, 4), indexing="ij")
    kw = PAPER | dict(n_a=N, n_b=N, lam_a=lam.ravel(), lam_b=lam.ravel(), theta=theta.ravel())
    kw |= dict(seed=np.arange(theta.size) + 1, T=400.0, dt=0.02, save_interval=1.0, device=device)
    compile_s = warm_up(device, N)
    out: dict = {"systems": int(theta.size), "N": N, "T": 400.0, "dt": 0.02, "compile_seconds": compile_s}
    out["repeats"] = repeats
    outcomes = {}
    walls: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(repeats):  # interleaved, so that a change in the host's load hits both alike
        for ee in (False, True):
            t0 = time.perf_counter()
            r = simulate(CollisionBatch(**kw, early_exit=ee))
            walls[ee].append(time.perf_counter() - t0)
            outcomes[ee] = classify(r.features, r.times, flock_radius=r.flock_radius, relax_residual=r.relax_residual)
            if ee:
                exit_time, exit_kind = r.exit_time, r.exit_kind
    for ee in (False, True):
        key = "early_exit" if ee else "no_early_exit"
        out[f"{key}_seconds"] = min(walls[ee])
        out[f"{key}_seconds_all"] = walls[ee]
        out[f"{key}_outcomes"] = {o.name.lower(): int((outcomes[ee] == o).sum()) for o in Outcome}
    t_exit = exit_time[np.isfinite(exit_time)]
    out["exited"] = int(t_exit.size)
    out["exit_kinds"] = {name: int((exit_kind == k).sum()) for k, name in EXIT_KINDS.items()}
    out["mean_exit_time"] = float(t_exit.mean()) if t_exit.size else None
    out["exit_time"] = [None if not np.isfinite(t) else float(t) for t in exit_time]
    out["theta"], out["lam"] = theta.ravel().tolist(), lam.ravel().tolist()
    # integrated fraction of the batch's steps (every system costs the same per step)
    out["integrated_fraction"] = float(np.where(np.isfinite(exit_time), exit_time, 400.0).mean() / 400.0)
    out["speedup"] = out["no_early_exit_seconds"] / out["early_exit_seconds"]
    out["outcomes_agree"] = bool(np.array_equal(outcomes[False], outcomes[True]))
    return out


def fig4_text(smoke: bool, device: str, early_exit: bool, fast_math: bool = False, pair_loop: str = "all") -> str:
    text = (REPO / "campaigns" / "fig4_timing.toml").read_text()
    text = re.sub(r'device = "[^"]*"', f'device = "{device}"', text)
    if fast_math:
        text = text.replace("[run]\n", "[run]\nfast_math = true\n")
    if pair_loop != "all":
        text = text.replace("[run]\n", f'[run]\npair_loop = "{pair_loop}"\n')
    if smoke:
        text = text.replace("num = 64", "num = 4").replace("N = [100]", "N = [10]").replace("seeds = 4", "seeds = 1")
        text = text.replace("T = 400.0", "T = 100.0").replace("stop = 1.0, num = 4", "stop = 3.0, num = 4")
    if not early_exit:
        text = text.replace("[run]", "[run]\nearly_exit = false")
    return text


def search_text(dense: str, rel_tol: float, replicas: int, points: int | None = None) -> str:
    """The dense campaign with its lam axis replaced by a search over the same range (``points``:
    its points_per_round, k; None: chosen for the device)."""
    text = re.sub(r"^lam = .*$", "", dense, flags=re.M)
    text = re.sub(r"^seeds = .*$", "", text, flags=re.M)
    low, high = re.search(r"lam = \{start = ([\d.e-]+), stop = ([\d.e-]+)", dense).groups()
    k = "" if points is None else f"points_per_round = {points}\n"
    return text + f"\n[search]\nlam = {{low = {low}, high = {high}, rel_tol = {rel_tol}}}\nreplicas = {replicas}\n{k}"


def fig4(
    device: str,
    smoke: bool,
    search: bool,
    keep: Path | None,
    fast_math: bool = False,
    pair_loop: str = "all",
    with_dense: bool = True,
    variants: tuple[str, ...] = ("prior", "ratio"),
    dense_variants: tuple[str, ...] = ("prior", "ratio"),
    baseline: bool = True,
    search_points: tuple[int, ...] = (),
    segment_seconds: tuple[float, ...] = (),
    systems_per_batch: tuple[int, ...] = (),
) -> dict:
    from sweepengine.analysis import pipeline
    from sweepengine.runner import run_campaign
    from sweepengine.scheduling import Pipelined
    from sweepengine.store import open_campaign

    work = Path(tempfile.mkdtemp(prefix="early-exit-")) if keep is None else keep
    N = 10 if smoke else 100
    # the runs: the baseline (no early exit; the earlier engine), then early exit in each variant
    tags = [VARIANT_NAMES[v] for v in variants] if fast_math else [""]  # no ratio form without fast math
    dense_tags = [VARIANT_NAMES[v] for v in dense_variants] if fast_math else [""]
    timed = ([""] if with_dense and baseline else []) + (dense_tags if with_dense else []) + (tags if search else [])
    if search_points or (with_dense and (segment_seconds or systems_per_batch)):
        timed.append("_ratio")
    out: dict = {"compile_seconds": warm_up(device, N, fast_math, pair_loop, tuple(timed) or ("_ratio",))}
    out |= {"smoke": smoke, "fast_math": fast_math, "pair_loop": pair_loop}
    fields = ("two_exponentials", "shape", "skip_out_of_range", "lanes", "pair_loop", "registers")
    out["variants"] = {tag or "_prior": dict(zip(fields, (*VARIANTS[tag], None)[:6], strict=True))
                       for tag in dict.fromkeys(tags + dense_tags)}  # fmt: skip
    out["variants_dense"] = [t or "_prior" for t in dense_tags]
    out["variants_search"] = [t or "_prior" for t in tags]
    # (early exit, tag, engine variant, segment seconds, systems per batch): the engine's segments
    # are ~1 s of wall time each (runner.run_campaign); ``segment_seconds`` adds the engine now at
    # other lengths, ``systems_per_batch`` with other engine batches than the campaign's 8192
    runs = [(False, "", "", 1.0, None)] if baseline else []
    runs += [(True, tag, tag, 1.0, None) for tag in dense_tags]
    runs += [(True, f"_ratio_seg{seg:g}", "_ratio", seg, None) for seg in segment_seconds]
    runs += [(True, f"_ratio_spb{n}", "_ratio", 1.0, n) for n in systems_per_batch]
    outcomes = {}
    for ee, tag, variant, seg, spb in runs if with_dense else ():
        text = fig4_text(smoke, device, ee, fast_math, pair_loop)
        if spb is not None:
            text = re.sub(r"^systems_per_batch = \d+", f"systems_per_batch = {spb}", text, flags=re.M)
        spec = parse_campaign(text, source="fig4_timing.toml")
        store = work / f"dense-{'on' if ee else 'off'}{tag}.zarr"
        shutil.rmtree(store, ignore_errors=True)
        t0 = time.perf_counter()
        # as bench/fig4_timing.py: the next batch computes while the driver writes the last
        with engine_as(*VARIANTS[variant]):
            lines: list[str] = []
            run_campaign(spec, store, scheduler=Pipelined(), progress=False, log=lines.append, segment_seconds=seg)
        key = ("dense_early_exit" if ee else "dense_no_early_exit") + tag
        out[f"{key}_seconds"] = time.perf_counter() - t0
        out[f"{key}_phases"] = [line.split(": ", 1)[1] for line in lines if "summed over its batches" in line]
        ds = open_campaign(store)
        # the store classified as `analyze` classifies it (the cells' flock radii and residuals included)
        outcomes[ee, tag] = pipeline.classify_dataset(ds)["outcome"].values
        if ee:
            t = ds.exit_time.values
            out["dense_exited_fraction" + tag] = float(np.isfinite(t).mean())
        if ee and tag == dense_tags[0]:
            from sweepengine.kernels.exit import EXIT_KINDS

            kind = ds.exit_kind.values
            out["dense_exit_kind_fraction"] = {name: float(np.mean(kind == k)) for k, name in EXIT_KINDS.items()}
            out["dense_outcome_fraction"] = {
                o.name: float(np.mean(outcomes[ee, tag] == o.value))
                for o in Outcome
                if np.any(outcomes[ee, tag] == o.value)
            }
            # the dense grid's own 1/2 crossing per theta: (lam below, lam at) the first mill fraction >= 1/2
            o = outcomes[ee, tag].reshape(ds.sizes["theta"], ds.sizes["lam"], -1)
            mills, counted = lam_min_counts(o)  # the analysis' and the search's rule
            f = (mills & counted).sum(-1) / np.maximum(counted.sum(-1), 1)
            lam = ds.lam.values
            out["dense_lam_min_interval"] = [
                [float(lam[j - 1]), float(lam[j])] if j > 0 else None
                for j in (int(np.argmax(row >= 0.5)) if (row >= 0.5).any() else 0 for row in f)
            ]
    if with_dense and baseline:
        base = outcomes[False, ""]
        out["collisions_dense"] = int(base.size)
        for tag in [tag for ee, tag, *_ in runs if ee]:
            # against the baseline (same arithmetic for ""; other round-off for "_ratio*", so near
            # the threshold some chaotic outcomes may differ, as between any two float32 arithmetics)
            out["dense_speedup" + tag] = out["dense_no_early_exit_seconds"] / out[f"dense_early_exit{tag}_seconds"]
            out["dense_outcomes_agree_fraction" + tag] = float(np.mean(base == outcomes[True, tag]))
    for tag in tags if search else ():
        with engine_as(*VARIANTS[tag]):
            out |= {k + tag: v for k, v in _search(smoke, device, fast_math, pair_loop, work / f"search{tag}").items()}
        if with_dense and baseline:
            out["search_fewer_collisions" + tag] = out["collisions_dense"] / max(out["search_collisions" + tag], 1)
    for k in search_points:  # the engine now, at a fixed k (points_per_round) instead of the device's
        tag = f"_ratio_k{k}"
        with engine_as(*VARIANTS["_ratio"]):
            found = _search(smoke, device, fast_math, pair_loop, work / f"search{tag}", k)
        out |= {key + tag: v for key, v in found.items()}
    if keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return out


def _search(smoke: bool, device: str, fast_math: bool, pair_loop: str, work: Path, points: int | None = None) -> dict:
    """The lam_min(theta) search over the Fig.-4 cell, as `sweepengine run` runs it; its keys."""
    out: dict = {}
    from sweepengine.analysis.classify import classify as classify_fn
    from sweepengine.analysis.theory import symmetric_threshold
    from sweepengine.search import load_search, run_search, theory_seeds

    dense = fig4_text(smoke, device, True, fast_math, pair_loop)
    text = search_text(dense, rel_tol=0.01, replicas=1 if smoke else 4, points=points)
    work.mkdir(parents=True, exist_ok=True)
    path = work / "search.toml"
    path.write_text(text)
    sspec = load_search(path)
    store = work / "search.zarr"
    shutil.rmtree(store, ignore_errors=True)
    rounds_log: list[list] = []
    t0 = time.perf_counter()
    # as `sweepengine run` runs it: round 0's brackets seeded from the constant-density theory
    seed = theory_seeds(sspec, symmetric_threshold)
    report = run_search(
        sspec, store, classify_fn, seed_bracket=seed, log=lambda s: rounds_log.append([time.perf_counter() - t0, s])
    )
    out["search_seconds"] = time.perf_counter() - t0
    out["search_theory_seed"] = True
    out["search_round_log"] = rounds_log  # [seconds since the start, the round's line]
    out["search_collisions"] = int(report.collisions)
    out["search_rounds"] = int(report.rounds)
    out["search_lam_min"] = [None if not np.isfinite(v) else float(v) for v in report.lam_min.ravel()]
    out["search_lam_min_interval"] = [
        [float(a), float(b)] for a, b in zip(report.lam_lo.ravel(), report.lam_hi.ravel(), strict=True)
    ]
    out["search_status"] = [str(x) for x in report.status.ravel()]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("cpu", "cpu-capture", "fig4"))
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--device", default="cpu")
    p.add_argument("--smoke", action="store_true", help="fig4: tiny sizes, to check the script on a CPU")
    p.add_argument("--no-search", action="store_true", help="fig4: dense runs only")
    p.add_argument("--no-dense", action="store_true", help="fig4: the search only (no baseline in this run)")
    p.add_argument("--no-baseline", action="store_true", help="fig4: the dense grid with early exit only")
    p.add_argument("--keep", type=Path, help="fig4: keep the stores in this folder")
    p.add_argument(
        "--fast-math", action="store_true", help="fig4: [run] fast_math = true (the 61.2 s baseline's build)"
    )
    p.add_argument("--pair-loop", default="all", help='fig4: [run] pair_loop ("serial": the CPU path)')
    for flag, what in (("--variants", "the search"), ("--dense-variants", "the dense grid (early exit on)")):
        p.add_argument(
            flag,
            nargs="+",
            choices=tuple(VARIANT_NAMES),
            default=["prior", "ratio"],
            help=f"fig4 with --fast-math: the engines {what} is timed with: prior (the earlier records' engine; "
            "also the baseline without early exit), ratio (the engine now: the exponent-ratio pair force, 2 N = 100 "
            "systems per 416-thread block), ratio_b224 (the ratio form, 1 system per 224-thread block), "
            "ratio_noskip (the engine now with every pair integrated until a system exits), tiles (ratio with "
            "pair_loop 'tiles': Newton's third law in warp tiles)",
        )
    p.add_argument("--search-k", type=int, nargs="+", default=[],
                   help="fig4: also the search (engine now) at these fixed k = points_per_round")  # fmt: skip
    p.add_argument("--segment-seconds", type=float, nargs="+", default=[],
                   help="fig4: also the dense grid (engine now) with launch segments of these lengths (s)")  # fmt: skip
    p.add_argument("--systems-per-batch", type=int, nargs="+", default=[],
                   help="fig4: also the dense grid (engine now) with engine batches of these sizes")  # fmt: skip
    p.add_argument("--repeats", type=int, default=2, help="cpu: interleaved off/on runs (the fastest of each counts)")
    args = p.parse_args(argv)
    env = environment(args.device)
    if args.what in CPU_LAM:
        result = cpu_batch(args.device, args.repeats, CPU_LAM[args.what])
    else:
        result = fig4(
            args.device, args.smoke, not args.no_search, args.keep, args.fast_math, args.pair_loop,
            not args.no_dense, tuple(args.variants), tuple(args.dense_variants), not args.no_baseline,
            tuple(args.search_k), tuple(args.segment_seconds), tuple(args.systems_per_batch),
        )  # fmt: skip
    record = {"benchmark": f"early_exit {args.what}", "device": args.device, **result, "environment": env}
    record["loadavg_after"] = environment(args.device)["loadavg"]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({k: v for k, v in record.items() if k != "environment"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
