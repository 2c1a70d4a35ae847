"""Campaign stores: the Zarr v3 layout of a sweep's results (the ONLY module that imports zarr).

A campaign store ``OUT.zarr`` holds one labelled grid (README.md, "How it is built"):

- dims: the grid axes ``theta, lam, C, l, alpha, N, [N_B], [alpha_B], [tau], [noise], seed`` (always all of the
  symmetric ones, in this order), ``time`` (decimated save times, t = 0 included), ``feature``
  (coordinate ``FEATURE_NAMES``), ``swarm`` (["A", "B"]), ``unit`` (work units = store chunks) and,
  with snapshots, ``snap_time``, ``agent``, ``xy``.
- data: ``final [grid..., feature] float32`` (feature record at t = T), ``series [grid..., time,
  feature] float32``, ``diverged [grid...] bool``, ``relax_residual [grid..., swarm] float32``
  (max |F| left in each relaxed flock, docs/physics.md §2), ``exit_time [grid...] float32`` (when an
  early-exited run stopped integrating, NaN if never; later records are its rigid-translation
  continuation, docs/physics.md §3), ``exit_kind [grid...] int8`` (which continuation: 0 none,
  1 apart, 2 merged flock; ``kernels/exit.py``), ``flock_radius [grid..., swarm] float32`` (each relaxed
  flock's equivalent disk radius, the theory's R, docs/physics.md §4), ``cell_seed [grid...]
  uint64`` (the engine's seed of the cell, all 64 bits, under the attribute ``engine_seed``:
  ``seeds.engine_seeds``), optional
  ``snapshot_x, snapshot_v [grid..., snap_time, agent, xy] float32`` (NaN on padding agents), the
  completion record ``unit_done [unit] bool`` and per-unit timing ``unit_cells``, ``unit_started``,
  ``unit_finished`` (Unix seconds).
- attrs: ``campaign`` (canonical campaign text), ``campaign_hash``, ``geometry``, ``engine_seed``, ``fixed``,
  ``code_version`` (git sha), ``source_digest`` (of the code itself), ``warp_version``, ``device``,
  ``device_name``, ``created``, ``feature_names``,
  plus ``grid_axes`` and ``unit_chunks`` (the chunk size of each grid axis).

Write discipline: the store is created atomically (built in a staging folder of its own beside
the target, then renamed; a driver that loses that race gets ``StoreExists`` and adopts the
winner's store once it has checked it is the same campaign's), all of its metadata is written
once at creation, and afterwards only chunk data changes: a unit's data chunks first, then its
``unit_done`` flag (under ``claims.store_lock``: several drivers share the record's chunks). Zarr's
local store writes every chunk to a temporary file and renames it, so a SIGKILL leaves either the
old or the new chunk (plus, at worst, a stray ``*.partial`` file that
``CampaignWriter.clean_partials`` removes). Analysis results live in a separate group
(``write_analysis``) and never touch the raw results; writing one refreshes the root's
consolidated metadata so that plain xarray finds the group. ``_claims/`` (not a Zarr node) holds
the drivers' unit claims and the writes log (``sweepengine.claims``). Every variable carries CF
``long_name`` / ``units`` from ``VARIABLE_ATTRS``.
"""

from __future__ import annotations

import base64
import glob
import json
import os
import shutil
import socket
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import xarray as xr
import zarr
from zarr.codecs import BloscCodec

from sweepengine.claims import CLAIMS_DIR, store_lock
from sweepengine.features import FEATURE_ATTRS, FEATURE_NAMES

