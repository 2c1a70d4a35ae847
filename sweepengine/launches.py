"""A batch's time loop as several launches of the integrator, each resuming the previous one.

``kernels.collide.integrate`` can resume a run (``resume``: the previous launch's outputs,
``k_start``: the run's save point of the launch's first record) and continues it bit for bit,
early exit included: the kernel takes over the exit state and the merged-flock streak. A launch
starts with the feature record of its initial state, which is the previous launch's last record
recomputed from the same float32 state, so it is dropped. A diverged system is frozen, and its
record says so again at every launch start. ``engine.integrate`` runs a batch in one launch, or,
given a progress callback, ``segmented``: launches of about ``segment_seconds`` of wall time each,
with the callback after each (a campaign's progress line; raising from the callback abandons the
batch). The segmented result is the single launch's bit for bit (tests/test_progress.py,
tests/test_early_exit.py).

(A one-wave CUDA batch with early exit was also run as four launches that put the systems still
integrating first, to spread a λ_min search round's mills over the SMs once its scattered
collisions had exited. The rounds integrated no faster: 1.13 s against 1.11 s in one launch,
H200, 2026-12-24 14:53; bench/README.md "Blosc store, rebalancing, the packed loop measured".
It was removed.)
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

#: a segment callback: (save intervals done, save intervals in all) after each launch; raising
#: from it abandons the batch
SegmentCallback = Callable[[int, int], None]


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
