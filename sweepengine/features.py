"""The per-system feature record: the single definition of every collision observable.

Hindes et al., Phys. Rev. E 103, 062602 (2021) and Kolon & Schwartz, arXiv:1803.08817:
polarization P = |sum v_i| / sum |v_i| (about 1 for a flock, about 0 for a mill) cannot tell a
mill from a head-on scatter, so the record also holds each swarm's centre of mass and mean
velocity, their separation, the combined centre of mass's speed and the normalised angular
momentum about the combined centre of mass

    L = sum_i (r_i - R) x v_i / sum_i |r_i - R| |v_i|   (in [-1, 1]; +-1 for a rigid mill).

The Warp kernel (``kernels/collide.py``) mirrors these definitions at every save point; replay of
recorded experiments applies this NumPy code to measured positions, so simulations and
experiments meet the same classifier. Pure NumPy: importable without Warp.
"""

from __future__ import annotations

import numpy as np

FEATURE_NAMES: tuple[str, ...] = (
    "com_a_x",  # centre of mass of swarm A (length)
    "com_a_y",
    "com_b_x",  # centre of mass of swarm B
    "com_b_y",
    "vel_a_x",  # mean velocity of swarm A (length/time)
    "vel_a_y",
    "vel_b_x",
    "vel_b_y",
    "polarization",  # |sum v| / sum |v| over both swarms, in [0, 1]
    "polarization_a",  # the same within swarm A
    "polarization_b",
    "angular_momentum",  # normalised, about the combined centre of mass, in [-1, 1]
    "separation",  # |com_a - com_b|
    "com_speed",  # speed of the combined centre of mass
    "mean_speed",  # mean agent speed
    "max_speed",  # largest agent speed
    "finite",  # 1.0 when all state is finite and max_speed <= the speed limit, else 0.0
)
N_FEATURES = len(FEATURE_NAMES)
INDEX: dict[str, int] = {name: k for k, name in enumerate(FEATURE_NAMES)}
#: long name and quantity of every feature, in ``FEATURE_NAMES`` order (the CF metadata of the
#: store's ``feature`` coordinate and of ``sweepengine.open_results``' per-feature variables). The
#: model is dimensionless (lengths in units of the attraction length l_a, times in units of the
#: time scale tau, docs/physics.md §1), so every feature's CF ``units`` is "1"; the quantity says
#: what it measures.
FEATURE_ATTRS: dict[str, tuple[str, str]] = {
    "com_a_x": ("x of the centre of mass of swarm A", "length"),
    "com_a_y": ("y of the centre of mass of swarm A", "length"),
    "com_b_x": ("x of the centre of mass of swarm B", "length"),
    "com_b_y": ("y of the centre of mass of swarm B", "length"),
    "vel_a_x": ("x of the mean velocity of swarm A", "velocity"),
    "vel_a_y": ("y of the mean velocity of swarm A", "velocity"),
    "vel_b_x": ("x of the mean velocity of swarm B", "velocity"),
    "vel_b_y": ("y of the mean velocity of swarm B", "velocity"),
    "polarization": ("polarization |sum v| / sum |v| of both swarms", "ratio in [0, 1]"),
    "polarization_a": ("polarization of swarm A", "ratio in [0, 1]"),
    "polarization_b": ("polarization of swarm B", "ratio in [0, 1]"),
    "angular_momentum": ("normalised angular momentum about the combined centre of mass", "ratio in [-1, 1]"),
    "separation": ("distance between the centres of mass of the two swarms", "length"),
    "com_speed": ("speed of the combined centre of mass", "velocity"),
    "mean_speed": ("mean agent speed", "velocity"),
    "max_speed": ("largest agent speed", "velocity"),
    "finite": ("1 when the state is finite and below the speed limit, else 0", "flag"),
}

_TINY = 1e-30


def swarm_labels(n_a: int, n_b: int, M: int | None = None) -> np.ndarray:
    """[M] int labels: 0 for swarm A's n_a agents, 1 for swarm B's n_b, -1 for padding."""
    M = n_a + n_b if M is None else M
    labels = np.full(M, -1, dtype=np.int8)
    labels[:n_a] = 0
    labels[n_a : n_a + n_b] = 1
    return labels


