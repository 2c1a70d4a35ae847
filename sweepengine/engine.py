"""The engine: turn a ``CollisionBatch`` into a ``BatchResult`` on a Warp device.

One entry point, ``simulate(batch)``: relax each swarm's flock in isolation (``relax_flocks``),
place the two flocks with the collision geometry (``geometry.place_swarms``), integrate every
system in one kernel launch (``integrate``) and return NumPy arrays. Warp is imported lazily, so
that importing ``sweepengine`` (and the analysis layer above it) never needs Warp.

Segments: given ``on_segment``, ``integrate`` runs the time loop as several launches, each
resuming the previous one bit for bit, with a progress callback after each (``sweepengine.launches``).
Batches with a delay or noise run in one launch per history chunk.
"""

from __future__ import annotations

import collections
import functools
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from sweepengine import launches
from sweepengine.features import FEATURE_NAMES, INDEX, flock_radius
from sweepengine.geometry import place_swarms
from sweepengine.kernels.options import exponent_ratio
from sweepengine.launches import SegmentCallback
from sweepengine.seeds import noise_seeds, swarm_seeds
from sweepengine.specs import (
    PAIR_LOOPS,
    CollisionBatch,
    check_delay,
    check_device,
    history_bytes_per_system,
    steps_of,
)

#: fraction of the device's free memory a batch's delay history may take before it is split
HISTORY_MEMORY_FRACTION = 0.5


@functools.cache
def _kernels():
    import sweepengine.kernels.collide as collide
    from sweepengine.kernels.runtime import init_warp

    init_warp()
    if tuple(collide.FEATURE_NAMES) != FEATURE_NAMES:
        raise RuntimeError("sweepengine.kernels.collide.FEATURE_NAMES no longer mirrors sweepengine.features")
    return collide


@functools.cache
def _delay_kernels():
    import sweepengine.kernels.delay as delay

    return delay


def resolve_device(device: str) -> str:
    """Check a device name against Warp's devices; ValueError naming 'device' if unknown."""
    check_device(device)
    import warp as wp

    from sweepengine.kernels.runtime import cuda_driver_missing

    _kernels()
    known = {d.alias for d in wp.get_devices()}
    if device == "cuda":
        device = "cuda:0"
    if device not in known:
        why = "; no NVIDIA CUDA driver could be loaded" if device.startswith("cuda") and cuda_driver_missing() else ""
        raise ValueError(f"device={device!r} is not available here (Warp sees: {', '.join(sorted(known))}{why})")
    return device


def cuda_device_count() -> int:
    """How many CUDA devices Warp sees here."""
    import warp as wp

    _kernels()
    return int(wp.get_cuda_device_count())


def device_name(device: str) -> str:
    """Human name of a Warp device, e.g. 'NVIDIA H100 80GB HBM3' or 'CPU'."""
    import warp as wp

    return str(wp.get_device(resolve_device(device)).name)


@dataclass(frozen=True)
class BatchResult:
    """What a batch returns. Shapes: S systems, K save points, M padded agents.

    features [S, K, F] float32 (columns ``FEATURE_NAMES``); times [K]; diverged [S] bool (a save
    point was not finite or exceeded the speed limit; later records repeat the frozen state);
    x, v [S, M, 2] final state; snapshot_x, snapshot_v [len(snapshot_systems), K_snap, M, 2] at
    snapshot_times; relax_residual [S, 2] max |F| left in each swarm's relaxed flock; exit_time [S]
    when an early-exited system stopped integrating (NaN: integrated to the end; records at later
    times are a continuation, kernels/exit.py) and exit_kind [S] int8 which one (``EXIT_KINDS``:
    0 none, 1 apart, 2 merged flock); flock_radius [S, 2] each
    relaxed flock's equivalent disk radius sqrt(2 <|r - com|^2>) (``features.flock_radius``;
    NaN where ``integrate`` was given the initial state).
    """

    features: np.ndarray
    times: np.ndarray
    diverged: np.ndarray
    x: np.ndarray
    v: np.ndarray
    snapshot_systems: tuple[int, ...]
    snapshot_times: np.ndarray
    snapshot_x: np.ndarray
    snapshot_v: np.ndarray
    relax_residual: np.ndarray
    exit_time: np.ndarray
    flock_radius: np.ndarray
    exit_kind: np.ndarray
    #: wall seconds of the batch's phases: "flocks" (relaxing and placing them, ``simulate`` only)
    #: and "integrate" (the kernel launches, their transfers included)
    seconds: dict[str, float] = field(default_factory=dict)

    def feature(self, name: str) -> np.ndarray:
        """Time series [S, K] of one feature."""
        return self.features[..., INDEX[name]]

    @property
    def final(self) -> np.ndarray:
        """Feature record at the last save point [S, F]."""
        return self.features[:, -1]


