"""Search campaigns: lam_min per cell by parallel k-section instead of a dense lam grid.

A search campaign is a grid campaign whose ``lam`` axis is replaced by a ``[search]`` table (lam =
{low, high, rel_tol}, replicas, and optionally max_rounds, points_per_round = k, theory_seed;
docs/search.md); every other axis, ``[fixed]`` and ``[run]`` are as in a grid campaign.
A cell is one point of the other axes; its mill fraction f(lam) is the fraction of its counted
replicas that mill (``outcomes.lam_min_counts``, the rule of the grid analysis: unrelaxed
replicas left out; scatter, flock, bound-but-unsettled and diverged count as not milling), and
lam_min is where f first reaches 1/2 from below. Each round runs, for every open cell, k lam
values x R replicas in one engine batch: k interior points log-spaced in the cell's bracket; the
new bracket is the pair of neighbouring evaluated lam around the first f >= 1/2. Round 0 does not
run its bracket's ends: an end is run in a later round only where every evaluated point lies on
one side of the crossing (``bracket``), so a final bracket's ends are always evaluated points.
A cell closes when (hi - lo) / sqrt(lo hi) <= rel_tol
(``converged``), when the whole range lies on one side (``captures_at_low`` /
``scatters_at_high``: reported, never clipped to the range), or at ``max_rounds`` (``round_limit``).
A cell none of whose replicas counts (all with unrelaxed flocks, which does not depend on lam) is
``unrelaxed``: no lam_min, and closed after its first round.
Brackets may be seeded by a ``seed_bracket`` callable (the CLI passes the constant-density theory
lower bound, analysis/theory.py): round 0's bracket is then [lam_th, 2 lam_th] within the range
(``first_bracket``), and a seed on the wrong side widens, past that end, to the range's end.
The seed is not stored: a resumed search is given it again and recomputes it.

Replica r of a cell has the same engine seed, so the same relaxed flocks, at every lam (common
random numbers: flock shapes do not depend on lam, docs/physics.md §2): f(lam) changes only where
a replica's outcome does, which makes the 1/2 crossing sharp with few replicas. The seeds are the
grid campaign's ``cell_seeds`` of the cell at its lam index 0.

Layering: this is core (no analysis import). The outcome comes from a ``classify(series, times,
flock_radius=, relax_residual=)`` callable (the CLI passes ``sweepengine.analysis.classify.classify``),
given each collision's relaxed flock radii and residuals as a grid campaign's analysis gives them,
so a replica whose flocks did not relax is UNRELAXED and left out of the mill fraction
(``outcomes.lam_min_counts``). Every collision is stored (``store.write_search_round``: lam, round,
replica, seed, outcome, exit_time, exit_kind, flock_radius, relax_residual, series) and the state
of every cell is recomputed from the stored rounds, so a killed search resumes at its last whole
round. The result, lam_min with the final bracket as its interval, is
``search_result`` (``stored_result`` of a store, with each cell's flock radii ``cell_radii``);
the analysis layer (``sweepengine.analysis.search_pipeline``) adds the theory and the collapse.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sweepengine.features import INDEX
from sweepengine.geometry import overlap_warning, overlapping_start
from sweepengine.grid import batch_kwargs, cell_seeds
from sweepengine.outcomes import Outcome, lam_min_counts
from sweepengine.search_spec import (  # noqa: F401  (the campaign files' API, re-exported)
    LAM_KEYS,
    MAX_ROUNDS,
    SEARCH_KEYS,
    SearchSpec,
    is_search_campaign,
    load_search,
    parse_search,
)
from sweepengine.seeds import ENGINE_SEED_RULE, engine_seeds
from sweepengine.specs import CollisionBatch

STATUS = ("open", "converged", "captures_at_low", "scatters_at_high", "round_limit", "unrelaxed")
STATE_VARIABLES = ("cell", "lam", "outcome")  # of a stored round: all that a cell's bracket needs

#: outcome codes [S] of series [S, K, F] at times [K], keywords flock_radius and relax_residual [S, 2]
Classify = Callable[..., np.ndarray]


def sm_count(device: str) -> int:
    """Streaming multiprocessors of a CUDA device (Warp)."""
    import warp as wp

    return int(wp.get_device(device).sm_count)


def choose_points(
    spec: SearchSpec, device: str, systems_per_point: int, widest: float, resident: int | None = None
) -> int:
    """k, lam values per open cell and round: as many as run at once on the device.

    On a CPU (one system at a time per core) nothing is free: k = 1, bisection, the fewest
    collisions. On CUDA a round costs about one collision's latency until the device's resident
    systems are used up (``kernels.launch.resident_systems``: threads, registers and blocks per
    SM; or ``resident`` where given), and a second wave doubles it: k = resident systems / (R x
    open cells), at least 1 and at most 15, and no more than the widest open bracket
    (hi/lo = ``widest``) needs to reach rel_tol in this round. (k counts one-lane resident
    systems; ``run_round`` leaves the lanes per agent to the engine.)
    """
    if spec.points_per_round is not None:
        return spec.points_per_round
    if not device.startswith("cuda"):
        return 1
    if resident is None:
        from sweepengine.kernels.collide import register_cap
        from sweepengine.kernels.launch import resident_systems

        M = max(spec.base.axes["N"]) + max(spec.base.axes.get("N_B", spec.base.axes["N"]))
        resident = resident_systems(M, sm_count(device), register_cap(spec.base.fast_math))
    needed = math.ceil(math.log(max(widest, 1.0 + 1e-12)) / math.log1p(spec.rel_tol)) - 1
    return int(min(15, needed, max(1, resident // max(systems_per_point, 1))) if needed > 1 else 1)


@dataclass
class CellState:
    """Evaluated lam of one cell: lam -> (milled, counted) replica counts; lam -> bound replicas."""

    points: dict[float, list[int]] = field(default_factory=dict)
    bound: dict[float, int] = field(default_factory=dict)  # captured but not settled (Outcome.BOUND)

    def add(self, lam: float, milled: bool, counted: bool, bound: bool = False) -> None:
        c = self.points.setdefault(float(lam), [0, 0])
        c[0] += int(milled)
        c[1] += int(counted)
        self.bound[float(lam)] = self.bound.get(float(lam), 0) + int(bound)

    def fractions(self) -> tuple[np.ndarray, np.ndarray]:
        lam = np.array(sorted(self.points))
        f = np.array([self.points[x][0] / self.points[x][1] if self.points[x][1] else 0.0 for x in lam])
        return lam, f


def bracket(
    state: CellState, spec: SearchSpec, ends: tuple[float, float] | None = None
) -> tuple[str, float, float, list[float]]:
    """(status, lo, hi, lam to evaluate next) of a cell from its evaluated points.

    ``ends``: the cell's round-0 bracket (``first_bracket``; default the range), whose ends round 0
    does not run: where the crossing lies beyond every evaluated point, the end on that side is
    evaluated next, and the range's end only once that one is passed too. A cell with nothing run
    yet is open on ``ends`` (round 0 runs its interior points)."""
    lo0, hi0 = ends or (spec.low, spec.high)
    if not state.points:
        return "open", lo0, hi0, []
    if not any(counted for _, counted in state.points.values()):
        # no replica counted: every one's flocks unrelaxed, which holds at every lam (replica r has
        # the same flocks at every lam), so no f(lam) exists and nothing more is run for the cell
        return "unrelaxed", math.nan, math.nan, []
    lam, f = state.fractions()
    up = np.flatnonzero(f >= 0.5)
    if up.size and up[0] > 0:
        lo, hi = float(lam[up[0] - 1]), float(lam[up[0]])
        if (hi - lo) / math.sqrt(lo * hi) <= spec.rel_tol:
            return "converged", lo, hi, []
        return "open", lo, hi, []
    if up.size:  # the lowest evaluated lam already mills
        if lam[0] <= spec.low:
            return "captures_at_low", spec.low, float(lam[0]), []
        end = lo0 if lo0 < lam[0] else spec.low  # an end below every evaluated lam is unevaluated
        return "open", end, float(lam[0]), [end]
    if lam[-1] >= spec.high:
        return "scatters_at_high", float(lam[-1]), spec.high, []
    end = hi0 if hi0 > lam[-1] else spec.high
    return "open", float(lam[-1]), end, [end]


def interior(lo: float, hi: float, k: int) -> list[float]:
    """k points log-spaced strictly inside (lo, hi)."""
    return [float(lo * (hi / lo) ** (j / (k + 1))) for j in range(1, k + 1)]


@dataclass(frozen=True)
class SearchReport:
    """A search's result per cell (arrays of the cell grid's shape) and its cost."""

    status: np.ndarray  # str
    lam_min: np.ndarray  # geometric midpoint of the final bracket (NaN where no crossing)
    lam_lo: np.ndarray
    lam_hi: np.ndarray
    ci_lo: np.ndarray  # largest evaluated lam where no replica milled (NaN: none)
    ci_hi: np.ndarray  # smallest evaluated lam where every replica milled (NaN: none)
    ci_level: float  # coverage of [ci_lo, ci_hi] for the median threshold: 1 - 2^(1 - R)
    collisions_per_cell: np.ndarray
    collisions: int
    rounds: int
    seconds: float
    bound_at_lo: np.ndarray | None = None  # >= 1/2 bound at lam_lo: capture may set in lower (docs/search.md)


def cell_states(spec: SearchSpec, rounds: list, states: list[CellState] | None = None) -> list[CellState]:
    """Every cell's evaluated points, from the stored rounds (added to ``states`` where given)."""
    states = [CellState() for _ in range(spec.n_cells)] if states is None else states
    for ds in rounds:
        mills, counted = lam_min_counts(ds["outcome"].values)  # the grid analysis' rule, per run
        bound = ds["outcome"].values == int(Outcome.BOUND)
        for c, lam, m, k, b in zip(ds["cell"].values, ds["lam"].values, mills, counted, bound, strict=True):
            states[int(c)].add(lam, bool(m), bool(k), bool(b))
    return states


