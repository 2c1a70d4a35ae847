"""Frozen, validated descriptions of work for the engine.

``CollisionBatch`` describes S independent two-swarm collisions (docs/physics.md §1–2): per-system
parameters as arrays of shape [S] (batch axis first), the time grid shared by the batch. It is
validated on construction: a bad value raises ``ValueError`` naming the field.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from sweepengine.kernels.options import LANES, PAIR_LOOPS, history_bytes_per_system, history_length, lag_steps  # noqa: F401 (re-exported)

_DEVICE = re.compile(r"^(cpu|cuda|cuda:\d+)$")

#: per-system array fields of a CollisionBatch, with their dtype and lower bound (inclusive flag)
PER_SYSTEM_FIELDS: dict[str, tuple[type, float | None, bool]] = {
    "n_a": (np.int64, 1, True),
    "n_b": (np.int64, 1, True),
    "alpha_a": (np.float64, 0.0, True),
    "alpha_b": (np.float64, 0.0, True),
    "lam_a": (np.float64, 0.0, True),
    "lam_b": (np.float64, 0.0, True),
    "beta": (np.float64, 0.0, False),
    "C": (np.float64, 0.0, False),
    "l": (np.float64, 0.0, False),
    "theta": (np.float64, None, True),
    "D": (np.float64, 0.0, False),
    "seed": (np.uint64, 0, True),
    "tau": (np.float64, 0.0, True),
    "noise": (np.float64, 0.0, True),
}
#: how far the communication delay reaches (docs/delay-noise.md §1): every pair, or across swarms only
DELAY_SCOPES: tuple[str, ...] = ("all", "inter")


def steps_of(duration: float, dt: float, name: str) -> int:
    """duration / dt as an integer step count, or ValueError naming ``name``."""
    k = duration / dt
    if not math.isfinite(k) or abs(k - round(k)) > 1e-6 * max(1.0, abs(k)) or round(k) < 1:
        raise ValueError(f"{name}={duration!r} is not a positive whole multiple of dt={dt!r}")
    return int(round(k))


def check_pair_loop(pair_loop: str, device: str) -> str:
    """One of ``PAIR_LOOPS``, and "serial" (a thread per system) only on the CPU; else ValueError."""
    if pair_loop not in PAIR_LOOPS:
        raise ValueError(f"pair_loop={pair_loop!r} is not one of {', '.join(map(repr, PAIR_LOOPS))}")
    if pair_loop == "serial" and device != "cpu":
        raise ValueError(f"pair_loop='serial' runs on the CPU only, not on device {device!r}")
    return pair_loop


def check_seeds(raw) -> np.ndarray:
    """Engine seeds as exact uint64 (whole numbers in [0, 2**64), a scalar or 1-D); else ValueError.

    Integers keep all 64 bits (a float64 would round seeds above 2**53, and splitmix64 seeds are
    spread over the whole range).
    """
    try:
        a = np.asarray(raw)
        if a.dtype.kind == "f":
            if not np.all(np.isfinite(a)) or np.any(a != np.round(a)) or np.any((a < 0) | (a >= 2.0**64)):
                raise ValueError
        elif a.dtype.kind == "i":
            if np.any(a < 0):
                raise ValueError
        elif a.dtype.kind != "u":
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"seed must be whole numbers in [0, 2**64), got {raw!r}") from None
    if a.ndim > 1:
        raise ValueError(f"seed must be a scalar or a 1-D array, got shape {a.shape}")
    return a.astype(np.uint64)


def check_device(device: str) -> str:
    """'cpu', 'cuda' or 'cuda:N' (whether it exists is checked where Warp is loaded)."""
    if not isinstance(device, str) or not _DEVICE.match(device):
        raise ValueError(f"device={device!r} is not one of 'cpu', 'cuda', 'cuda:N'")
    return device


def check_delay(tau, dt: float, delay_scope: str) -> None:
    """ValueError unless every tau is 0 or >= dt and delay_scope is one of ``DELAY_SCOPES``.

    0 < tau < dt would put the delayed state inside the step being taken (the method of steps
    needs completed steps only).
    """
    tau = np.asarray(tau, dtype=np.float64)
    bad = (tau > 0) & (tau < dt * (1 - 1e-9))
    if np.any(bad):
        raise ValueError(f"tau={float(tau[bad].min())!r} is below dt={dt!r} (tau must be 0 or >= dt)")
    if delay_scope not in DELAY_SCOPES:
        raise ValueError(f"delay_scope={delay_scope!r} is not one of {', '.join(DELAY_SCOPES)}")


@dataclass(frozen=True)
class CollisionBatch:
    """S two-swarm collisions sharing one time grid.

    Per-system fields (scalars broadcast to [S]): n_a, n_b agents per swarm; alpha_a, alpha_b
    self-propulsion and lam_a, lam_b coupling of each swarm's agents; beta friction; C, l Morse
    repulsion strength and length (attraction length 1); theta collision angle (rad, 0 head-on);
    D initial distance of the centres of mass; seed (flock shapes). Time: T total, dt step,
    save_interval between feature records (all in model time units; T and save_interval whole
    multiples of dt, T a whole multiple of save_interval). fast_math: relax the flocks and
    integrate with the kernels' CUDA --use_fast_math builds (approximate exp/sqrt/division; on CPU
    only a rearranged arithmetic; accuracy against the NumPy reference and the relaxation's float64
    residuals in bench/README.md). early_exit: a system whose swarms
    can no longer interact stops integrating and its remaining records follow the rigid-translation
    continuation (kernels/exit.py, docs/physics.md §3); False integrates every system to T (systems
    with a delay or noise always integrate to T). tau: communication delay (0, or at least dt) and
    noise: acceleration-noise intensity D_xi >= 0, per system; delay_scope "all" (every pair
    delayed) or "inter" (only pairs across the two swarms); docs/delay-noise.md. relax_iterations
    caps the FIRE iterations of each flock's relaxation, which stops earlier once max|F| <
    engine.RELAX_TOLERANCE (measured: at most ~1500 at N = 400). pair_loop: "all" (default: every
    ordered pair summed by its receiving agent) or "serial" (CPU only: a thread per system, each
    pair once, the default's results bit for bit; kernels/serial.py) or "tiles" (each pair once in
    warp tiles, or packed for at most 32 agents, kernels/tiles.py: for CUDA; a CPU runs the warp
    tiles emulated, for checking); systems with a delay or noise always use "all". lanes: lanes
    per agent on CUDA, each summing a part of its agent's pairs
    (kernels/launch.py): 1 (the default: a system's records are its own whatever batch it is in),
    2 or 4 (2 x M or 4 x M at most MAX_BLOCK threads), or None: as many as the batch's size leaves
    room for on the device (``launch.lanes_per_agent``; the λ_min search's rounds), so that the
    records of a system depend at round-off on how many share its batch. The CPU uses one lane.
    """

    n_a: np.ndarray
    n_b: np.ndarray
    alpha_a: np.ndarray
    alpha_b: np.ndarray
    lam_a: np.ndarray
    lam_b: np.ndarray
    beta: np.ndarray
    C: np.ndarray
    l: np.ndarray  # noqa: E741 - the paper's name for the repulsion length
    theta: np.ndarray
    D: np.ndarray
    seed: np.ndarray
    T: float
    dt: float
    save_interval: float
    device: str = "cpu"
    snapshot_systems: tuple[int, ...] = ()
    snapshot_interval: float | None = None
    relax_iterations: int = 3000
    speed_limit_factor: float = 10.0
    fast_math: bool = False
    early_exit: bool = True
    tau: np.ndarray = 0.0
    noise: np.ndarray = 0.0
    delay_scope: str = "all"
    pair_loop: str = "all"
    lanes: int | None = 1

    def __post_init__(self) -> None:
        arrays = {}
        for name, (dtype, low, inclusive) in PER_SYSTEM_FIELDS.items():
            raw = getattr(self, name)
            if name == "seed":
                arrays[name] = check_seeds(raw)
                continue
            try:
                a = np.asarray(raw, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be numeric, got {raw!r}") from None
            if a.ndim > 1:
                raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite, got {raw!r}")
            if low is not None and (np.any(a < low) if inclusive else np.any(a <= low)):
                raise ValueError(f"{name} must be {'>=' if inclusive else '>'} {low}, got {float(a.min())!r}")
            if dtype is not np.float64 and np.any(a != np.round(a)):
                raise ValueError(f"{name} must be whole numbers, got {raw!r}")
            arrays[name] = a
        sizes = {a.size for a in arrays.values() if a.ndim == 1}
        if len(sizes) > 1:
            raise ValueError(f"per-system arrays disagree in length: {sorted(sizes)}")
        S = sizes.pop() if sizes else 1
        if S < 1:
            raise ValueError("the batch is empty (per-system arrays of length 0)")
        for name, a in arrays.items():
            dtype = PER_SYSTEM_FIELDS[name][0]
            object.__setattr__(self, name, np.broadcast_to(a, (S,)).astype(dtype))
        for name in ("T", "dt", "save_interval", "speed_limit_factor"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        steps_of(self.T, self.dt, "T")
        steps_of(self.save_interval, self.dt, "save_interval")
        steps_of(self.T, self.save_interval, "T")
        check_device(self.device)
        check_delay(self.tau, self.dt, self.delay_scope)
        if not isinstance(self.fast_math, bool):
            raise ValueError(f"fast_math must be True or False, got {self.fast_math!r}")
        check_pair_loop(self.pair_loop, self.device)
        if self.lanes is not None and (isinstance(self.lanes, bool) or self.lanes not in LANES):
            raise ValueError(f"lanes must be one of {', '.join(map(str, LANES))} or None, got {self.lanes!r}")
        if self.lanes not in (None, 1) and self.pair_loop != "all":
            raise ValueError(
                f"lanes={self.lanes} needs pair_loop 'all' (pair_loop {self.pair_loop!r} runs one lane per agent)"
            )
        if not isinstance(self.early_exit, bool):
            raise ValueError(f"early_exit must be True or False, got {self.early_exit!r}")
        if not isinstance(self.relax_iterations, int) or self.relax_iterations < 0:
            raise ValueError(f"relax_iterations must be a non-negative integer, got {self.relax_iterations!r}")
        snaps = tuple(int(k) for k in self.snapshot_systems)
        if any(k < 0 or k >= S for k in snaps) or len(set(snaps)) != len(snaps):
            raise ValueError(f"snapshot_systems must be distinct indices in [0, {S}), got {self.snapshot_systems!r}")
        object.__setattr__(self, "snapshot_systems", snaps)
        if self.snapshot_interval is not None:
            steps_of(self.snapshot_interval, self.save_interval, "snapshot_interval")
            steps_of(self.T, self.snapshot_interval, "T")

    @property
    def size(self) -> int:
        """Number of systems S."""
        return int(self.n_a.shape[0])

    @property
    def n_steps(self) -> int:
        return steps_of(self.T, self.dt, "T")

    @property
    def save_every(self) -> int:
        """Integrator steps between feature records."""
        return steps_of(self.save_interval, self.dt, "save_interval")

    @property
    def n_saves(self) -> int:
        """Feature records per system, t = 0 included."""
        return self.n_steps // self.save_every + 1

    @property
    def snapshot_stride(self) -> int:
        """Save points between snapshots (1 when snapshot_interval is unset)."""
        if self.snapshot_interval is None:
            return 1
        return steps_of(self.snapshot_interval, self.save_interval, "snapshot_interval")

    @property
    def flock_speed_a(self) -> np.ndarray:
        return np.sqrt(self.alpha_a / self.beta)

    @property
    def flock_speed_b(self) -> np.ndarray:
        return np.sqrt(self.alpha_b / self.beta)
