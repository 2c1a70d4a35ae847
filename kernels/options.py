"""What the kernels accept and how much memory they take, in plain Python (no Warp import).

The layers above validate their input against these (``sweepengine.specs``, the campaign reader)
without loading Warp, and the kernels size their buffers with the same functions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LANES", "MAX_RATIO_TERM", "PAIR_LOOPS", "exponent_ratio", "history_bytes_per_system", "history_length",
           "lag_steps"]  # fmt: skip

#: the integrator's pair loop (kernels/collide.py): "all", every ordered pair i != j summed by its
#: receiving agent; "serial", the CPU path: a thread per system, Newton's third law
#: (kernels/serial.py, CPU only); "tiles", Newton's third law: each unordered pair once, systems
#: in whole warps, or packed up to 32 agents (kernels/tiles.py; warp tiles on a CPU emulated, for
#: checking only). A block "newton" loop with atomics was measured slower on the GPU and removed.
PAIR_LOOPS: tuple[str, ...] = ("all", "serial", "tiles")

#: lanes per agent the block integrator is built for (kernels/collide.py ``integrate_kernel``;
#: kernels/launch.py ``lanes_per_agent`` chooses among them for a batch)
LANES: tuple[int, ...] = (1, 2, 4)

#: the largest p and q of ``exponent_ratio``: the fast build's pair force then costs one exponential
#: and max(p, q) - 1 multiplications instead of two exponentials (kernels/collide.py)
MAX_RATIO_TERM = 8


def exponent_ratio(l: float, max_term: int = MAX_RATIO_TERM) -> tuple[int, int] | None:  # noqa: E741
    """(p, q), smallest q first, with 1/l = p/q to float32 precision and p, q <= max_term; else None.

    Then the Morse potential's two exponentials are powers of one, u = e^{-r/q}:
    e^{-r} = u^q and e^{-r/l} = u^p. For the paper's l = 0.75 that is (4, 3). "To float32
    precision" means |p l / q - 1| <= 2^-24, within the rounding of l itself in the kernel, so
    the ratio form has the physics of the two-exponential form.
    """
    l = float(l)  # noqa: E741
    if not (np.isfinite(l) and l > 0):
        return None
    inv = 1.0 / l
    for q in range(1, max_term + 1):
        p = round(inv * q)
        if 1 <= p <= max_term and abs(p * l / q - 1.0) <= 2.0**-24:
            return int(p), int(q)
    return None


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