def first_bracket(spec: SearchSpec, cell: int, seed_bracket=None) -> tuple[float, float]:
    """A cell's round-0 bracket: [lam_th, 2 lam_th] within the range where ``seed_bracket(cell)``
    gives a lam_th inside it, else the whole range."""
    th = seed_bracket(cell) if seed_bracket is not None else None
    if th is not None and math.isfinite(th) and spec.low < th < spec.high:
        return th, min(spec.high, 2.0 * th)
    return spec.low, spec.high


def plan_round(
    spec: SearchSpec, states: list[CellState], k: int, seed_bracket, brackets: list | None = None
) -> list[tuple[int, float]]:
    """(cell, lam) pairs of the next round (each to run with every replica); [] when all are closed.

    Round 0 runs k interior points of each cell's ``first_bracket``, not its ends: with a theory
    seed the crossing is mostly inside, and an end is run only where it is not (``bracket``).
    ``seed_bracket`` is needed in every round, as these ends are not stored. ``brackets``: every
    cell's ``bracket`` where the caller has them."""
    if brackets is None:
        brackets = [bracket(st, spec, first_bracket(spec, c, seed_bracket)) for c, st in enumerate(states)]
    plan = []
    for c, (status, lo, hi, more) in enumerate(brackets):
        if status == "open":
            plan += [(c, x) for x in more + interior(lo, hi, k)]
    return plan