#: every grid axis a store can have, in store order; N_B, alpha_B, tau, noise only when a campaign has them
ALL_GRID_AXES: tuple[str, ...] = ("theta", "lam", "C", "l", "alpha", "N", "N_B", "alpha_B", "tau", "noise", "seed")
#: the axes every store has
REQUIRED_GRID_AXES: tuple[str, ...] = ("theta", "lam", "C", "l", "alpha", "N", "seed")
#: per-cell result variables a work unit writes (snapshots only when the store has them)
UNIT_VARIABLES: tuple[str, ...] = (
    "final",
    "series",
    "diverged",
    "relax_residual",
    "exit_time",
    "exit_kind",
    "flock_radius",
    "snapshot_x",
    "snapshot_v",
)

#: unit variables added after stores were first written: an older store lacks them, and its
#: remaining units are written without them (flock radii, exit times, exit kinds)
LATER_VARIABLES: tuple[str, ...] = ("flock_radius", "exit_time", "exit_kind")

_MODEL = "dimensionless model units (docs/physics.md §1)"
#: collisions a chunk of a search round's per-collision arrays (``write_search_round``)
ROUND_RUN_CHUNK = 128
#: the compressor of the float32 record arrays (series, snapshots) of grid and search stores:
#: Blosc's LZ4 after a byte shuffle, the usual choice for float arrays. The records' low mantissa
#: bytes are noise, which the shuffle sets apart: a 512-collision search round of real records
#: is written in 0.060 s against 0.132 s with zarr's default Zstandard, and stored 3 % smaller
#: (2 CPU cores, bench/results/round-write-cpu.json). Stores written before it keep their codec
#: (it is each array's metadata); readers need nothing.
RECORD_CODECS = (BloscCodec(cname="lz4", clevel=5, shuffle="shuffle"),)
#: the store variables that take ``RECORD_CODECS``
RECORD_VARIABLES = ("series", "snapshot_x", "snapshot_v")
#: CF ``long_name`` and ``units`` (and a comment where useful) of every variable and coordinate of
#: the root group, the one table: ``create_campaign`` writes it, ``open_campaign`` fills it into
#: stores made before it existed. The model is dimensionless, hence units "1" throughout; a new
#: store variable needs its entry here (tests/test_cf.py checks every variable has one).
VARIABLE_ATTRS: dict[str, dict[str, str]] = {
    "theta": {"long_name": "collision angle (0 = head-on)", "units": "rad"},
    "lam": {"long_name": "coupling strength lambda", "units": "1", "comment": _MODEL},
    "C": {"long_name": "Morse repulsion strength C (attraction = 1)", "units": "1", "comment": _MODEL},
    "l": {"long_name": "Morse repulsion length l (units of the attraction length l_a)", "units": "1"},
    "alpha": {"long_name": "self-propulsion alpha of swarm A", "units": "1", "comment": _MODEL},
    "alpha_B": {"long_name": "self-propulsion alpha of swarm B", "units": "1", "comment": _MODEL},
    "N": {"long_name": "number of agents of swarm A", "units": "1"},
    "N_B": {"long_name": "number of agents of swarm B", "units": "1"},
    "seed": {"long_name": "replica index", "units": "1"},
    "time": {"long_name": "model time of the save point", "units": "1", "comment": "units of tau; " + _MODEL},
    "snap_time": {"long_name": "model time of the snapshot", "units": "1", "comment": "units of tau; " + _MODEL},
    "feature": {
        "long_name": "observable of the per-system feature record",
        "units": "1",
        "comment": "; ".join(f"{k}: {v[0]} ({v[1]})" for k, v in FEATURE_ATTRS.items()),
    },
    "swarm": {"long_name": "swarm label", "units": "1"},
    "xy": {"long_name": "Cartesian component", "units": "1"},
    "final": {"long_name": "feature record at t = T", "units": "1", "comment": "per feature: see feature"},
    "series": {"long_name": "feature record at every save point", "units": "1", "comment": "see feature"},
    "diverged": {"long_name": "run diverged (state not finite or faster than the speed limit)", "units": "1"},
    "relax_residual": {"long_name": "largest force left in each relaxed flock", "units": "1", "comment": _MODEL},
    "exit_time": {
        "long_name": "model time the run stopped integrating by early exit (NaN: integrated to T)",
        "units": "1",
        "comment": "units of tau; later records are the rigid-translation continuation; " + _MODEL,
    },
    "exit_kind": {
        "long_name": "continuation of the records after exit_time",
        "units": "1",
        "comment": "0: integrated to T; 1: apart, each swarm translates at its velocity; 2: merged flock, "
        "translating at the common velocity (kernels/exit.py EXIT_KINDS)",
    },
    "flock_radius": {
        "long_name": "equivalent disk radius sqrt(2 <r^2>) of each relaxed flock",
        "units": "1",
        "comment": "units of l_a",
    },
    "tau": {"long_name": "communication delay tau", "units": "1", "comment": "model time units; " + _MODEL},
    "noise": {"long_name": "acceleration-noise intensity D_xi", "units": "1", "comment": _MODEL},
    "cell_seed": {"long_name": "engine seed of the cell", "units": "1"},
    "snapshot_x": {"long_name": "agent positions (NaN: padding)", "units": "1", "comment": "units of l_a"},
    "snapshot_v": {"long_name": "agent velocities (NaN: padding)", "units": "1", "comment": "units of l_a / tau"},
    "unit_done": {"long_name": "work unit finished and written", "units": "1"},
    "unit_cells": {"long_name": "cells in the work unit", "units": "1"},
    "unit_started": {"long_name": "wall-clock start of the work unit's batch", "units": "s", "comment": "Unix time"},
    "unit_finished": {"long_name": "wall-clock end of the work unit's batch", "units": "s", "comment": "Unix time"},
}