def feature_record(
    x: np.ndarray,
    v: np.ndarray,
    swarm: np.ndarray,
    speed_limit: float | np.ndarray = np.inf,
) -> np.ndarray:
    """Feature record of states x, v [..., M, 2] with agent labels swarm [M] or [..., M].

    ``swarm`` is 0 (swarm A), 1 (swarm B) or -1 (absent: padding, or an agent lost in a recorded
    frame). Returns [..., N_FEATURES] float64 in the order of ``FEATURE_NAMES``.
    """
    x = np.asarray(x, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    swarm = np.broadcast_to(np.asarray(swarm), x.shape[:-1])
    in_a = (swarm == 0).astype(np.float64)
    in_b = (swarm == 1).astype(np.float64)
    present = in_a + in_b
    n_a = in_a.sum(-1)
    n_b = in_b.sum(-1)
    n = n_a + n_b
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        xz = np.where(present[..., None] > 0, x, 0.0)
        vz = np.where(present[..., None] > 0, v, 0.0)
        speed = np.sqrt(np.sum(vz * vz, axis=-1))
        sum_xa = np.sum(xz * in_a[..., None], axis=-2)
        sum_xb = np.sum(xz * in_b[..., None], axis=-2)
        sum_va = np.sum(vz * in_a[..., None], axis=-2)
        sum_vb = np.sum(vz * in_b[..., None], axis=-2)
        speed_a = np.sum(speed * in_a, axis=-1)
        speed_b = np.sum(speed * in_b, axis=-1)
        com_a = sum_xa / n_a[..., None]
        com_b = sum_xb / n_b[..., None]
        com = (sum_xa + sum_xb) / n[..., None]
        rel = (xz - com[..., None, :]) * present[..., None]
        cross = rel[..., 0] * vz[..., 1] - rel[..., 1] * vz[..., 0]
        lever = np.sqrt(np.sum(rel * rel, axis=-1)) * speed
        v_total = sum_va + sum_vb
        out = np.empty(x.shape[:-2] + (N_FEATURES,), dtype=np.float64)
        out[..., INDEX["com_a_x"]] = com_a[..., 0]
        out[..., INDEX["com_a_y"]] = com_a[..., 1]
        out[..., INDEX["com_b_x"]] = com_b[..., 0]
        out[..., INDEX["com_b_y"]] = com_b[..., 1]
        out[..., INDEX["vel_a_x"]] = sum_va[..., 0] / n_a
        out[..., INDEX["vel_a_y"]] = sum_va[..., 1] / n_a
        out[..., INDEX["vel_b_x"]] = sum_vb[..., 0] / n_b
        out[..., INDEX["vel_b_y"]] = sum_vb[..., 1] / n_b
        out[..., INDEX["polarization"]] = _norm(v_total) / np.maximum(speed_a + speed_b, _TINY)
        out[..., INDEX["polarization_a"]] = _norm(sum_va) / np.maximum(speed_a, _TINY)
        out[..., INDEX["polarization_b"]] = _norm(sum_vb) / np.maximum(speed_b, _TINY)
        out[..., INDEX["angular_momentum"]] = np.sum(cross, -1) / np.maximum(np.sum(lever, -1), _TINY)
        out[..., INDEX["separation"]] = _norm(com_a - com_b)
        out[..., INDEX["com_speed"]] = _norm(v_total) / n
        out[..., INDEX["mean_speed"]] = (speed_a + speed_b) / n
        max_speed = np.max(speed * present, axis=-1)
        out[..., INDEX["max_speed"]] = max_speed
        finite = np.all(np.isfinite(xz) & np.isfinite(vz), axis=(-1, -2)) & (max_speed <= speed_limit)
        out[..., INDEX["finite"]] = finite.astype(np.float64)
    return out


def flock_radius(shapes: np.ndarray, n: np.ndarray | int | None = None) -> np.ndarray:
    """Equivalent disk radius of flock shapes [..., M, 2] (first ``n`` [...] agents real): sqrt(2 <|r - com|^2>).

    The radius of the uniform disk with the flock's mean squared distance from its centre of mass
    (docs/physics.md §4: the constant-density theory's disk). NaN or padding agents past ``n`` are
    ignored. The one definition: the engine records it per swarm, the theory reads it.
    """
    x = np.asarray(shapes, dtype=np.float64)
    M = x.shape[-2]
    n = np.full(x.shape[:-2], M) if n is None else np.broadcast_to(np.asarray(n), x.shape[:-2])
    real = (np.arange(M) < n[..., None]) & np.all(np.isfinite(x), axis=-1)
    w = real.astype(np.float64)
    count = np.maximum(w.sum(-1), 1.0)
    xz = np.where(real[..., None], x, 0.0)
    com = xz.sum(-2) / count[..., None]
    r2 = np.sum((xz - com[..., None, :]) ** 2, axis=-1) * w
    return np.sqrt(2.0 * r2.sum(-1) / count)


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(a * a, axis=-1))


def feature(record: np.ndarray, name: str) -> np.ndarray:
    """Column ``name`` of a feature record [..., N_FEATURES] (KeyError lists the known names)."""
    if name not in INDEX:
        raise KeyError(f"unknown feature {name!r}; known: {', '.join(FEATURE_NAMES)}")
    return record[..., INDEX[name]]