def next_round(
    spec: SearchSpec, states: list[CellState], device: str, seed_bracket=None, resident: int | None = None
) -> tuple[int, int, list[tuple[int, float]]]:
    """(k, open cells, plan) of the next round, from every cell's evaluated points (``choose_points``
    for ``device``, ``plan_round`` with ``seed_bracket``); the plan is [] when all are closed."""
    brackets = [bracket(st, spec, first_bracket(spec, c, seed_bracket)) for c, st in enumerate(states)]
    open_cells = sum(1 for b in brackets if b[0] == "open")
    widest = max((b[2] / b[1] for b in brackets if b[0] == "open"), default=1.0)
    k = choose_points(spec, device, spec.replicas * max(open_cells, 1), widest, resident)
    return k, open_cells, plan_round(spec, states, k, seed_bracket, brackets)


def run_round(
    spec: SearchSpec,
    plan: list[tuple[int, float]],
    index: int,
    classify: Classify,
    seed_rule: str | None = ENGINE_SEED_RULE,
) -> dict:
    """Simulate one round's (cell, lam) x replicas in one engine batch; arrays for the store.

    ``seed_rule``: the store's ``engine_seed`` attribute (``seeds.engine_seeds``)."""
    from sweepengine.engine import simulate

    base = spec.base
    R = spec.replicas
    cells = np.repeat([c for c, _ in plan], R).astype(np.int64)
    lam = np.repeat([x for _, x in plan], R).astype(np.float64)
    replica = np.tile(np.arange(R), len(plan)).astype(np.int64)
    # the base grid has lam = (low,) at index 0: the cell's grid index with lam 0 and seed = replica
    cell_idx = np.unravel_index(cells, spec.cell_shape)
    idx = dict(zip(spec.cell_axes, cell_idx, strict=True)) | {"lam": np.zeros_like(cells), "seed": replica}
    flat = np.ravel_multi_index([idx[a] for a in base.grid_axes], base.shape)
    seeds = cell_seeds(base).reshape(-1)[flat]
    kwargs = batch_kwargs(base, flat, engine_seeds(seeds, seed_rule)) | {"lam_a": lam, "lam_b": lam}
    # lanes per agent: as many as fit the round in one wave (kernels/launch.py ``lanes_per_agent``).
    # A Fig.-4 round (512 collisions of N = 100 + 100) fills the device at one lane and keeps it; a
    # round of up to 264 such collisions takes two, each stepping 1.31x as fast (H200, bench/README.md
    # "lanes per agent"). CPU: one.
    kwargs["lanes"] = None
    if base.fast_math is not None:
        kwargs["fast_math"] = base.fast_math
    started = time.time()
    result = simulate(CollisionBatch(**kwargs))
    radius, residual = result.flock_radius, result.relax_residual
    t0 = time.perf_counter()
    outcome = np.asarray(classify(result.features, result.times, flock_radius=radius, relax_residual=residual))
    outcome = outcome.astype(np.int8)
    seconds = {**result.seconds, "classify": time.perf_counter() - t0}
    data = {
        "cell": (("run",), cells),
        "lam": (("run",), lam),
        "round": (("run",), np.full(cells.size, index, dtype=np.int64)),
        "replica": (("run",), replica),
        "seed": (("run",), seeds.astype(np.uint64)),
        "outcome": (("run",), outcome),
        "diverged": (("run",), result.diverged),
        "exit_time": (("run",), result.exit_time.astype(np.float32)),
        "exit_kind": (("run",), result.exit_kind.astype(np.int8)),
        "flock_radius": (("run", "swarm"), result.flock_radius.astype(np.float32)),  # the theory's R
        "relax_residual": (("run", "swarm"), result.relax_residual.astype(np.float32)),
        "series": (("run", "time", "feature"), result.features.astype(np.float32, copy=False)),  # 14 MB a round
        "time": (("time",), result.times),
    }
    attrs = {"round": index, "started": started, "finished": time.time()}
    return {"data": data, "attrs": attrs | {f"{k}_seconds": float(v) for k, v in seconds.items()}}


