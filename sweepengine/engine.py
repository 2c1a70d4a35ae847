"""The engine: turn a ``CollisionBatch`` into a ``BatchResult`` on a Warp device.

One entry point, ``simulate(batch)``: relax each swarm's flock in isolation (``relax_flocks``),
place the two flocks with the collision geometry (``geometry.place_swarms``), integrate every
system in one kernel launch (``integrate``) and return NumPy arrays. Warp is imported lazily, so
that importing ``sweepengine`` (and the analysis layer above it) never needs Warp.

Segments: given ``on_segment``, ``integrate`` runs the time loop as several launches of the same
kernel, each resuming from the previous one's final state (``x_out``/``v_out``) and covering a run
of save points, so that a caller hears about progress (and can abandon the batch by raising from
the callback) every ``segment_seconds`` or so. A launch starts with the feature record of its
initial state, which is the previous launch's last record recomputed from the same float32 state,
so it is dropped; a diverged system is frozen and its record says so again at every launch start.
The segmented result equals the single launch's bit for bit (tests/test_progress.py).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sweepengine.features import FEATURE_NAMES, INDEX
from sweepengine.geometry import place_swarms
from sweepengine.seeds import swarm_seeds
from sweepengine.specs import CollisionBatch, check_device, steps_of


@functools.cache
def _kernels(cuda: bool = False):
    import sweepengine.kernels.collide as collide
    from sweepengine.kernels.runtime import init_warp

    init_warp(cuda=cuda)
    if tuple(collide.FEATURE_NAMES) != FEATURE_NAMES:
        raise RuntimeError("sweepengine.kernels.collide.FEATURE_NAMES no longer mirrors sweepengine.features")
    return collide


def resolve_device(device: str) -> str:
    """Check a device name against Warp's devices; ValueError naming 'device' if unknown."""
    check_device(device)
    import warp as wp

    _kernels(cuda=device.startswith("cuda"))
    known = {d.alias for d in wp.get_devices()}
    if device == "cuda":
        device = "cuda:0"
    if device not in known:
        raise ValueError(f"device={device!r} is not available here (Warp sees: {', '.join(sorted(known))})")
    return device


def cuda_device_count() -> int:
    """How many CUDA devices Warp sees here."""
    import warp as wp

    _kernels(cuda=True)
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
    snapshot_times; relax_residual [S, 2] max |F| left in each swarm's relaxed flock.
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

    def feature(self, name: str) -> np.ndarray:
        """Time series [S, K] of one feature."""
        return self.features[..., INDEX[name]]

    @property
    def final(self) -> np.ndarray:
        """Feature record at the last save point [S, F]."""
        return self.features[:, -1]


def relax_flocks(n: np.ndarray, C: np.ndarray, l: np.ndarray, seed: np.ndarray, *, iterations: int, device: str):
    """Relaxed centred flock shapes [K, max n, 2] and residual max|F| [K] for K swarms."""
    return _kernels().relax(
        np.asarray(n), np.asarray(C), np.asarray(l), np.asarray(seed), n_iter=iterations, device=resolve_device(device)
    )


