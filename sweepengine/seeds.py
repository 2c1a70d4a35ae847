"""Deterministic, order-free seeds: a seed depends only on what it seeds, never on batching."""

from __future__ import annotations

import hashlib

import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, elementwise on uint64 (a bijection with good avalanche)."""
    z = np.asarray(x, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


#: a store's ``engine_seed`` attribute: how its ``cell_seed`` becomes the engine's seed. "exact": the
#: seed itself, all 64 bits. Stores made before the attribute existed (none) passed every seed through
#: float64, keeping its 53 leading bits; resuming one keeps that rule, so that all of its cells
#: come from one rule and the store still equals a single uninterrupted run.
ENGINE_SEED_RULE = "exact"


def engine_seeds(cell_seed: np.ndarray, rule: str | None = ENGINE_SEED_RULE) -> np.ndarray:
    """The engine seeds [same shape, uint64] of stored cell seeds under a store's ``engine_seed``
    rule (``ENGINE_SEED_RULE``, or None for a store older than the attribute)."""
    seeds = np.asarray(cell_seed, dtype=np.uint64)
    if rule == ENGINE_SEED_RULE:
        return seeds
    if rule is None:  # the former CollisionBatch validation: uint64 -> float64 -> uint64
        with np.errstate(invalid="ignore"):
            return seeds.astype(np.float64).astype(np.uint64)
    raise ValueError(f"engine_seed={rule!r} is not a rule this version knows ({ENGINE_SEED_RULE!r} or none)")


def swarm_seeds(seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two int32 seeds (swarm A's flock shape, swarm B's) from each system seed [S]."""
    base = splitmix64(np.asarray(seed, dtype=np.uint64))
    a = splitmix64(base ^ np.uint64(1))
    b = splitmix64(base ^ np.uint64(2))
    to32 = lambda z: (z >> np.uint64(33)).astype(np.int64).astype(np.int32)  # noqa: E731
    return to32(a), to32(b)


def noise_seeds(seed: np.ndarray) -> np.ndarray:
    """int32 seed of each system's noise stream [S] (independent of its flock-shape seeds)."""
    z = splitmix64(splitmix64(np.asarray(seed, dtype=np.uint64)) ^ np.uint64(3))
    return (z >> np.uint64(33)).astype(np.int64).astype(np.int32)


def text_seed(text: str) -> int:
    """A 63-bit seed from a string (e.g. a campaign's canonical spec), stable across runs."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1
