"""A batch's time loop as several launches of the integrator, each resuming the previous one.

``kernels.collide.integrate`` can resume a run (``resume``: the previous launch's outputs,
``k_start``: the run's save point of the launch's first record) and continues it bit for bit,
early exit included: the kernel takes over the exit state and the merged-flock streak. A launch
starts with the feature record of its initial state, which is the previous launch's last record
recomputed from the same float32 state, so it is dropped. A diverged system is frozen, and its
record says so again at every launch start. ``engine.integrate`` runs a batch in one of three ways:

- one launch (the default);
- ``segmented``: launches of about ``segment_seconds`` of wall time each, with a progress callback
  after each (a campaign's progress line; raising from the callback abandons the batch);
- ``rebalanced``: a batch that fits the CUDA device in one wave, with early exit, in
  ``REBALANCE_LAUNCHES`` launches that put the systems still integrating first.

Each gives the single launch's records bit for bit (tests/test_progress.py,
tests/test_early_exit.py, tests/test_rebalance.py).

Why rebalance: CUDA hands a launch's blocks to its SMs in index order, one round of the SMs at a
time, so a one-wave batch's systems stay on the SMs the launch put them on. A λ_min search round
(512 collisions of N = 100 + 100, four to an SM) runs until its slowest SM is done, and its
scattered collisions exit early while its mills run to T. An SM that drew four mills then runs
them four to the SM to the end, while SMs whose systems exited idle. A later launch that puts
the systems still integrating first spreads them over all the SMs, about two to an SM. A system's
arithmetic does not depend on its row in the batch (no block mixes two systems' sums), so the
reordering changes no bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

#: a segment callback: (save intervals done, save intervals in all) after each launch; raising
#: from it abandons the batch
SegmentCallback = Callable[[int, int], None]
#: launches of a rebalanced batch (``rebalanced``), at equal numbers of save intervals; 1: off
REBALANCE_LAUNCHES = 4
#: the launch keywords that hold one value per system (reordered with the systems)
PER_SYSTEM_KEYWORDS = ("snapshot_slot", "exit_distance")


def segmented(
    kernel: Callable[..., dict], args: tuple, launch: dict, on_segment: SegmentCallback, segment_seconds: float
) -> dict:
    """The kernel's outputs for ``launch["n_saves"]`` save points, as several resuming launches.

    ``kernel``: ``kernels.collide.integrate``; ``args``: its positional arguments (x0, v0 first).
    A segment spans a whole number of snapshot strides (so that every launch starts on a snapshot
    save point and the kernel's local snapshot index maps onto the global one); its length adapts
    to the measured wall time per save interval, starting at one stride.
    """
    stride = int(launch["snapshot_stride"])
    n_saves = int(launch["n_saves"])
    total = n_saves - 1  # save intervals to integrate
    x, v = args[0], args[1]
    # the records go straight into arrays of the whole run's length (features: a record per save
    # point; snapshots: one per stride, every segment but the last spanning whole strides), so that
    # the host holds one copy of the run's records and one segment's, not every segment's and then
    # their concatenation (bench/README.md "Segmenting the time loop")
    lengths = {"features": total + 1, "snap_x": total // stride + 1, "snap_v": total // stride + 1}
    records: dict[str, np.ndarray] = {}
    filled = dict.fromkeys(lengths, 0)
    out = None
    done, length = 0, stride
    while done < total:
        m = min(length, total - done)
        t0 = time.perf_counter()
        out = kernel(x, v, *args[2:], **(launch | {"n_saves": m + 1}), resume=out, k_start=done)
        elapsed = time.perf_counter() - t0
        first = 0 if done == 0 else 1  # later launches repeat the previous last record / snapshot
        for key, n in lengths.items():
            part = out[key][:, first:]
            if key not in records:
                records[key] = np.empty((part.shape[0], n, *part.shape[2:]), part.dtype)
            records[key][:, filled[key] : filled[key] + part.shape[1]] = part
            filled[key] += part.shape[1]
        x, v = out["x"], out["v"]
        done += m
        per_interval = max(elapsed / m, 1e-9)
        length = max(stride, int(segment_seconds / per_interval) // stride * stride)
        on_segment(done, total)
    assert filled == lengths, (filled, lengths)
    return {**records, "x": x, "v": v, "exit_index": out["exit_index"], "exit_kind": out["exit_kind"]}


def rebalances(launch: dict, S: int, M: int, early_exit: bool, slot: np.ndarray) -> bool:
    """Whether ``engine.integrate`` runs a batch ``rebalanced``: on CUDA, with early exit, no
    snapshots, more save intervals than launches and at most one wave of systems
    (``kernels.launch.resident_systems`` of the default loop's launch shape, the build's registers)."""
    if REBALANCE_LAUNCHES <= 1 or not early_exit or np.any(slot >= 0) or launch["n_saves"] - 1 < REBALANCE_LAUNCHES:
        return False
    import warp as wp

    device = wp.get_device(launch["device"])
    if not device.is_cuda:
        return False
    from sweepengine.kernels.collide import register_cap
    from sweepengine.kernels.launch import resident_systems

    return S <= resident_systems(M, device.sm_count, register_cap(launch["fast_math"]))


def rebalanced(kernel: Callable[..., dict], args: tuple, launch: dict, launches: int) -> dict:
    """The kernel's outputs for ``launch["n_saves"]`` save points as ``launches`` resuming launches
    of equal numbers of save intervals, each later one with the systems still integrating first
    (in batch order; module docstring). ``kernel``, ``args``: as ``segmented``; no snapshots."""
    S = args[0].shape[0]
    total = int(launch["n_saves"]) - 1
    bounds = np.unique(np.linspace(0, total, launches + 1).round().astype(np.int64))
    rows = np.arange(S)  # the batch's system in each row of the launches
    args, launch = tuple(args), dict(launch)
    features = None
    out: dict | None = None
    for done, end in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        out = kernel(*args, **(launch | {"n_saves": end - done + 1}), resume=out, k_start=done)
        first = 0 if done == 0 else 1  # later launches repeat the previous last record
        part = out["features"][:, first:]
        if features is None:
            features = np.empty((S, total + 1, part.shape[2]), part.dtype)
        features[rows, done + first : end + 1] = part
        if end == total:
            break
        order = np.argsort(out["exit_index"] >= 0, kind="stable")  # still integrating first
        rows = rows[order]
        out = {k: a[order] for k, a in out.items() if k not in ("features", "snap_x", "snap_v")}
        args = (out["x"], out["v"], *(a[order] for a in args[2:]))
        launch |= {k: launch[k][order] for k in PER_SYSTEM_KEYWORDS if launch.get(k) is not None}
    back = np.argsort(rows)  # row of each system of the batch
    final = {k: out[k][back] for k in ("x", "v", "exit_index", "exit_kind")}
    return {"features": features, **final, "snap_x": out.get("snap_x"), "snap_v": out.get("snap_v")}