def prepare_initial_state(batch: CollisionBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Initial x, v [S, M, 2] of every system and the relaxation residuals [S, 2]."""
    S = batch.size
    seed_a, seed_b = swarm_seeds(batch.seed)
    n = np.concatenate([batch.n_a, batch.n_b])
    shapes, residual = relax_flocks(
        n,
        np.concatenate([batch.C, batch.C]),
        np.concatenate([batch.l, batch.l]),
        np.concatenate([seed_a, seed_b]),
        iterations=batch.relax_iterations,
        device=batch.device,
    )
    M = int((batch.n_a + batch.n_b).max())
    x, v = place_swarms(
        shapes[:S], shapes[S:], batch.n_a, batch.n_b, batch.theta, batch.D, batch.flock_speed_a, batch.flock_speed_b, M
    )
    return x, v, np.stack([residual[:S], residual[S:]], axis=1)


def per_agent(value_a: np.ndarray, value_b: np.ndarray, n_a: np.ndarray, M: int) -> np.ndarray:
    """[S, M] array holding value_a on swarm A's slots and value_b elsewhere."""
    return np.where(np.arange(M)[None, :] < n_a[:, None], value_a[:, None], value_b[:, None])


#: a segment callback: (save intervals done, save intervals in all) after each launch; raising
#: from it abandons the batch
SegmentCallback = Callable[[int, int], None]


def simulate(
    batch: CollisionBatch, *, on_segment: SegmentCallback | None = None, segment_seconds: float = 1.0
) -> BatchResult:
    """Run every collision of ``batch`` and return its features (and snapshots).

    on_segment: run the time loop in segments of about ``segment_seconds`` of wall time each and
    call ``on_segment(done, total)`` (save intervals) after each (module docstring); None: one launch.
    """
    x0, v0, residual = prepare_initial_state(batch)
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
        on_segment=on_segment,
        segment_seconds=segment_seconds,
    )
    return BatchResult(**{**result.__dict__, "relax_residual": residual})


def _segmented(
    args: tuple, limit: np.ndarray, dt: float, n_saves: int, launch: dict, on_segment, segment_seconds: float
) -> dict[str, np.ndarray]:
    """The kernel's outputs for ``n_saves`` save points, computed as several resuming launches.

    A segment spans a whole number of snapshot strides (so that every launch starts on a snapshot
    save point and the kernel's local snapshot index maps onto the global one); its length adapts
    to the measured wall time per save interval, starting at one stride.
    """
    stride = int(launch["snapshot_stride"])
    total = n_saves - 1  # save intervals to integrate
    x, v = args[0], args[1]
    feats, snap_x, snap_v = [], [], []
    done, length = 0, stride
    while done < total:
        m = min(length, total - done)
        t0 = time.perf_counter()
        out = _kernels().integrate(x, v, *args[2:], limit, dt=dt, n_saves=m + 1, **launch)
        elapsed = time.perf_counter() - t0
        first = 0 if done == 0 else 1  # later launches repeat the previous last record / snapshot
        feats.append(out["features"][:, first:])
        snap_x.append(out["snap_x"][:, first:])
        snap_v.append(out["snap_v"][:, first:])
        x, v = out["x"], out["v"]
        done += m
        per_interval = max(elapsed / m, 1e-9)
        length = max(stride, int(segment_seconds / per_interval) // stride * stride)
        on_segment(done, total)
    return {
        "features": np.concatenate(feats, axis=1),
        "snap_x": np.concatenate(snap_x, axis=1),
        "snap_v": np.concatenate(snap_v, axis=1),
        "x": x,
        "v": v,
    }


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
    on_segment: SegmentCallback | None = None,
    segment_seconds: float = 1.0,
) -> BatchResult:
    """Integrate given initial states: the engine below ``simulate``, for tests and replay twins.

    x0, v0 [S, M, 2]; alpha, lam [S, M] per agent; n_a, n_b, beta, C, l [S]. Records features
    every ``save_every`` steps (t = 0 included); n_steps must be a multiple of save_every.
    fast_math selects the kernel's CUDA --use_fast_math build (same results as accurate on CPU).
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
    args = (x0, v0, alpha, lam, n_a, n_b, per_sys["beta"], per_sys["C"], per_sys["l"])
    limit = np.minimum(per_sys["speed_limit"], np.finfo(np.float32).max)
    launch = dict(
        save_every=save_every,
        snapshot_slot=slot,
        snapshot_stride=snapshot_stride,
        device=resolve_device(device),
        fast_math=bool(fast_math),
    )
    if on_segment is None or n_saves <= 1:
        out = _kernels().integrate(*args, limit, dt=dt, n_saves=n_saves, **launch)
    else:
        out = _segmented(args, limit, dt, n_saves, launch, on_segment, segment_seconds)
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
    )