def with_cf_attrs(ds: xr.Dataset, table: Mapping[str, Mapping[str, str]] = VARIABLE_ATTRS) -> xr.Dataset:
    """``ds`` with ``table``'s attributes set on its variables where they are missing."""
    for name, attrs in table.items():
        if name in ds.variables:
            ds[name].attrs = dict(attrs) | dict(ds[name].attrs)
    return ds


class StoreError(ValueError):
    """A store that is missing, not a campaign store, or not the one asked for."""


class StoreExists(StoreError):
    """``create_campaign`` found a store at its path (another driver made it first)."""


def check_creatable(path: str | os.PathLike) -> None:
    """StoreError (one line naming ``path``) unless a new store can be made at ``path``: its
    folder must exist and be writable. Changes nothing."""
    parent = Path(path).absolute().parent
    if not parent.is_dir():
        raise StoreError(f"{path}: cannot be created: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise StoreError(f"{path}: cannot be created: the folder {parent} is not writable")


@contextmanager
def _quiet():
    """Silence zarr's notes on consolidated metadata and fixed-length string dtypes in Zarr v3."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Cc]onsolidated metadata.*")
        warnings.filterwarnings("ignore", message=".*does not have a Zarr V3 specification.*")
        # the claims folder (sweepengine.claims) is a plain folder inside the store, not a Zarr node
        warnings.filterwarnings("ignore", message=f".*{CLAIMS_DIR} is not recognized as a component of a Zarr.*")
        # nor a search round's staging folder that versions before 2026-12-15 kept inside rounds/
        warnings.filterwarnings("ignore", message=r".*\.creating is not recognized as a component of a Zarr.*")
        yield


def _grid_axes(coords: Mapping[str, np.ndarray]) -> tuple[str, ...]:
    missing = [a for a in REQUIRED_GRID_AXES if a not in coords]
    unknown = [a for a in coords if a not in ALL_GRID_AXES]
    if missing or unknown:
        raise ValueError(f"grid coords: missing {missing}, unknown {unknown}")
    return tuple(a for a in ALL_GRID_AXES if a in coords)


def create_campaign(
    path: str | os.PathLike,
    *,
    grid: Mapping[str, np.ndarray],
    unit_chunks: Mapping[str, int],
    times: np.ndarray,
    cell_seed: np.ndarray,
    attrs: Mapping[str, object],
    snap_times: np.ndarray | None = None,
    n_agents: int | None = None,
) -> None:
    """Create an empty campaign store at ``path`` atomically (fails if ``path`` exists).

    grid: axis name -> coordinate values (store order is imposed); unit_chunks: axis name -> chunk
    length (a work unit is one chunk of the grid); times [K] model time units; cell_seed [grid...]
    uint64; attrs: JSON-serialisable metadata; snap_times [K_snap] and n_agents (largest padded
    agent count) when snapshots are stored.
    """
    path = Path(path)
    if path.exists():
        raise StoreExists(f"{path}: already exists")
    check_creatable(path)
    axes = _grid_axes(grid)
    shape = tuple(len(grid[a]) for a in axes)
    chunks = tuple(int(unit_chunks[a]) for a in axes)
    cell_seed = np.asarray(cell_seed, dtype=np.uint64)
    if cell_seed.shape != shape:
        raise ValueError(f"cell_seed has shape {cell_seed.shape}, grid is {shape}")
    n_chunks = tuple(-(-s // c) for s, c in zip(shape, chunks, strict=True))
    n_units = int(np.prod(n_chunks))
    K, F = len(times), len(FEATURE_NAMES)

    import dask.array as da

    def empty(extra_shape: tuple[int, ...], dtype, fill) -> da.Array:
        return da.full(shape + extra_shape, fill, dtype=dtype, chunks=chunks + extra_shape)

    data = {
        "final": (axes + ("feature",), empty((F,), np.float32, np.nan)),
        "series": (axes + ("time", "feature"), empty((K, F), np.float32, np.nan)),
        "diverged": (axes, empty((), bool, False)),
        "relax_residual": (axes + ("swarm",), empty((2,), np.float32, np.nan)),
        "exit_time": (axes, empty((), np.float32, np.nan)),
        "exit_kind": (axes, empty((), np.int8, 0)),
        "flock_radius": (axes + ("swarm",), empty((2,), np.float32, np.nan)),
        "cell_seed": (axes, cell_seed),
        "unit_done": (("unit",), da.zeros(n_units, dtype=bool, chunks=min(n_units, 4096))),
        "unit_cells": (("unit",), _unit_cells(shape, chunks).astype(np.int64)),
        "unit_started": (("unit",), da.full(n_units, np.nan, chunks=min(n_units, 4096))),
        "unit_finished": (("unit",), da.full(n_units, np.nan, chunks=min(n_units, 4096))),
    }
    coords: dict[str, object] = {a: np.asarray(grid[a]) for a in axes}
    coords |= {"time": np.asarray(times, dtype=np.float64), "feature": list(FEATURE_NAMES), "swarm": ["A", "B"]}
    if snap_times is not None:
        if n_agents is None:
            raise ValueError("n_agents is needed with snap_times")
        snap_shape = (len(snap_times), int(n_agents), 2)
        for name in ("snapshot_x", "snapshot_v"):
            data[name] = (axes + ("snap_time", "agent", "xy"), empty(snap_shape, np.float32, np.nan))
        coords |= {"snap_time": np.asarray(snap_times, dtype=np.float64), "xy": ["x", "y"]}
    ds = xr.Dataset(
        data,
        coords=coords,
        attrs=dict(attrs) | {"grid_axes": list(axes), "unit_chunks": dict(zip(axes, chunks, strict=True))},
    )
    with_cf_attrs(ds)
    encoding = {
        name: {"chunks": var.data.chunksize} | ({"compressors": RECORD_CODECS} if name in RECORD_VARIABLES else {})
        for name, var in ds.data_vars.items()
        if hasattr(var.data, "chunksize")
    }
    encoding["cell_seed"] = {"chunks": chunks}
    encoding["unit_cells"] = {"chunks": (min(n_units, 4096),)}
    _remove_dead_staging(path)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{path.name}.creating-{socket.gethostname()}-{os.getpid()}-", dir=path.parent)
    )
    try:
        with _quiet():
            ds.to_zarr(staging, mode="w", compute=False, zarr_format=3, consolidated=True, encoding=encoding)
        os.rename(staging, path)  # atomic; fails if another driver's store is there already
    except OSError as exc:
        shutil.rmtree(staging, ignore_errors=True)
        if path.exists():
            raise StoreExists(f"{path}: already exists (created by another driver meanwhile)") from None
        raise exc
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _remove_dead_staging(path: Path) -> None:
    """Remove the staging folders of store creations that died: the old fixed name, and ours of
    this host whose pid is gone (``.NAME.creating-HOST-PID-XXXX``)."""
    shutil.rmtree(path.with_name(f".{path.name}.creating"), ignore_errors=True)
    host = socket.gethostname()
    for staging in path.parent.glob(f".{glob.escape(path.name)}.creating-*"):
        rest = staging.name[len(f".{path.name}.creating-") :]
        owner, _, tail = rest.rpartition("-")
        h, _, pid = owner.rpartition("-")
        if h != host or not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(staging, ignore_errors=True)
        except PermissionError:
            pass


def _unit_cells(shape: tuple[int, ...], chunks: tuple[int, ...]) -> np.ndarray:
    """Cells in each chunk [n_units], chunks enumerated in C order."""
    per_axis = [np.minimum(c, s - np.arange(0, s, c)) for s, c in zip(shape, chunks, strict=True)]
    counts = per_axis[0]
    for p in per_axis[1:]:
        counts = np.multiply.outer(counts, p)
    return np.asarray(counts).reshape(-1)


def is_campaign(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds a campaign store (a Zarr group with a ``campaign_hash`` attribute)."""
    try:
        return "campaign_hash" in read_attrs(path)
    except StoreError:
        return False


def read_attrs(path: str | os.PathLike) -> dict:
    """The root attributes of the store at ``path`` (StoreError if it is no Zarr group)."""
    path = Path(path)
    if not path.exists():
        raise StoreError(f"{path}: no such store")
    try:
        with _quiet():
            return dict(zarr.open_group(path, mode="r").attrs)
    except Exception as exc:  # zarr raises several types for "not a group"
        raise StoreError(f"{path}: not a Zarr store ({type(exc).__name__})") from None


def open_campaign(path: str | os.PathLike) -> xr.Dataset:
    """The campaign store at ``path`` as a lazy, dask-backed Dataset (layout in the module doc)."""
    if not is_campaign(path) or is_search_store(path):
        raise StoreError(f"{path}: not a sweepengine campaign store" + (" (a search store)" * is_search_store(path)))
    with _quiet():
        return with_cf_attrs(xr.open_zarr(path, consolidated=True))


def cells_done(ds: xr.Dataset) -> xr.DataArray:
    """Which cells are finished [grid...] bool, from the completion record ``unit_done`` of the
    campaign Dataset ``ds`` (``open_campaign``): a cell is done when its work unit is."""
    axes = [str(a) for a in ds.attrs["grid_axes"]]
    chunks = ds.attrs["unit_chunks"]
    n_chunks = [-(-ds.sizes[a] // int(chunks[a])) for a in axes]
    index = np.ix_(*[np.arange(ds.sizes[a]) // int(chunks[a]) for a in axes])
    unit = np.ravel_multi_index(np.broadcast_arrays(*index), n_chunks)
    done = np.asarray(ds["unit_done"].values, dtype=bool)[unit]
    return xr.DataArray(done, dims=axes, coords={a: ds[a] for a in axes}, name="done")


def write_analysis(path: str | os.PathLike, dataset: xr.Dataset, group: str = "analysis") -> None:
    """Write ``dataset`` to the group ``group`` of the store at ``path``, replacing that group only.

    The raw results (the root group) are never changed: ``group`` must be a non-empty name that is
    not one of the root's variables.
    """
    group = group.strip("/")
    if not group:
        raise ValueError("group must name a sub-group, not the root (the raw results are read-only)")
    if not is_campaign(path):
        raise StoreError(f"{path}: not a sweepengine campaign store")
    with _quiet():
        root = zarr.open_group(path, mode="r")
        if group.split("/")[0] in root.array_keys():
            raise ValueError(f"group={group!r} is a variable of the raw results")
        dataset.to_zarr(path, group=group, mode="w", zarr_format=3, consolidated=False)
        # the root's consolidated metadata lists every group: refresh it, so that plain
        # xr.open_zarr(path, group=...) and xr.open_datatree(path) see the new group
        zarr.consolidate_metadata(path)


def open_analysis(path: str | os.PathLike, group: str = "analysis") -> xr.Dataset:
    """The analysis group ``group`` of the store at ``path`` (StoreError if absent)."""
    try:
        with _quiet():
            return xr.open_zarr(path, group=group.strip("/"), consolidated=False)
    except (FileNotFoundError, KeyError, zarr.errors.GroupNotFoundError) as exc:
        raise StoreError(f"{path}: no analysis group {group!r}") from exc


class CampaignWriter:
    """The driver's handle on an existing store: reads the completion record, writes units.

    Only the driver (one process) holds a writer; workers return arrays to it. ``mode="r"`` gives
    a read-only handle (``sweepengine status`` on a store that a run is writing).
    """

    def __init__(self, path: str | os.PathLike, mode: str = "r+") -> None:
        self.path = Path(path)
        if not is_campaign(self.path) or is_search_store(self.path):
            search = " (a search store: `sweepengine analyze` shows it)" * is_search_store(self.path)
            raise StoreError(f"{self.path}: not a sweepengine campaign store{search}")
        with _quiet():
            self._group = zarr.open_group(self.path, mode=mode)
        self.attrs = dict(self._group.attrs)
        self.grid_axes: tuple[str, ...] = tuple(self.attrs["grid_axes"])
        self.has_snapshots = "snapshot_x" in self._group.array_keys()
        self.optional = set(LATER_VARIABLES) - set(self._group.array_keys())  # absent from older stores

    def array(self, name: str):
        with _quiet():
            return self._group[name]

    def done(self) -> np.ndarray:
        """Completion record [n_units] bool."""
        return np.asarray(self.array("unit_done")[:], dtype=bool)

    def clean_partials(self, older_than: float = 0.0) -> int:
        """Remove temporary chunk files a killed writer left behind; returns how many.

        older_than (s): only files not modified for that long (another live driver may be
        writing a chunk right now).
        """
        now = time.time()
        stray = []
        for p in self.path.rglob("*.partial"):
            try:
                if now - p.stat().st_mtime >= older_than:
                    p.unlink(missing_ok=True)
                    stray.append(p)
            except FileNotFoundError:
                pass
        return len(stray)

    def write_unit(
        self,
        unit: int,
        region: Sequence[slice],
        arrays: Mapping[str, np.ndarray],
        *,
        started: float,
        finished: float,
    ) -> None:
        """Write one unit's cells (``arrays``: name -> [region..., extra...]), then mark it done.

        ``region`` is the unit's slice of every grid axis, exactly one store chunk, so no two
        units ever write the same chunk.
        """
        region = tuple(region)
        for name in UNIT_VARIABLES:
            if (name.startswith("snapshot") and not self.has_snapshots) or name in self.optional:
                continue
            target = self.array(name)
            value = np.asarray(arrays[name], dtype=target.dtype)
            if name.startswith("snapshot") and value.shape[-2] < target.shape[-2]:
                pad = target.shape[-2] - value.shape[-2]
                value = np.pad(value, [(0, 0)] * (value.ndim - 2) + [(0, pad), (0, 0)], constant_values=np.nan)
            target[region] = value
        # many units share a chunk of these: read-modify-write under the store's lock (other drivers)
        with store_lock(self.path):
            self.array("unit_started")[unit] = started
            self.array("unit_finished")[unit] = finished
            self.array("unit_done")[unit] = True


# ---- search stores (sweepengine.search): one self-contained Zarr group per finished round ----
#
# ``OUT.zarr`` is a Zarr group whose attrs hold the search campaign (``kind = "search"``,
# ``campaign``, ``campaign_hash``, the cell grid, provenance); each finished round r is the group
# ``rounds/NNNN`` (dims ``run`` = the round's collisions, ``time``, ``feature``, ``swarm``), built
# beside the store (``.OUT.zarr.round-NNNN.creating``, outside it, so that no reader or metadata
# consolidation of the store ever sees a round in the making) and renamed into its place, so a
# SIGKILL leaves whole rounds only; a stray staging folder is replaced when its round is written
# again. Analysis goes to ``write_analysis`` as usual; once it has consolidated the root's
# metadata, each new round refreshes it, so that ``xr.open_datatree`` lists every round.


def create_search_store(path: str | os.PathLike, attrs: Mapping[str, object]) -> None:
    """Create an empty search store at ``path`` atomically (fails if ``path`` exists)."""
    path = Path(path)
    if path.exists():
        raise StoreError(f"{path}: already exists")
    check_creatable(path)
    staging = path.with_name(f".{path.name}.creating")
    shutil.rmtree(staging, ignore_errors=True)
    with _quiet():
        group = zarr.open_group(staging, mode="w", zarr_format=3, attributes=dict(attrs) | {"kind": "search"})
        group.create_group("rounds")  # (the attributes in one write: an update writes once per key)
    os.rename(staging, path)


def is_search_store(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds a search store (``create_search_store``)."""
    try:
        return read_attrs(path).get("kind") == "search"
    except StoreError:
        return False


def write_search_round(
    path: str | os.PathLike, index: int, data: Mapping[str, tuple[tuple[str, ...], np.ndarray]], attrs: Mapping
) -> None:
    """Write round ``index`` (``data``: name -> (dims, array)) as ``rounds/NNNN``, whole or not at all."""
    with _quiet():
        _write_round(Path(path), index, data, attrs)


def _write_round(path: Path, index: int, data: Mapping, attrs: Mapping) -> None:
    """``write_search_round`` under the caller's warning filters (``RoundWriter`` sets them once)."""
    rounds = path / "rounds"
    target = rounds / f"{index:04d}"
    if target.exists():
        raise StoreError(f"{target}: round {index} is already stored")
    shutil.rmtree(rounds / f".{index:04d}.creating", ignore_errors=True)  # where older versions staged it
    staging = path.parent / f".{path.name}.round-{index:04d}.creating"
    shutil.rmtree(staging, ignore_errors=True)
    for key, blob in _round_files(data, attrs).items():
        (staging / key).parent.mkdir(parents=True, exist_ok=True)
        (staging / key).write_bytes(blob)
    os.rename(staging, target)
    if json.loads((path / "zarr.json").read_text()).get("consolidated_metadata") is not None:
        zarr.consolidate_metadata(path)  # analyze consolidated it: keep the listing whole


#: a float variable's ``_FillValue`` as ``Dataset.to_zarr`` writes it for Zarr v3 (NaN, float64, base64)
_NAN_FILL = base64.b64encode(np.float64(np.nan).tobytes()).decode()


def _round_files(data: Mapping, attrs: Mapping) -> dict[str, bytes]:
    """The files (key -> bytes) of the Zarr v3 group of one round, encoded by zarr in memory: the
    group ``Dataset(data, attrs).to_zarr`` writes, metadata and all (dimension names, NaN fill and
    ``_FillValue`` of floats; tests/test_store.py holds them equal). ``to_zarr`` itself makes
    ~40 blocking zarr calls on the files for a round: 0.105 s against 0.060 s here (512 collisions
    of real records, 2 CPU cores, bench/results/round-write-cpu.json).
    The series in chunks of ROUND_RUN_CHUNK collisions, which zarr compresses concurrently."""
    files: dict = {}
    group = zarr.open_group(store=zarr.storage.MemoryStore(files), mode="w", zarr_format=3, attributes=dict(attrs))
    for name, (dims, value) in data.items():
        value = np.asarray(value)
        runs = value.ndim >= 2 and dims[0] == "run" and value.shape[0] > 0
        chunks = (min(ROUND_RUN_CHUNK, value.shape[0]), *value.shape[1:]) if runs else value.shape
        real = value.dtype.kind == "f"
        array = group.create_array(name, shape=value.shape, dtype=value.dtype, chunks=chunks,
                                   compressors=RECORD_CODECS if name in RECORD_VARIABLES else "auto",
                                   fill_value=np.nan if real else None, dimension_names=tuple(dims),
                                   attributes={"_FillValue": _NAN_FILL} if real else {})  # fmt: skip
        array[...] = value
    return {key: buffer.to_bytes() for key, buffer in files.items()}


class RoundWriter:
    """Writes a search's rounds on one background thread, so that round r is compressed and
    stored while round r + 1 integrates (``sweepengine.search.run_search``).

    ``submit(index, data, attrs, done)`` first waits for the previous round's write (rounds land
    in order, at most one is in flight, each whole or not at all as in ``write_search_round``),
    then starts this one; ``done(seconds)`` is called on the writer thread once it is stored.
    A write's error is raised by the next ``submit`` or ``wait``. Use it as a context manager:
    leaving it waits for the last write, also when the loop raised, so a round computed is a
    round stored (a kill -9 loses at most the round in flight, which a resumed search reruns).
    The arrays passed must not be changed afterwards.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._pending: Future | None = None

    def __enter__(self) -> RoundWriter:
        # warning filters are process-wide, so they are set here, once, by the owning thread;
        # the writer thread's catch_warnings would race with the caller's
        self._quiet = _quiet()
        self._quiet.__enter__()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sweepengine-store")
        # xarray's first Dataset imports its duck-array modules (dask.array and the like: 1-2 s,
        # measured), which would hold up round 1: done here while round 0 integrates
        self._pending = self._pool.submit(xr.Dataset, {"warm_up": (("run",), np.zeros(1))})
        return self

    def submit(self, index: int, data: Mapping, attrs: Mapping, done: Callable[[float], None]) -> None:
        self.wait()

        def write() -> None:
            t = time.perf_counter()
            _write_round(self.path, index, data, attrs)
            done(time.perf_counter() - t)

        self._pending = self._pool.submit(write)

    def wait(self) -> None:
        """Block until the round in flight (if any) is stored; re-raises its error."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def __exit__(self, *exc) -> None:
        try:
            self.wait()
        finally:
            self._pool.shutdown()
            self._quiet.__exit__(*exc)


def read_search_rounds(path: str | os.PathLike, variables: Sequence[str] | None = None) -> list[xr.Dataset]:
    """Every finished round of the search store at ``path``, in order, loaded into memory
    (only those of ``variables`` it has when given, e.g. the bracket state's ``cell, lam, outcome``;
    rounds of older stores lack ``flock_radius``)."""
    if not is_search_store(path):
        raise StoreError(f"{path}: not a sweepengine search store")
    rounds = Path(path) / "rounds"
    out = []
    for k, d in enumerate(sorted(p for p in rounds.iterdir() if p.name.isdigit())):
        if int(d.name) != k:
            raise StoreError(f"{path}: round {k} is missing (found {d.name})")
        with _quiet():
            ds = xr.open_zarr(d, consolidated=False)
            out.append((ds if variables is None else ds[[v for v in variables if v in ds]]).load())
    return out
