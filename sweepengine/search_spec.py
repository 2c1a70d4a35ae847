"""Search campaign files: the ``[search]`` table of a grid campaign, validated into a frozen
``SearchSpec`` (docs/search.md). The search itself is ``sweepengine.search``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sweepengine.campaign import CampaignError, CampaignSpec, campaign_from_doc, load_toml

SEARCH_KEYS = ("lam", "replicas", "max_rounds", "points_per_round", "theory_seed")
LAM_KEYS = ("low", "high", "rel_tol")
MAX_ROUNDS = 12


@dataclass(frozen=True)
class SearchSpec:
    """A validated search campaign: the grid campaign ``base`` (lam = (low,), seeds = replicas)
    and the search over lam."""

    base: CampaignSpec
    low: float
    high: float
    rel_tol: float
    replicas: int
    max_rounds: int = MAX_ROUNDS
    points_per_round: int | None = None
    theory_seed: bool = True
    source: str = field(default="", repr=False, compare=False)

    @property
    def cell_axes(self) -> tuple[str, ...]:
        """The axes of a cell: the grid's, without lam and seed."""
        return tuple(a for a in self.base.grid_axes if a not in ("lam", "seed"))

    @property
    def cell_shape(self) -> tuple[int, ...]:
        return tuple(len(self.base.axes[a]) for a in self.cell_axes)

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.cell_shape))

    @property
    def canonical(self) -> str:
        drop = ("lam = ", "seeds = ")  # replaced by [search].lam and .replicas
        lines = [ln for ln in self.base.canonical.splitlines() if not ln.startswith(drop)]
        lines += ["", "[search]", f"lam = {{low = {self.low!r}, high = {self.high!r}, rel_tol = {self.rel_tol!r}}}"]
        lines += [f"replicas = {self.replicas}", f"max_rounds = {self.max_rounds}"]
        return "\n".join(lines) + "\n"

    @property
    def campaign_hash(self) -> str:
        import hashlib

        return hashlib.sha256(self.canonical.encode()).hexdigest()


def is_search_campaign(path: str | Path) -> bool:
    """Whether the campaign file at ``path`` has a ``[search]`` table (False if unreadable)."""
    try:
        return "search" in load_toml(Path(path).read_text(), str(path))
    except (OSError, UnicodeDecodeError, CampaignError):
        return False


def load_search(path: str | Path, device: str | None = None) -> SearchSpec:
    """The search campaign in the file at ``path``, run on ``device`` where given (``--device``;
    CampaignError or ValueError, one line)."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{path}: cannot read campaign file ({exc})") from None
    spec = parse_search(text, source=str(path))
    return spec if device is None else replace(spec, base=spec.base.with_device(device))


def parse_search(text: str, source: str = "campaign.toml") -> SearchSpec:
    """Validate a search campaign (CampaignError, one line naming the key, on any problem)."""

    def fail(key: str, problem: str) -> CampaignError:
        return CampaignError(f"{source}: {key}: {problem}")

    doc = load_toml(text, source)
    search = doc.pop("search", None)
    if not isinstance(search, dict):
        raise fail("[search]", "missing table" if search is None else "must be a table")
    for key in search:
        if key not in SEARCH_KEYS:
            raise fail(f"[search].{key}", f"unknown key (known: {', '.join(SEARCH_KEYS)})")
    grid = doc.get("grid")
    if isinstance(grid, dict):
        if "lam" in grid:
            raise fail("[grid].lam", "a campaign has a lam grid or a [search] over lam, not both")
        if "seeds" in grid:
            raise fail("[grid].seeds", "a search campaign gives its replicas as [search].replicas")
    lam = search.get("lam")
    if not isinstance(lam, dict):
        raise fail("[search].lam", "missing table {low, high, rel_tol}" if lam is None else "must be a table")
    for key in lam:
        if key not in LAM_KEYS:
            raise fail(f"[search].lam.{key}", f"unknown key (known: {', '.join(LAM_KEYS)})")
    values = {}
    for key in LAM_KEYS:
        if key not in lam:
            raise fail(f"[search].lam.{key}", "missing")
        v = lam[key]
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise fail(f"[search].lam.{key}", f"must be a finite number, got {v!r}")
        values[key] = float(v)
    low, high, rel_tol = values["low"], values["high"], values["rel_tol"]
    if low <= 0:
        raise fail("[search].lam.low", f"must be > 0 (the search is in log lam), got {low!r}")
    if low >= high:
        raise fail("[search].lam", f"low = {low!r} must be below high = {high!r}")
    if not 0 < rel_tol < 0.5:
        raise fail("[search].lam.rel_tol", f"must be in (0, 0.5), got {rel_tol!r}")
    ints = {}
    for key, low_int, required in (("replicas", 1, True), ("max_rounds", 1, False), ("points_per_round", 1, False)):
        if key not in search:
            if required:
                raise fail(f"[search].{key}", "missing (collisions per cell and lam)")
            continue
        v = search[key]
        if not isinstance(v, int) or isinstance(v, bool) or v < low_int:
            raise fail(f"[search].{key}", f"must be a whole number >= {low_int}, got {v!r}")
        ints[key] = v
    theory_seed = search.get("theory_seed", True)
    if not isinstance(theory_seed, bool):
        raise fail("[search].theory_seed", f"must be true or false, got {theory_seed!r}")
    if isinstance(grid, dict):
        doc["grid"] = dict(grid) | {"lam": [low], "seeds": ints["replicas"]}
    base = campaign_from_doc(doc, text, source)
    return SearchSpec(base=base, low=low, high=high, rel_tol=rel_tol, theory_seed=theory_seed, source=text, **ints)
