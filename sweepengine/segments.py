"""The engine's time loop as several resuming launches: progress, and compaction of live systems.

``run_segments`` runs one batch's time loop as a sequence of launches of the integrator
(``kernels.collide.integrate``), each resuming from the previous one's final state and early-exit
state. Two reasons to segment: a caller hears about progress every ``segment_seconds`` or so
(``on_segment``), and compaction: each launch after the first places the systems still
integrating at the front of its grid. The device's block scheduler spreads a launch's blocks over
its streaming multiprocessors, the first ones one to each, so the collisions still running (mills,
bound orbits) then share the multiprocessors evenly instead of as the batch order placed them,
some four to one, some none; in a batch of one device wave the wave ends with its most crowded
multiprocessor (bench/README.md, "Compaction"). A system's numbers do not depend on where it runs
(the kernel integrates it from its own inputs alone), so the records are the single launch's bit
for bit, in the batch's order (tests/test_engine.py, tests/test_early_exit.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from sweepengine.features import INDEX

__all__ = ["live_first", "run_segments"]

#: a segment callback: (save intervals done, save intervals in all) after each launch; raising
#: from it abandons the batch
SegmentCallback = Callable[[int, int], None]


def run_segments(
    integrate: Callable[..., dict],
    args: tuple,
    launch: dict,
    on_segment: SegmentCallback | None,
    segment_seconds: float,
    compact_segments: int = 0,
) -> dict:
    """The kernel's outputs for ``launch["n_saves"]`` save points, as several resuming launches.

    ``integrate``: ``kernels.collide.integrate``; ``args``: its positional arguments (x0, v0
    first). A segment spans a whole number of snapshot strides, so that every launch starts on a
    snapshot save point and the kernel's local snapshot index maps onto the global one. With
    ``on_segment``, the length adapts to the measured wall time per save interval, starting at
    one stride, and ``on_segment(done, total)`` follows each launch. With ``compact_segments``
    K > 0, no segment is longer than 1/K of the run, and every launch after the first places the
    systems still integrating first (compaction, module docstring). A later launch resumes the
    early-exit state too (the kernel's ``resume``), so the result is the single launch's bit for
    bit, in the batch's own order.
    """
    stride = int(launch["snapshot_stride"])
    n_saves = int(launch["n_saves"])
    total = n_saves - 1  # save intervals to integrate
    cap = total if compact_segments <= 0 else max(stride, -(-total // (compact_segments * stride)) * stride)
    x, v = args[0], args[1]
    # the records go straight into arrays of the whole run's length (features: a record per save
    # point; snapshots: one per stride, every segment but the last spanning whole strides), so that
    # the host holds one copy of the run's records and one segment's, not every segment's and then
    # their concatenation (bench/README.md "Segmenting the time loop")
    lengths = {"features": total + 1, "snap_x": total // stride + 1, "snap_v": total // stride + 1}
    records: dict[str, np.ndarray] = {}
    filled = dict.fromkeys(lengths, 0)
    out = None
    done = 0
    length = stride if on_segment is not None else cap
    while done < total:
        m = min(length, cap, total - done)
        order = None if out is None or compact_segments <= 0 else live_first(out)
        t0 = time.perf_counter()
        out = _permuted_launch(integrate, x, v, args[2:], launch | {"n_saves": m + 1}, out, done, order)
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
        if on_segment is not None:
            per_interval = max(elapsed / m, 1e-9)
            length = max(stride, int(segment_seconds / per_interval) // stride * stride)
            on_segment(done, total)
    assert filled == lengths, (filled, lengths)
    return {
        **records,
        "x": x,
        "v": v,
        "exit_index": out["exit_index"],
        "exit_kind": out["exit_kind"],
    }


#: the kernel's per-system outputs a resumed launch reads back (``kernels.collide.integrate``'s resume)
_PER_SYSTEM_OUT = ("features", "x", "v", "exit_index", "exit_kind", "exit_streak", "x_exit", "v_swarm")
_RESUMED = ("exit_index", "exit_kind", "exit_streak", "x_exit", "v_swarm")


def live_first(out: dict) -> np.ndarray | None:
    """The order of the next launch's systems: those still integrating (not exited, finite) first,
    each group in batch order; None when they already come first."""
    live = (out["exit_index"] < 0) & (out["features"][:, -1, INDEX["finite"]] != 0.0)
    if not live.any() or live.all() or not np.any(np.diff(live.astype(np.int8)) > 0):
        return None  # nothing to move: no exited system lies before a live one
    return np.argsort(~live, kind="stable")


def _permuted_launch(
    integrate: Callable[..., dict], x, v, rest: tuple, launch: dict, resume: dict | None, k_start: int, order
) -> dict:
    """One resuming launch with the systems in ``order`` (None: batch order); outputs in batch order.

    The kernel integrates each system in its own block slot from its own inputs alone, so the order
    changes where a system runs on the device, never its numbers."""
    if order is None:
        return integrate(x, v, *rest, **launch, resume=resume, k_start=k_start)
    per = {"snapshot_slot": launch["snapshot_slot"][order]}  # slots stay global: snapshots need no reordering
    if launch.get("exit_distance") is not None:
        per["exit_distance"] = launch["exit_distance"][order]
    res = None if resume is None else {k: resume[k][order] for k in _RESUMED}
    part = integrate(x[order], v[order], *(a[order] for a in rest), **(launch | per), resume=res,
                                k_start=k_start)  # fmt: skip
    back = dict(part)
    for k in _PER_SYSTEM_OUT:
        if k in part:
            back[k] = np.empty_like(part[k])
            back[k][order] = part[k]
    return back
