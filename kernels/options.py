"""What the kernels accept and how much memory they take, in plain Python (no Warp import).

The layers above validate their input against these (``sweepengine.specs``, the campaign reader)
without loading Warp, and the kernels size their buffers with the same functions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PAIR_LOOPS", "history_bytes_per_system", "history_length", "lag_steps"]

#: the integrator's pair loop (kernels/collide.py): "all", every ordered pair i != j summed by its
#: receiving agent; "serial", the CPU path: a thread per system, Newton's third law
#: (kernels/serial.py, CPU only). A block "newton" loop was measured slower on the GPU and removed.
PAIR_LOOPS: tuple[str, ...] = ("all", "serial")


def lag_steps(tau, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """tau = (lag + frac) dt per system [S]: integer lag and frac in [0, 1) (within 1e-9 of a step: 0)."""
    r = np.asarray(tau, dtype=np.float64) / dt
    near = np.round(r)
    lag = np.where(np.abs(r - near) <= 1e-9 * np.maximum(1.0, r), near, np.floor(r))
    return lag.astype(np.int64), np.maximum(r - lag, 0.0)


def history_length(tau, dt: float) -> np.ndarray:
    """Delay ring-buffer entries per system [S]: ceil(tau/dt) + 1, 0 without delay (kernels/delay.py)."""
    lag, frac = lag_steps(tau, dt)
    return np.where(np.asarray(tau) > 0, lag + np.where(frac > 0, 2, 1), 0).astype(np.int64)


def history_bytes_per_system(tau, dt: float, M: int) -> np.ndarray | int:
    """Device memory of the delay history [S] (or one int for a scalar tau):
    (ceil(tau/dt) + 1) entries x M agents x (x, v) float32 vec2 = 16 bytes per agent and entry."""
    out = history_length(tau, dt) * int(M) * 16
    return int(out) if np.ndim(out) == 0 else out