#: FIRE stops once every agent's residual force max_i |F_i| is below this (docs/physics.md §2); the
#: classifier's ``max_relax_residual`` (1e-3) flags cells whose flocks stayed above it
RELAX_TOLERANCE = 1e-4


#: relaxed flocks kept per process (``relax_flocks``): swarms, least recently used dropped first
FLOCK_MEMO_SIZE = 8192
_flock_memo: collections.OrderedDict[tuple, tuple[np.ndarray, float, int, float]] = collections.OrderedDict()
_flock_memo_lock = threading.Lock()  # engine batches may run on several threads (Dask workers)


def relax_flocks(
    n: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,  # noqa: E741
    seed: np.ndarray,
    *,
    iterations: int,
    device: str,
    tolerance: float = RELAX_TOLERANCE,
    fast_math: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relaxed centred flock shapes [K, max n, 2] of K swarms, their residual max|F| [K] and the FIRE
    iterations each used [K] (``iterations`` is the cap; iterations + 1 means not converged).
    ``fast_math``: the relaxation's fast-math build (``kernels/relax.py``), as the batch's integrator.

    A swarm's flock depends only on (n, C, l, seed), the build, the device and the kernel's block
    size, so each distinct one is relaxed once: repeats within the call share it, and the last
    ``FLOCK_MEMO_SIZE`` relaxed are kept for later calls (a search's rounds run every replica's
    flocks again at each lam). The shapes are those of relaxing the whole call at once, bit for bit.
    """
    build = (float(tolerance), int(iterations), resolve_device(device), bool(fast_math))
    shapes, residual, used, _ = _relaxed(n, C, l, seed, build)
    return shapes, residual, used


def _relaxed(
    n: np.ndarray, C: np.ndarray, ell: np.ndarray, seed: np.ndarray, build: tuple[float, int, str, bool]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``relax_flocks`` and each flock's equivalent disk radius [K] (``features.flock_radius`` of its
    n agents), memoised with the flock; ``build``: (tolerance, iterations, resolved device, fast_math)."""
    _kernels()
    from sweepengine.kernels.relax import block_size, relax

    tolerance, iterations, device, fast_math = build
    n = np.asarray(n, dtype=np.int32)
    C32 = np.asarray(C, dtype=np.float32)
    l32 = np.asarray(ell, dtype=np.float32)
    seed = np.asarray(seed, dtype=np.int32)
    M = int(n.max())
    build = (*build, block_size(M, device))
    keys = [(int(a), float(b), float(c), int(d), *build) for a, b, c, d in zip(n, C32, l32, seed, strict=True)]
    with _flock_memo_lock:  # the flocks already relaxed, taken out once
        known = {k: _flock_memo[k] for k in dict.fromkeys(keys) if k in _flock_memo}
    first = {k: j for j, k in reversed(list(enumerate(keys))) if k not in known}  # each one's first row
    todo, rows = list(first), list(first.values())
    if todo:  # outside the lock: two threads relaxing one flock get the same bits
        shapes, residual, used = relax(n[rows], C32[rows], l32[rows], seed[rows], tolerance=float(tolerance),
                                       max_iter=int(iterations), device=device, fast_math=bool(fast_math),
                                       block_dim=build[-1])  # fmt: skip
        radius = np.empty(len(todo))
        sizes = n[rows]
        for size in np.unique(sizes):  # each flock's radius over its own n agents, whatever the padding
            same = np.flatnonzero(sizes == size)
            radius[same] = flock_radius(shapes[same, :size], int(size))
        known |= {k: (shapes[j, : k[0]].copy(), float(residual[j]), int(used[j]), float(radius[j]))
                  for j, k in enumerate(todo)}  # fmt: skip
    with _flock_memo_lock:
        for k, entry in known.items():
            _flock_memo[k] = entry
            _flock_memo.move_to_end(k)
        while len(_flock_memo) > max(FLOCK_MEMO_SIZE, len(known)):
            _flock_memo.popitem(last=False)
    out = np.zeros((len(keys), M, 2), dtype=np.float32)
    for j, k in enumerate(keys):
        out[j, : k[0]] = known[k][0]
    entries = [known[k] for k in keys]
    residual = np.array([e[1] for e in entries], dtype=np.float32)
    used = np.array([e[2] for e in entries], dtype=np.int32)
    return out, residual, used, np.array([e[3] for e in entries])


def prepare_initial_state(batch: CollisionBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Initial x, v [S, M, 2] of every system, the relaxation residuals [S, 2] and the relaxed
    flocks' equivalent disk radii [S, 2] (``features.flock_radius``)."""
    S = batch.size
    seed_a, seed_b = swarm_seeds(batch.seed)
    n = np.concatenate([batch.n_a, batch.n_b])
    shapes, residual, _, radius = _relaxed(
        n,
        np.concatenate([batch.C, batch.C]),
        np.concatenate([batch.l, batch.l]),
        np.concatenate([seed_a, seed_b]),
        (RELAX_TOLERANCE, int(batch.relax_iterations), resolve_device(batch.device), bool(batch.fast_math)),
    )
    M = int((batch.n_a + batch.n_b).max())
    x, v = place_swarms(
        shapes[:S], shapes[S:], batch.n_a, batch.n_b, batch.theta, batch.D, batch.flock_speed_a, batch.flock_speed_b, M
    )
    return x, v, np.stack([residual[:S], residual[S:]], axis=1), np.stack([radius[:S], radius[S:]], axis=1)


def per_agent(value_a: np.ndarray, value_b: np.ndarray, n_a: np.ndarray, M: int) -> np.ndarray:
    """[S, M] array holding value_a on swarm A's slots and value_b elsewhere."""
    return np.where(np.arange(M)[None, :] < n_a[:, None], value_a[:, None], value_b[:, None])


def simulate(
    batch: CollisionBatch, *, on_segment: SegmentCallback | None = None, segment_seconds: float = 1.0
) -> BatchResult:
    """Run every collision of ``batch`` and return its features (and snapshots).

    on_segment: run the time loop in segments of about ``segment_seconds`` of wall time each and
    call ``on_segment(done, total)`` (save intervals) after each (module docstring); None: one launch.
    """
    t0 = time.perf_counter()
    x0, v0, residual, radius = prepare_initial_state(batch)
    flocks = time.perf_counter() - t0
    M = x0.shape[1]
    speed_limit = batch.speed_limit_factor * np.maximum(np.maximum(batch.flock_speed_a, batch.flock_speed_b), 1.0)
    result = integrate(
        x0,
        v0,
        per_agent(batch.alpha_a, batch.alpha_b, batch.n_a, M),
        per_agent(batch.lam_a, batch.lam_b, batch.n_a, M),
        batch.n_a,
        batch.n_b,
        batch.beta,
        batch.C,
        batch.l,
        dt=batch.dt,
        n_steps=batch.n_steps,
        save_every=batch.save_every,
        speed_limit=speed_limit,
        snapshot_systems=batch.snapshot_systems,
        snapshot_stride=batch.snapshot_stride,
        device=batch.device,
        fast_math=batch.fast_math,
        early_exit=batch.early_exit,
        pair_loop=batch.pair_loop,
        lanes=batch.lanes,
        tau=batch.tau,
        noise=batch.noise,
        delay_scope=batch.delay_scope,
        noise_seed=noise_seeds(batch.seed),
        on_segment=on_segment,
        segment_seconds=segment_seconds,
    )
    seconds = {"flocks": flocks, **result.seconds}
    extra = {"relax_residual": residual, "flock_radius": radius.astype(np.float32), "seconds": seconds}
    return BatchResult(**{**result.__dict__, **extra})


def integrate(
    x0: np.ndarray,
    v0: np.ndarray,
    alpha: np.ndarray,
    lam: np.ndarray,
    n_a: np.ndarray,
    n_b: np.ndarray,
    beta: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,  # noqa: E741
    *,
    dt: float,
    n_steps: int,
    save_every: int,
    speed_limit: np.ndarray | float = np.inf,
    snapshot_systems: tuple[int, ...] = (),
    snapshot_stride: int = 1,
    device: str = "cpu",
    fast_math: bool = False,
    early_exit: bool = True,
    pair_loop: str = "all",
    lanes: int | None = 1,
    tau: np.ndarray | float = 0.0,
    noise: np.ndarray | float = 0.0,
    delay_scope: str = "all",
    noise_seed: np.ndarray | None = None,
    history_budget: int | None = None,
    on_segment: SegmentCallback | None = None,
    segment_seconds: float = 1.0,
) -> BatchResult:
    """Integrate given initial states: the engine below ``simulate``, for tests and replay twins.

    x0, v0 [S, M, 2]; alpha, lam [S, M] per agent; n_a, n_b, beta, C, l [S]. Records features
    every ``save_every`` steps (t = 0 included); n_steps must be a multiple of save_every.
    fast_math selects the kernel's CUDA --use_fast_math build (same results as accurate on CPU).
    early_exit stops decided systems (kernels/exit.py); False gives the plain integration; systems
    with a delay or noise always run to the end. pair_loop: "all", "serial" (CPU only, a thread
    per system) or "tiles" (Newton's third law in warp tiles, or packed up to 32 agents;
    specs.PAIR_LOOPS); systems with a delay or noise always use "all". lanes: lanes per
    agent of the block loop on CUDA (``CollisionBatch.lanes``; None: the batch's choice,
    ``kernels.launch.lanes_per_agent``; the delay kernel always uses one). tau (delay,
    0 or >= dt), noise (D_xi >= 0) [S] and delay_scope: docs/delay-noise.md; systems with tau = 0 and noise = 0 run in
    ``integrate_collisions`` (bit-identical to a batch without delay), the others in
    ``kernels/delay.py``, split into launches whose history fits ``history_budget`` bytes (default:
    half the device's free memory); ValueError naming the bytes if one system's history alone does
    not fit. noise_seed [S] int32 seeds the noise streams (default:
    ``seeds.noise_seeds(arange(S))``).
    on_segment / segment_seconds: segmented time loop with a progress callback (module docstring).
    """
    x0 = np.asarray(x0, dtype=np.float32)
    v0 = np.asarray(v0, dtype=np.float32)
    if x0.ndim != 3 or x0.shape[-1] != 2 or v0.shape != x0.shape:
        raise ValueError(f"x0 and v0 must both be [S, M, 2], got {x0.shape} and {v0.shape}")
    S, M = x0.shape[:2]
    n_a = np.broadcast_to(np.asarray(n_a, dtype=np.int64), (S,))
    n_b = np.broadcast_to(np.asarray(n_b, dtype=np.int64), (S,))
    if np.any(n_a < 1) or np.any(n_b < 1) or np.any(n_a + n_b > M):
        raise ValueError(f"n_a, n_b must be >= 1 with n_a + n_b <= M = {M}")
    per_sys = {}
    for name, value in (("beta", beta), ("C", C), ("l", l), ("speed_limit", speed_limit)):
        a = np.broadcast_to(np.asarray(value, dtype=np.float64), (S,))
        if np.any(np.isnan(a)) or (name != "speed_limit" and not np.all(np.isfinite(a))):
            raise ValueError(f"{name} must be finite")
        per_sys[name] = a
    for name, value in (("alpha", alpha), ("lam", lam)):
        if np.shape(value) != (S, M) or not np.all(np.isfinite(value)):
            raise ValueError(f"{name} must be a finite [S, M] = [{S}, {M}] array")
    if not np.all(np.isfinite(x0)) or not np.all(np.isfinite(v0)):
        raise ValueError("x0 and v0 must be finite")
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    if save_every < 1 or n_steps < 0:
        raise ValueError(f"save_every must be >= 1 and n_steps >= 0, got {save_every}, {n_steps}")
    if n_steps % save_every:
        raise ValueError(f"n_steps={n_steps} is not a multiple of save_every={save_every}")
    n_saves = n_steps // save_every + 1
    steps_of(float(snapshot_stride), 1.0, "snapshot_stride")
    slot = np.full(S, -1, dtype=np.int32)
    slot[list(snapshot_systems)] = np.arange(len(snapshot_systems))
    exit_distance = None
    if early_exit:
        exit_distance = exit_cutoffs(alpha, lam, n_a, n_b, per_sys["beta"], per_sys["C"], per_sys["l"])
    tau = np.broadcast_to(np.asarray(tau, dtype=np.float64), (S,))
    noise = np.broadcast_to(np.asarray(noise, dtype=np.float64), (S,))
    if not (np.all(np.isfinite(tau)) and np.all(tau >= 0) and np.all(np.isfinite(noise)) and np.all(noise >= 0)):
        raise ValueError("tau and noise must be finite and >= 0")
    check_delay(tau, float(dt), delay_scope)
    if pair_loop not in PAIR_LOOPS:
        raise ValueError(f"pair_loop={pair_loop!r} is not one of {', '.join(map(repr, PAIR_LOOPS))}")
    noise_seed = noise_seeds(np.arange(S)) if noise_seed is None else np.broadcast_to(noise_seed, (S,))
    args = (
        x0,
        v0,
        np.asarray(alpha),
        np.asarray(lam),
        n_a,
        n_b,
        per_sys["beta"],
        per_sys["C"],
        per_sys["l"],
        np.minimum(per_sys["speed_limit"], np.finfo(np.float32).max),
    )
    device = resolve_device(device)
    timing = dict(dt=dt, n_saves=n_saves, save_every=save_every, snapshot_stride=snapshot_stride, device=device)
    plain = (tau == 0) & (noise == 0)
    launch = dict(
        snapshot_slot=slot,
        fast_math=bool(fast_math),
        exit_distance=exit_distance,
        pair_loop=pair_loop,
        lanes=lanes,
        **timing,
    )
    started = time.perf_counter()
    groups = ratio_groups(per_sys["l"], plain, bool(fast_math) and pair_loop != "serial")
    if plain.all() and len(groups) == 1:
        launch["exponent_ratio"] = groups[0][0]
        if on_segment is not None and n_saves > 1:
            out = launches.segmented(_kernels().integrate, args, launch, on_segment, segment_seconds)
        else:
            out = _kernels().integrate(*args, **launch)
    else:
        parts = []
        for g, (ratio, rows) in enumerate(groups):  # one launch per exponent-ratio group (segmented too)
            sub = [a[rows] for a in args]
            cut = {"snapshot_slot": slot[rows], "exponent_ratio": ratio}
            cut["exit_distance"] = None if exit_distance is None else exit_distance[rows]
            if on_segment is not None and n_saves > 1 and plain.all():
                total_g = (n_saves - 1) * len(groups)

                def progress(done: int, total: int, g: int = g, total_g: int = total_g) -> None:
                    on_segment(g * total + done, total_g)

                part = launches.segmented(_kernels().integrate, sub, launch | cut, progress, segment_seconds)
            else:
                part = _kernels().integrate(*sub, **(launch | cut))
            parts.append((rows, part))
        if not plain.all():
            delay = _delay_kernels()
            need = history_bytes_per_system(tau, float(dt), M)
            budget = min(history_budget or history_memory_budget(device), 16 * (2**31 - 1))  # 32-bit indexing
            for rows in split_by_bytes(np.where(plain, 0, need), budget):
                rows = rows[~plain[rows]]
                if rows.size:
                    sub = [a[rows] for a in args]
                    kw = dict(tau=tau[rows], noise=noise[rows], noise_seed=noise_seed[rows], delay_scope=delay_scope)
                    kw |= dict(snapshot_slot=slot[rows], fast_math=bool(fast_math))
                    parts.append((rows, delay.integrate_delayed(*sub, **kw, **timing)))
        out = _merge(parts, S, slot)
        if on_segment is not None and not plain.all():  # the delay path runs in one launch per history chunk
            on_segment(n_saves - 1, n_saves - 1)
    features = out["features"]
    n_snap = len(snapshot_systems)
    snapshot_saves = np.arange(0, n_saves, snapshot_stride)
    return BatchResult(
        features=features,
        times=np.arange(n_saves) * save_every * dt,
        diverged=np.any(features[..., INDEX["finite"]] == 0.0, axis=1),
        x=out["x"],
        v=out["v"],
        snapshot_systems=tuple(snapshot_systems),
        snapshot_times=snapshot_saves * save_every * dt,
        snapshot_x=out["snap_x"][:n_snap],
        snapshot_v=out["snap_v"][:n_snap],
        relax_residual=np.zeros((S, 2), dtype=np.float32),
        exit_time=np.where(out["exit_index"] >= 0, out["exit_index"] * save_every * dt, np.nan),
        flock_radius=np.full((S, 2), np.nan, dtype=np.float32),
        exit_kind=out["exit_kind"].astype(np.int8),
        seconds={"integrate": time.perf_counter() - started},
    )


def ratio_groups(l: np.ndarray, rows: np.ndarray, fast: bool) -> list[tuple[tuple[int, int] | None, np.ndarray]]:
    """The systems ``rows`` (a mask [S]) by their fast build's exponent ratio: [(ratio, indices)],
    ratio (p, q) where 1/l = p/q (``kernels.options.exponent_ratio``: one exponential per pair),
    None for the two-exponential form; a single (None, all of rows) group unless ``fast``.

    The ratio is a function of each system's own l, so its arithmetic does not depend on which
    systems share its batch (tests/test_engine.py).
    """
    idx = np.flatnonzero(rows)
    if not fast:
        return [(None, idx)] if idx.size else []
    values, which = np.unique(np.asarray(l, dtype=np.float64)[idx], return_inverse=True)
    keys = [exponent_ratio(float(v)) for v in values]  # one lookup per distinct l
    out: dict = {}
    for i, w in zip(idx, which, strict=True):
        out.setdefault(keys[w], []).append(i)
    return [(key, np.asarray(members, dtype=np.int64)) for key, members in out.items()]


def exit_cutoffs(alpha, lam, n_a, n_b, beta, C, l) -> np.ndarray:  # noqa: E741
    """Per-system r_cut [S] of early exit's condition (a) (kernels/exit.py): largest lam and
    swarm, smallest alpha over the system's real agents."""
    from sweepengine.kernels.exit import interaction_cutoff

    real = np.arange(np.shape(alpha)[1])[None, :] < (n_a + n_b)[:, None]
    lam_max = np.where(real, lam, -np.inf).max(axis=1)
    alpha_min = np.where(real, alpha, np.inf).min(axis=1)
    return interaction_cutoff(lam_max, np.maximum(n_a, n_b), C, l, alpha_min, beta)


def history_memory_budget(device: str) -> int:
    """Bytes a batch's delay history may take on ``device``: a fraction of its free memory."""
    import warp as wp

    d = wp.get_device(device)
    if d.is_cuda:
        free = int(d.free_memory)
    else:
        import os

        free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    return int(HISTORY_MEMORY_FRACTION * free)


def check_history_fits(tau: float, dt: float, M: int, device: str) -> int:
    """Bytes of delay history one system of M agents needs at delay tau; ValueError naming them if
    they exceed ``history_memory_budget(device)`` (a campaign is refused before anything runs)."""
    need = history_bytes_per_system(float(tau), float(dt), int(M))
    budget = history_memory_budget(resolve_device(device))
    if need > budget:
        raise ValueError(
            f"tau = {tau!r} with {M} agents per system needs {need} bytes of delay history per system, "
            f"more than the {budget} bytes available on {device}; shorten tau, raise dt or use fewer agents"
        )
    return int(need)


def split_by_bytes(need: np.ndarray, budget: int) -> list[np.ndarray]:
    """Consecutive groups of systems whose summed ``need`` [S] (bytes) stays within ``budget``.

    ValueError naming the bytes when one system alone exceeds it (checked before anything runs).
    """
    need = np.asarray(need, dtype=np.int64)
    if need.size and need.max() > budget:
        raise ValueError(
            f"one system's delay history needs {int(need.max())} bytes, more than the {int(budget)} bytes "
            "available on the device; shorten tau, raise dt or use fewer agents"
        )
    # host planning before any launch, one step per group (not per system): each group runs to
    # the last system whose cumulative need stays within the budget from the group's start
    cum = np.concatenate([[0], np.cumsum(need)])
    out: list[np.ndarray] = []
    start = 0
    while start < need.size:
        end = max(int(np.searchsorted(cum, cum[start] + budget, side="right")) - 1, start + 1)
        out.append(np.arange(start, end))
        start = end
    return [o for o in out if o.size]


def _merge(parts: list[tuple[np.ndarray, dict]], S: int, slot: np.ndarray) -> dict[str, np.ndarray]:
    """Reassemble per-subset kernel outputs (rows of the batch) into whole-batch arrays."""
    first = parts[0][1]
    out = {k: np.zeros((S,) + first[k].shape[1:], first[k].dtype) for k in ("features", "x", "v")}
    n_slots = max(int(slot.max(initial=-1)) + 1, 1)
    for k in ("snap_x", "snap_v"):
        out[k] = np.zeros((n_slots,) + first[k].shape[1:], first[k].dtype)
    out["exit_index"] = np.full(S, -1, dtype=np.int32)  # the delay kernel has no early exit
    out["exit_kind"] = np.zeros(S, dtype=np.int32)
    for rows, part in parts:
        for k in ("features", "x", "v"):
            out[k][rows] = part[k]
        for k in ("exit_index", "exit_kind"):
            if k in part:
                out[k][rows] = part[k]
        own = slot[rows][slot[rows] >= 0]
        for k in ("snap_x", "snap_v"):
            out[k][own] = part[k][own]
    return out