def store_attrs(spec: SearchSpec, device: str) -> dict:
    from sweepengine.engine import device_name, resolve_device
    from sweepengine.features import FEATURE_NAMES
    from sweepengine.provenance import code_version, source_digest

    device = resolve_device(device)
    return {
        "campaign": spec.canonical,
        "campaign_hash": spec.campaign_hash,
        "campaign_name": spec.base.name,
        "campaign_source": spec.source,
        "cell_axes": list(spec.cell_axes),
        "cell_coords": {a: [float(v) for v in spec.base.axes[a]] for a in spec.cell_axes},
        "fixed": spec.base.fixed,
        "device": device,
        "device_name": device_name(device),
        "code_version": code_version(),
        "source_digest": source_digest(),
        "feature_names": list(FEATURE_NAMES),
        "engine_seed": ENGINE_SEED_RULE,
    }


def check_search_store(spec: SearchSpec, store: str | Path) -> dict | None:
    """The attributes of the existing store at ``store`` if it is a store of ``spec``, None if
    there is none yet and one can be made there; else StoreError (one line). Changes nothing."""
    from sweepengine.store import StoreError, check_creatable, read_attrs

    store = Path(store)
    if not store.exists():
        check_creatable(store)
        return None
    attrs = read_attrs(store)
    if attrs.get("kind") != "search" or attrs.get("campaign_hash") != spec.campaign_hash:
        raise StoreError(f"{store}: not a store of this search campaign; refusing to touch it - use another --store")
    return attrs


