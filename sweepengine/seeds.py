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
