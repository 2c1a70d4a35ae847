"""Host-side buffers of the integrator kernels (kernels/collide.py, kernels/delay.py): the
shared leading inputs in the kernels' order, the zeroed record outputs, and the device memory a
system needs. NumPy in, Warp arrays on the current device out."""

from __future__ import annotations

import numpy as np
import warp as wp

__all__ = [
    "FEATURE_NAMES",
    "N_FEATURES",
    "bytes_per_system",
    "device_array",
    "device_vec2",
    "leading_inputs",
    "record_buffers",
]

# Columns of the per-system feature record, in order. This mirrors
# ``sweepengine.features.FEATURE_NAMES`` (the NumPy definition, the single source of truth);
# ``tests/test_features.py`` holds the two equal, and the engine refuses to run if they differ.
FEATURE_NAMES: tuple[str, ...] = (
    "com_a_x",
    "com_a_y",
    "com_b_x",
    "com_b_y",
    "vel_a_x",
    "vel_a_y",
    "vel_b_x",
    "vel_b_y",
    "polarization",
    "polarization_a",
    "polarization_b",
    "angular_momentum",
    "separation",
    "com_speed",
    "mean_speed",
    "max_speed",
    "finite",
)
N_FEATURES = len(FEATURE_NAMES)


def bytes_per_system(M: int, n_saves: int, pair_loop: str = "all") -> int:
    """Device memory one system needs in ``integrate``: inputs, outputs and the feature record.

    Per agent: x0, v0, x_out, v_out and the early-exit state x_exit, v_swarm (in and out), eight
    vec2, and alpha, lam (float); fourteen per-system scalars (n_a, n_b, beta, C, l, speed_limit,
    snapshot_slot, exit_distance, exit_start, exit_kind and exit_streak in and out, exit_index); features
    [S, n_saves, N_FEATURES] float32. Nothing scales with M^2 (pairs live in registers).
    pair_loop "serial" adds its scratch [S, 5 M] vec2.
    """
    scratch = 10 if pair_loop == "serial" else 0  # floats per agent
    return 4 * (M * (8 * 2 + 2 + scratch) + 14 + n_saves * N_FEATURES)


def device_vec2(a) -> wp.array:
    """[..., 2] float32 as a vec2 array on the current device."""
    return wp.array(np.ascontiguousarray(a, dtype=np.float32), dtype=wp.vec2)


def device_array(a, dtype=np.float32) -> wp.array:
    """``a`` as a contiguous ``dtype`` array on the current device."""
    return wp.array(np.ascontiguousarray(a, dtype=dtype))


def leading_inputs(x0, v0, alpha, lam, n_a, n_b, beta, C, l, speed_limit, dt: float, n_saves: int,
                   save_every: int, snapshot_slot: np.ndarray, snapshot_stride: int) -> list:  # fmt: skip
    """The first 17 inputs of every integrator kernel (``integrate_collisions``, kernels/delay.py's),
    in their order, as arrays on the current device: the state, the per-agent and per-system
    parameters, the time grid, the snapshot slots, and S, M."""
    S, M = x0.shape[:2]
    return [
        device_vec2(x0),
        device_vec2(v0),
        device_array(alpha),
        device_array(lam),
        device_array(n_a, np.int32),
        device_array(n_b, np.int32),
        device_array(beta),
        device_array(C),
        device_array(l),
        device_array(speed_limit),
        float(dt),
        int(n_saves),
        int(save_every),
        device_array(snapshot_slot, np.int32),
        int(snapshot_stride),
        int(S),
        int(M),
    ]


def record_buffers(S: int, M: int, n_saves: int, snapshot_slot: np.ndarray, snapshot_stride: int) -> dict:
    """The zeroed outputs every integrator kernel writes, on the current device: ``features``
    [S, n_saves, N_FEATURES], ``snap_x``/``snap_v`` [n_slots, n_snap_times, M] vec2, ``x``/``v`` [S, M] vec2."""
    n_slots = int(max(snapshot_slot.max(initial=-1) + 1, 1))
    n_snap_t = (n_saves - 1) // snapshot_stride + 1
    return {
        "features": wp.zeros((S, n_saves, N_FEATURES), dtype=float),
        "snap_x": wp.zeros((n_slots, n_snap_t, M), dtype=wp.vec2),
        "snap_v": wp.zeros((n_slots, n_snap_t, M), dtype=wp.vec2),
        "x": wp.zeros((S, M), dtype=wp.vec2),
        "v": wp.zeros((S, M), dtype=wp.vec2),
    }