def run_search(
    spec: SearchSpec,
    store: str | Path,
    classify: Classify,
    *,
    seed_bracket: Callable[[int], float | None] | None = None,
    max_new_rounds: int | None = None,
    log: Callable[[str], None] = print,
) -> SearchReport:
    """Run (or resume) the search ``spec`` into ``store``; returns ``search_result`` of the store.

    ``seed_bracket(cell) -> lam`` (or None) seeds round 0's brackets, and in later rounds gives the
    ends round 0 did not run; ``max_new_rounds`` stops after that many rounds (a resumable partial
    run, as a kill would leave it).
    """
    import xarray as xr

    from sweepengine.store import RoundWriter, create_search_store, read_search_rounds

    store = Path(store)
    t0 = time.time()
    attrs = check_search_store(spec, store)
    if attrs is None:
        attrs = store_attrs(spec, spec.base.device)
        create_search_store(store, attrs)
    seed_rule = attrs.get("engine_seed")
    rounds = read_search_rounds(store, STATE_VARIABLES)  # what the brackets need, not the series
    states = cell_states(spec, rounds)  # and each round run adds its own
    stored = len(rounds)
    new = overlapping = collisions = 0
    # round r is written while round r + 1 integrates; its log line comes once it is stored
    with RoundWriter(store) as writer:
        while len(rounds) < spec.max_rounds and (max_new_rounds is None or new < max_new_rounds):
            k, open_cells, plan = next_round(spec, states, spec.base.device, seed_bracket)
            if not plan:
                break
            if stored and not new:
                log(f"{store}: resuming after {stored} stored round(s)")
            out = run_round(spec, plan, len(rounds), classify, seed_rule)
            a = out["attrs"]
            phases = ", ".join(f"{name} {a[f'{name}_seconds']:.2f}" for name in ("flocks", "integrate", "classify"))
            line = (f"round {len(rounds)}: {len(plan)} lam x {spec.replicas} replicas, {open_cells} open cells, "
                    f"k = {k} (seconds: {phases}")  # fmt: skip
            writer.submit(len(rounds), out["data"], a, lambda seconds, line=line: log(f"{line}, store {seconds:.2f})"))
            rounds.append(xr.Dataset({k: out["data"][k] for k in STATE_VARIABLES}, attrs=a))
            cell_states(spec, rounds[-1:], states)
            new += 1
            series, radius = out["data"]["series"][1], out["data"]["flock_radius"][1]
            overlapping += int(overlapping_start(series[:, 0, INDEX["separation"]], radius).sum())
            collisions += series.shape[0]
    if stored and not new and max_new_rounds != 0:
        log(f"{store}: search already complete ({stored} rounds stored); nothing to run")
    if overlapping:
        logging.getLogger("sweepengine").warning(overlap_warning(store, overlapping, collisions, "collisions run"))
    report = search_result(spec, rounds)
    return SearchReport(**{**report.__dict__, "seconds": time.time() - t0})


