"""Grid expansion: cells, their seeds, and work units (= store chunks).

A campaign's grid is the outer product of its axes (``CampaignSpec.grid_axes``, store order,
``seed`` = replica index last). It is cut into work units that are exactly the store's chunks:
every non-seed axis has chunk length 1 except ``lam``, and a chunk holds up to ``cells_per_unit``
cells (all replicas of a few lam values; with more replicas than ``cells_per_unit``, that many
replicas of one lam). Units are numbered in C order over the chunk grid; a
unit holds a single (N, N_B), so one padded agent count M.

Seeds (docs/physics.md §2: each seed draws new flock shapes): a cell's engine seed is splitmix64
mixed from the campaign's canonical text and the cell's grid indices only — never from batching,
worker count or order. The delay and noise axes are paired: a replica has one seed at every tau
and D_xi (``PAIRED_AXES``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sweepengine.campaign import AXIS_DEFAULTS, CampaignSpec
from sweepengine.seeds import splitmix64, text_seed


@dataclass(frozen=True)
class Grid:
    """The cells of a campaign and their cut into units.

    axes: grid axis names (store order); shape: cells per axis; chunks: unit length per axis.
    """

    axes: tuple[str, ...]
    shape: tuple[int, ...]
    chunks: tuple[int, ...]

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))

    @property
    def chunk_counts(self) -> tuple[int, ...]:
        return tuple(-(-s // c) for s, c in zip(self.shape, self.chunks, strict=True))

    @property
    def n_units(self) -> int:
        return int(np.prod(self.chunk_counts))

    def unit_region(self, unit: int) -> tuple[slice, ...]:
        """The slice of every grid axis that unit ``unit`` covers (one store chunk)."""
        if not 0 <= unit < self.n_units:
            raise IndexError(f"unit {unit} not in [0, {self.n_units})")
        idx = np.unravel_index(unit, self.chunk_counts)
        return tuple(
            slice(int(i) * c, min((int(i) + 1) * c, s)) for i, c, s in zip(idx, self.chunks, self.shape, strict=True)
        )

    def unit_cells(self, unit: int) -> np.ndarray:
        """Flat (C-order) indices [n] of the unit's cells, in C order within the unit."""
        region = self.unit_region(unit)
        idx = np.meshgrid(*[np.arange(r.start, r.stop) for r in region], indexing="ij")
        return np.ravel_multi_index([i.reshape(-1) for i in idx], self.shape)


def make_grid(spec: CampaignSpec, chunks: dict[str, int] | None = None) -> Grid:
    """The grid of ``spec``, cut by ``chunks`` (axis -> length; default: from cells_per_unit)."""
    axes = spec.grid_axes
    shape = spec.shape
    if chunks is None:
        seed_chunk = min(spec.seeds, spec.cells_per_unit)
        lam_chunk = max(1, min(len(spec.axes["lam"]), spec.cells_per_unit // seed_chunk))
        chunks = {a: 1 for a in axes} | {"seed": seed_chunk, "lam": lam_chunk}
    return Grid(axes=axes, shape=shape, chunks=tuple(int(chunks[a]) for a in axes))


#: axes along which a replica keeps its seed: the same flock shapes and the same noise stream (scaled
#: by sqrt(D)) at every delay and noise level, so that maps over tau and D_xi compare paired runs
#: (docs/delay-noise.md §4); the replicas of one cell stay independent
PAIRED_AXES = ("tau", "noise")


def cell_seeds(spec: CampaignSpec) -> np.ndarray:
    """Engine seed of every cell [grid shape] uint64, a function of the campaign text and the cell
    (its indices on every axis but ``PAIRED_AXES``)."""
    z = splitmix64(np.uint64(text_seed(spec.seed_text)))
    shape = spec.shape
    k = 0
    for axis, n in zip(spec.grid_axes, shape, strict=True):
        if axis in PAIRED_AXES:  # same seed along the axis: common flocks and noise streams
            z = np.repeat(np.asarray(z)[..., None], n, axis=-1)
            continue
        index = np.arange(n, dtype=np.uint64) + (np.uint64(k + 1) << np.uint64(48))
        z = splitmix64(np.bitwise_xor(z[..., None], splitmix64(index)))
        k += 1
    return z.reshape(shape)


def cell_parameters(spec: CampaignSpec, flat: np.ndarray) -> dict[str, np.ndarray]:
    """Per-system parameters of cells ``flat`` (flat C-order indices [S]).

    Returns the grid coordinates of every cell, keyed by axis ([S] each), with N_B = N and
    alpha_B = alpha, tau = noise = 0 filled in when the campaign has no such axis.
    """
    coords = spec.coords()
    idx = np.unravel_index(np.asarray(flat), spec.shape)
    out = {a: coords[a][i] for a, i in zip(spec.grid_axes, idx, strict=True)}
    out.setdefault("N_B", out["N"])
    out.setdefault("alpha_B", out["alpha"])
    for a, value in AXIS_DEFAULTS.items():
        out.setdefault(a, np.full(len(out["N"]), value))
    return out


def batch_kwargs(spec: CampaignSpec, flat: np.ndarray, seeds: np.ndarray) -> dict:
    """``CollisionBatch`` keyword arguments for cells ``flat`` [S] with engine seeds ``seeds`` [S]."""
    p = cell_parameters(spec, flat)
    return dict(
        n_a=p["N"],
        n_b=p["N_B"],
        alpha_a=p["alpha"],
        alpha_b=p["alpha_B"],
        lam_a=p["lam"],
        lam_b=p["lam"],
        beta=spec.beta,
        C=p["C"],
        l=p["l"],
        theta=p["theta"],
        D=spec.D,
        seed=np.asarray(seeds, dtype=np.uint64),
        T=spec.T,
        dt=spec.dt,
        save_interval=spec.save_interval,
        device=spec.device,
        snapshot_interval=spec.snapshot_interval,
        relax_iterations=spec.relax_iterations,
        speed_limit_factor=spec.speed_limit_factor,
        early_exit=spec.early_exit,
        pair_loop=spec.pair_loop,
        tau=p["tau"],
        noise=p["noise"],
        delay_scope=spec.delay_scope,
    )