def search_result(spec: SearchSpec, rounds: list) -> SearchReport:
    """lam_min per cell with its interval [lam_lo, lam_hi] (the final bracket) from stored rounds,
    and a confidence interval [ci_lo, ci_hi] over the replicas' flock shapes.

    [lam_lo, lam_hi] is where the R-replica mill fraction crosses 1/2 (the search's resolution).
    The replicas are draws of flock shapes, each with its own threshold lam_r (it mills above
    it, with common random numbers); lam_min estimates their median. [ci_lo, ci_hi] contains
    [min lam_r, max lam_r] where each replica mills monotonically in lam, so it covers the
    population median with probability >= 1 - 2^(1 - R) (distribution-free order statistics:
    87.5 % for R = 4).
    """
    states = cell_states(spec, rounds)
    shape = spec.cell_shape
    status = np.full(spec.n_cells, "open", dtype=object)
    lo = np.full(spec.n_cells, np.nan)
    hi = np.full(spec.n_cells, np.nan)
    bound_at_lo = np.zeros(spec.n_cells, dtype=bool)
    for c, st in enumerate(states):
        if st.points:
            status[c], lo[c], hi[c], _ = bracket(st, spec)
        if lo[c] in st.points:  # an evaluated lower end (not the range's low)
            bound_at_lo[c] = 2 * st.bound.get(lo[c], 0) >= max(st.points[lo[c]][1], 1)
    if len(rounds) >= spec.max_rounds:
        status[status == "open"] = "round_limit"
    crossing = np.isin(status, ["converged", "round_limit", "open"]) & np.isfinite(lo)
    lam_min = np.where(crossing, np.sqrt(lo * hi), np.nan)
    ci_lo = np.full(spec.n_cells, np.nan)
    ci_hi = np.full(spec.n_cells, np.nan)
    for c, st in enumerate(states):
        none = [x for x, (cap, valid) in st.points.items() if valid and cap == 0 and x <= lo[c]]
        every = [x for x, (cap, valid) in st.points.items() if valid and cap == valid and x >= hi[c]]
        if crossing[c] and none and every:
            ci_lo[c], ci_hi[c] = max(none), min(every)
    counts = np.zeros(spec.n_cells, dtype=np.int64)
    for ds in rounds:
        np.add.at(counts, ds["cell"].values.astype(np.int64), 1)
    return SearchReport(
        status=status.reshape(shape).astype(str),
        lam_min=lam_min.reshape(shape),
        lam_lo=lo.reshape(shape),
        lam_hi=hi.reshape(shape),
        ci_lo=ci_lo.reshape(shape),
        ci_hi=ci_hi.reshape(shape),
        ci_level=1.0 - 2.0 ** (1 - spec.replicas),
        collisions_per_cell=counts.reshape(shape),
        collisions=int(counts.sum()),
        rounds=len(rounds),
        seconds=0.0,
        bound_at_lo=bound_at_lo.reshape(shape),
    )


def theory_seeds(spec: SearchSpec, threshold: Callable) -> Callable[[int], float | None]:
    """``seed_bracket`` for ``run_search`` from ``threshold(N, alpha, beta, C, l, R=R).lam_min`` (the
    constant-density theory, analysis/theory.py ``symmetric_threshold``), for symmetric cells. R
    is the equivalent disk radius of a flock relaxed for the cell's N, C, l as the engine relaxes
    them (``engine.relax_flocks``, ``features.flock_radius``; docs/physics.md §4)."""
    import warp as wp

    from sweepengine.engine import relax_flocks
    from sweepengine.features import flock_radius

    coords = {a: np.asarray(spec.base.axes[a]) for a in spec.cell_axes}
    # the host's Warp where it has one (a seed needs no GPU), else the campaign's device (a Warp
    # build without its CPU compiler, as on a bare GPU machine)
    device = "cpu" if wp.is_cpu_available() else spec.base.device

    fast = bool(spec.base.fast_math)  # the engine relaxes with the batch's build: the same flocks

    @functools.cache
    def radius(N: int, C: float, l: float) -> float:  # noqa: E741
        n, iters = np.array([N]), spec.base.relax_iterations
        shapes, _, _ = relax_flocks(n, *map(np.atleast_1d, (C, l, 0)), iterations=iters, device=device, fast_math=fast)
        return float(flock_radius(shapes, n)[0])

    @functools.cache  # cells that differ only in theta share it (~0.1 s of quadrature each)
    def lam_th(N: int, alpha: float, C: float, l: float) -> float | None:  # noqa: E741
        try:
            return float(threshold(N, alpha, spec.base.beta, C, l, R=radius(N, C, l)).lam_min)
        except (ValueError, RuntimeError):
            return None

    @functools.cache  # asked for every open cell in every round
    def seed(cell: int) -> float | None:
        p = {a: coords[a][i] for a, i in zip(spec.cell_axes, np.unravel_index(cell, spec.cell_shape), strict=True)}
        if p.get("N_B", p["N"]) != p["N"] or p.get("alpha_B", p["alpha"]) != p["alpha"]:
            return None
        return lam_th(int(p["N"]), float(p["alpha"]), float(p["C"]), float(p["l"]))

    return seed


def start_search(spec: SearchSpec, store: str | Path, classify: Classify, threshold: Callable | None) -> SearchReport:
    """``sweepengine run SEARCH.toml`` of the loaded campaign ``spec`` (``load_search``): validate
    the device and the store, then run or resume (StoreError or ValueError, one line, before
    anything is stored). Returns the report, which the caller prints (``search_text.format_report``)."""
    from sweepengine.engine import resolve_device

    resolve_device(spec.base.device)
    check_search_store(spec, store)  # before the theory seeds relax any flock
    seed = theory_seeds(spec, threshold) if spec.theory_seed and threshold is not None else None
    return run_search(spec, store, classify, seed_bracket=seed, log=print)


def cell_radii(spec: SearchSpec, rounds: list) -> np.ndarray:
    """Mean equivalent disk radius [cells..., 2] (swarms A, B; l_a) of each cell's relaxed flocks,
    over its replicas, from the rounds' ``flock_radius`` (NaN where no round recorded it).

    Replica r of a cell has the same flocks at every lam (common random numbers), so each
    (cell, replica) counts once, at its first stored collision."""
    sums = np.zeros((spec.n_cells, 2))
    counts = np.zeros(spec.n_cells)
    seen: set[tuple[int, int]] = set()
    for ds in rounds:
        if "flock_radius" not in ds or "replica" not in ds:
            continue  # a round stored before flock radii were recorded
        radius = np.asarray(ds["flock_radius"].values, dtype=np.float64)
        for c, r, rad in zip(ds["cell"].values, ds["replica"].values, radius, strict=True):
            if (int(c), int(r)) in seen or not np.all(np.isfinite(rad)):
                continue
            seen.add((int(c), int(r)))
            sums[int(c)] += rad
            counts[int(c)] += 1
    with np.errstate(invalid="ignore"):
        mean = sums / counts[:, None]
    return mean.reshape(spec.cell_shape + (2,))


def stored_result(path: str | Path) -> tuple[SearchSpec, SearchReport, np.ndarray]:
    """The search store at ``path``: its campaign, ``search_result`` of its stored rounds, and
    ``cell_radii`` [cells..., 2] (StoreError if it is not a search store)."""
    from sweepengine.store import read_attrs, read_search_rounds

    rounds = read_search_rounds(path, STATE_VARIABLES + ("replica", "flock_radius"))
    spec = parse_search(read_attrs(path)["campaign"], source=f"{path} (stored campaign)")
    return spec, search_result(spec, rounds), cell_radii(spec, rounds)
