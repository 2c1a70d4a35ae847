"""Campaign files: TOML -> a frozen, validated ``CampaignSpec``.

A campaign is a grid over the model's parameters (docs/physics.md §1–2): collision angle theta
(rad, 0 = head-on), coupling lam, Morse repulsion C and length l (attraction length 1),
self-propulsion alpha, N agents per swarm, optional asymmetric axes N_B / alpha_B (swarm B's agent
count and self-propulsion; without them swarm B has N and alpha), and ``seeds`` replicas per cell.
``[fixed]`` holds what all cells share (friction beta, initial distance D, duration T, step dt,
save_interval of the decimated series, optional snapshot_interval); ``[run]`` holds how to run it
(device, systems_per_batch, cells_per_unit, optional fast_math, early_exit = true by default:
decided collisions stop integrating, kernels/exit.py; pair_loop = "all" by default, "serial": the
CPU path, a thread per system, the default's results bit for bit, or "tiles": each pair once in
warp tiles, or packed up to 32 agents, kernels/tiles.py).

Every problem is reported before anything runs as one ``CampaignError`` line naming the key,
e.g. ``campaign.toml: [grid].lam: empty axis``. ``CampaignSpec.canonical`` is the campaign's
canonical text (axes expanded, numbers normalised, cosmetic keys and how-to-run keys dropped):
identical physics gives identical text, whose hash identifies a store and seeds its cells.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sweepengine.specs import DELAY_SCOPES, PAIR_LOOPS, check_device, check_pair_loop, steps_of

#: float grid axes with their lower bound (inclusive?) and the problem's wording
FLOAT_AXES: dict[str, tuple[float | None, bool]] = {
    "theta": (-math.pi, True),
    "lam": (0.0, True),
    "C": (0.0, False),
    "l": (0.0, False),
    "alpha": (0.0, False),
    "alpha_B": (0.0, False),
    "tau": (0.0, True),
    "noise": (0.0, True),
}
INT_AXES = ("N", "N_B")
REQUIRED_AXES = ("theta", "lam", "C", "l", "alpha", "N")
OPTIONAL_AXES = ("N_B", "alpha_B", "tau", "noise")
#: store order of the grid axes (``seed`` = replica index, last)
AXIS_ORDER = ("theta", "lam", "C", "l", "alpha", "N", "N_B", "alpha_B", "tau", "noise")
#: value of an optional axis that a campaign leaves out (N_B, alpha_B: swarm A's)
AXIS_DEFAULTS = {"tau": 0.0, "noise": 0.0}
MAX_AGENTS = 1024  # agents per system with pair_loop = "serial" (a thread per system, CPU)
#: agents per system of the block kernels (pair_loop "all", the delay and noise kernel):
#: one thread per agent in one block, kernels/launch.py MAX_BLOCK (tests/test_campaign.py checks)
BLOCK_AGENTS = 512

FIXED_KEYS = {
    "beta": "required",
    "D": "required",
    "T": "required",
    "dt": "required",
    "save_interval": "one of save_interval / save_every",
    "save_every": "one of save_interval / save_every",
    "snapshot_interval": "optional",
    "relax_iterations": "optional",
    "speed_limit_factor": "optional",
    "delay_scope": "optional",
}
RUN_KEYS = ("device", "systems_per_batch", "cells_per_unit", "fast_math", "early_exit", "pair_loop")
TOP_KEYS = ("name", "description", "grid", "fixed", "run")


class CampaignError(ValueError):
    """A malformed campaign: the message is one line naming the file, the key and the problem."""


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign.

    axes: grid axis -> values in campaign order (theta rad, lam, C, l, alpha floats; N, N_B int
    agents; tau delay, noise D_xi, default [0.0]: docs/delay-noise.md); seeds: replicas per cell;
    beta, D, T, dt, save_interval, snapshot_interval, relax_iterations, speed_limit_factor,
    delay_scope ("all" | "inter"): the [fixed] table in model units; device,
    systems_per_batch, cells_per_unit, fast_math, early_exit, pair_loop ("all" | "serial" |
    "tiles", "serial" CPU only): the [run] table.
    """

    axes: dict[str, tuple]
    seeds: int
    beta: float
    D: float
    T: float
    dt: float
    save_interval: float
    snapshot_interval: float | None = None
    relax_iterations: int = 3000
    speed_limit_factor: float = 10.0
    delay_scope: str = "all"
    device: str = "cpu"
    systems_per_batch: int = 256
    cells_per_unit: int = 16
    fast_math: bool | None = None
    early_exit: bool = True
    pair_loop: str = "all"
    name: str = ""
    description: str = ""
    source: str = field(default="", repr=False, compare=False)

    @property
    def grid_axes(self) -> tuple[str, ...]:
        """The campaign's grid axes in store order, ``seed`` last."""
        return tuple(a for a in AXIS_ORDER if a in self.axes) + ("seed",)

    def coords(self) -> dict[str, np.ndarray]:
        """Coordinate values of every grid axis (seed = replica index 0..seeds-1)."""
        out = {}
        for a in self.grid_axes[:-1]:
            out[a] = np.asarray(self.axes[a], dtype=np.int64 if a in INT_AXES else np.float64)
        out["seed"] = np.arange(self.seeds, dtype=np.int64)
        return out

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.coords().values())

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))

    @property
    def fixed(self) -> dict:
        """The [fixed] table, normalised (stored in the store's attrs)."""
        return {
            "beta": self.beta,
            "D": self.D,
            "T": self.T,
            "dt": self.dt,
            "save_interval": self.save_interval,
            "snapshot_interval": self.snapshot_interval,
            "relax_iterations": self.relax_iterations,
            "speed_limit_factor": self.speed_limit_factor,
            "delay_scope": self.delay_scope,
        }

    @property
    def canonical(self) -> str:
        """Canonical TOML text of the physics (parses back to an equal spec)."""
        lines = ["# sweepengine canonical campaign", "[grid]"]
        for a in self.grid_axes[:-1]:
            lines.append(f"{a} = [{', '.join(_num(v) for v in self.axes[a])}]")
        lines += [f"seeds = {self.seeds}", "", "[fixed]"]
        for k, v in self.fixed.items():
            if k == "delay_scope":  # the default "all" is left out: older campaigns keep their hash
                if v != "all":
                    lines.append(f'{k} = "{v}"')
            elif v is not None:
                lines.append(f"{k} = {_num(v)}")
        run = [] if self.fast_math is None else [f"fast_math = {'true' if self.fast_math else 'false'}"]
        if not self.early_exit:  # on (the default) adds nothing: stores made with it keep their hash
            run.append("early_exit = false")
        if self.pair_loop != "all":  # like fast_math: round-off differs, so the store does too
            run.append(f'pair_loop = "{self.pair_loop}"')
        if run:
            lines += ["", "[run]", *run]
        return "\n".join(lines) + "\n"

    @property
    def seed_text(self) -> str:
        """The canonical text that seeds the cells (``grid.cell_seeds``): early_exit and pair_loop
        left out, so that a campaign with and without them runs the same collisions (its stores
        still differ)."""
        if self.early_exit and self.pair_loop == "all":
            return self.canonical
        defaults = {"early_exit": True, "pair_loop": "all"}
        return CampaignSpec(**{f: getattr(self, f) for f in self.__dataclass_fields__} | defaults).canonical

    @property
    def campaign_hash(self) -> str:
        """sha256 of the canonical text (hex)."""
        return hashlib.sha256(self.canonical.encode()).hexdigest()

    def with_device(self, device: str) -> CampaignSpec:
        """The same campaign run on another device (not part of its identity)."""
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        kw["device"] = check_device(device)
        check_pair_loop(self.pair_loop, kw["device"])
        return CampaignSpec(**kw)


def _num(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        raise TypeError("bool is not a number here")
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file (CampaignError on any problem, naming the key)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read campaign file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{path}: not a UTF-8 text file") from None
    return parse_campaign(text, source=str(path))


def parse_campaign(text: str, source: str = "campaign.toml") -> CampaignSpec:
    """Validate campaign TOML ``text``; ``source`` names it in error messages."""
    return campaign_from_doc(load_toml(text, source), text, source)


def load_toml(text: str, source: str) -> dict:
    """The TOML document ``text`` (CampaignError naming ``source`` on a syntax error)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{source}: TOML syntax error: {exc}") from None


def campaign_from_doc(doc: dict, text: str, source: str) -> CampaignSpec:
    """Validate a parsed campaign document (``parse_campaign`` after TOML; search campaigns reuse it)."""

    def fail(key: str, problem: str) -> CampaignError:
        return CampaignError(f"{source}: {key}: {problem}")

    if "search" in doc:
        raise fail("[search]", "a search campaign: run it with `sweepengine run` (sweepengine.search), not as a grid")
    _no_unknown(doc, TOP_KEYS + ("search",), "", fail)  # a [search] table makes a search campaign (above)
    for key in ("name", "description"):
        if key in doc and not isinstance(doc[key], str):
            raise fail(key, f"must be a string, got {_type(doc[key])}")
    tables = {}
    for key in ("grid", "fixed", "run"):
        value = doc.get(key, {} if key == "run" else None)
        if value is None:
            raise fail(f"[{key}]", "missing table")
        if not isinstance(value, dict):
            raise fail(f"[{key}]", f"must be a table, got {_type(value)}")
        tables[key] = value
    grid, fixed, run = tables["grid"], tables["fixed"], tables["run"]

    # [grid]
    _no_unknown(grid, REQUIRED_AXES + OPTIONAL_AXES + ("seeds",), "[grid].", fail)
    axes: dict[str, tuple] = {}
    for name in REQUIRED_AXES + OPTIONAL_AXES:
        if name not in grid:
            if name in REQUIRED_AXES:
                raise fail(f"[grid].{name}", "missing axis")
            continue
        axes[name] = _axis(grid[name], name, lambda problem, n=name: fail(f"[grid].{n}", problem))
    if "seeds" not in grid:
        raise fail("[grid].seeds", "missing (replicas per cell)")
    seeds = _int(grid["seeds"], lambda p: fail("[grid].seeds", p), low=1)
    n_max = max(axes["N"]) + max(axes.get("N_B", axes["N"]))
    if n_max > MAX_AGENTS:
        raise fail("[grid].N", f"{n_max} agents per system exceed the limit of {MAX_AGENTS}")

    # [fixed]
    _no_unknown(fixed, tuple(FIXED_KEYS), "[fixed].", fail)
    for key, need in FIXED_KEYS.items():
        if need == "required" and key not in fixed:
            raise fail(f"[fixed].{key}", "missing")
    f = {}
    for key in ("beta", "D", "T", "dt", "speed_limit_factor"):
        if key in fixed:
            f[key] = _float(fixed[key], lambda p, k=key: fail(f"[fixed].{k}", p), low=0.0, inclusive=False)
    if ("save_interval" in fixed) == ("save_every" in fixed):
        raise fail("[fixed].save_interval", "give exactly one of save_interval (time) or save_every (steps)")
    if "save_every" in fixed:
        f["save_interval"] = _int(fixed["save_every"], lambda p: fail("[fixed].save_every", p), low=1) * f["dt"]
    else:
        f["save_interval"] = _float(fixed["save_interval"], lambda p: fail("[fixed].save_interval", p), 0.0, False)
    for key in ("T", "save_interval"):
        try:
            steps_of(f[key], f["dt"], key)
        except ValueError:
            raise fail(f"[fixed].{key}", f"{f[key]!r} is not a positive whole multiple of dt = {f['dt']!r}") from None
    try:
        steps_of(f["T"], f["save_interval"], "T")
    except ValueError:
        raise fail(
            "[fixed].T", f"{f['T']!r} is not a whole multiple of save_interval = {f['save_interval']!r}"
        ) from None
    if "snapshot_interval" in fixed:
        snap = _float(fixed["snapshot_interval"], lambda p: fail("[fixed].snapshot_interval", p), 0.0, False)
        try:
            steps_of(snap, f["save_interval"], "snapshot_interval")
            steps_of(f["T"], snap, "T")
        except ValueError:
            raise fail(
                "[fixed].snapshot_interval",
                f"{snap!r} must be a whole multiple of save_interval = {f['save_interval']!r} dividing T",
            ) from None
        f["snapshot_interval"] = snap
    short = [t for t in axes.get("tau", ()) if 0 < t < f["dt"] * (1 - 1e-9)]
    if short:  # the delayed state would lie inside the step being taken
        raise fail("[grid].tau", f"{short[0]!r} is below dt = {f['dt']!r} (tau must be 0 or >= dt)")
    if "delay_scope" in fixed:
        scope = fixed["delay_scope"]
        if scope not in DELAY_SCOPES:
            shown = repr(scope) if isinstance(scope, str) else _type(scope)
            raise fail("[fixed].delay_scope", f"{shown} is not one of {', '.join(map(repr, DELAY_SCOPES))}")
        f["delay_scope"] = scope
    if "relax_iterations" in fixed:
        f["relax_iterations"] = _int(fixed["relax_iterations"], lambda p: fail("[fixed].relax_iterations", p), low=0)

    # [run]
    _no_unknown(run, RUN_KEYS, "[run].", fail)
    r = {}
    if "device" in run:
        if not isinstance(run["device"], str):
            raise fail("[run].device", f"must be a string, got {_type(run['device'])}")
        try:
            r["device"] = check_device(run["device"])
        except ValueError:
            raise fail("[run].device", f"{run['device']!r} is not one of 'cpu', 'cuda', 'cuda:N'") from None
    for key in ("systems_per_batch", "cells_per_unit"):
        if key in run:
            r[key] = _int(run[key], lambda p, k=key: fail(f"[run].{k}", p), low=1)
    for key in ("fast_math", "early_exit"):
        if key in run:
            if not isinstance(run[key], bool):
                raise fail(f"[run].{key}", f"must be true or false, got {_type(run[key])}")
            r[key] = run[key]
    if "pair_loop" in run:
        if run["pair_loop"] not in PAIR_LOOPS:
            shown = repr(run["pair_loop"]) if isinstance(run["pair_loop"], str) else _type(run["pair_loop"])
            removed = run["pair_loop"] == "newton"
            gone = ' ("newton" was removed: slower than "all" on the GPU, bench/README.md)' if removed else ""
            raise fail("[run].pair_loop", f"{shown} is not one of {', '.join(map(repr, PAIR_LOOPS))}{gone}")
        try:
            check_pair_loop(run["pair_loop"], r.get("device", "cpu"))
        except ValueError as exc:
            raise fail("[run].pair_loop", str(exc)) from None
        r["pair_loop"] = run["pair_loop"]
    pair_loop = r.get("pair_loop", "all")
    if pair_loop != "serial" and n_max > BLOCK_AGENTS:  # refused here, before a store is made
        raise fail(
            "[grid].N",
            f"{n_max} agents per system exceed {BLOCK_AGENTS}, the most that one thread block of "
            f'pair_loop = "{pair_loop}" holds (pair_loop = "serial", CPU only, takes up to {MAX_AGENTS})',
        )
    return CampaignSpec(
        axes=axes,
        seeds=seeds,
        name=doc.get("name", ""),
        description=doc.get("description", ""),
        source=text,
        **f,
        **r,
    )


def _no_unknown(table: dict, known: tuple[str, ...], prefix: str, fail) -> None:
    for key in table:
        if key not in known:
            raise fail(f"{prefix}{key}", f"unknown key (known: {', '.join(known)})")


def _type(value) -> str:
    return {bool: "a boolean", str: "a string", list: "a list", dict: "a table"}.get(type(value), type(value).__name__)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _float(value, fail, low: float | None = None, inclusive: bool = True) -> float:
    if not _is_number(value):
        raise fail(f"must be a number, got {_type(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise fail(f"must be finite, got {value!r}")
    if low is not None and (value < low if inclusive else value <= low):
        raise fail(f"must be {'>=' if inclusive else '>'} {low:g}, got {value!r}")
    return value


def _int(value, fail, low: int) -> int:
    if isinstance(value, float) and math.isfinite(value) and value == round(value):
        value = int(value)
    if not isinstance(value, int) or isinstance(value, bool):
        raise fail(f"must be a whole number, got {_type(value) if not _is_number(value) else repr(value)}")
    if value < low:
        raise fail(f"must be >= {low}, got {value}")
    return value


def _axis(raw, name: str, fail) -> tuple:
    """Expand one grid axis (a number, a list, or {start, stop, num[, log]}) and check its values."""
    if isinstance(raw, dict):
        for key in raw:
            if key not in ("start", "stop", "num", "log"):
                raise fail(f"unknown range key {key!r} (known: start, stop, num, log)")
        for key in ("start", "stop", "num"):
            if key not in raw:
                raise fail(f"range needs {key!r}")
        start = _float(raw["start"], lambda p: fail(f"start {p}"))
        stop = _float(raw["stop"], lambda p: fail(f"stop {p}"))
        num = _int(raw["num"], lambda p: fail(f"num {p}"), low=0)
        if num == 0:
            raise fail("empty axis (num = 0)")
        log = raw.get("log", False)
        if not isinstance(log, bool):
            raise fail(f"log must be true or false, got {_type(log)}")
        if log and (start <= 0 or stop <= 0):
            raise fail("log spacing needs start > 0 and stop > 0")
        values = (np.geomspace if log else np.linspace)(start, stop, num).tolist()
        if name in INT_AXES:
            values = [round(v) for v in values]
    elif isinstance(raw, list):
        if not raw:
            raise fail("empty axis")
        values = list(raw)
    elif _is_number(raw):
        values = [raw]
    else:
        raise fail(f"must be a number, a list or {{start, stop, num}}, got {_type(raw)}")
    if name in INT_AXES:
        out = tuple(_int(v, lambda p: fail(p), low=1) for v in values)
    else:
        low, inclusive = FLOAT_AXES[name]
        out = tuple(_float(v, lambda p: fail(p), low, inclusive) for v in values)
        if name == "theta" and max(out) > math.pi:
            raise fail(f"must be in [-pi, pi] (radians), got {max(out)!r}")
    if len(set(out)) != len(out):
        raise fail(f"duplicate values in {list(out)}")
    return out


#: the embedded default campaign (``sweepengine run`` without a campaign file); campaigns/quickstart.toml
#: holds the same text (tests/test_campaign.py keeps the two equal).
QUICKSTART = """\
# Quickstart: the README's example (CPU, 10-30 s).
# Two swarms of N = 10 collide at nearly head-on angles; the coupling lam sweeps across the
# scatter -> mill -> flock transition (theory: lam_min ~ 0.71 for N = 10, docs/physics.md §4).
# Paper parameters: alpha = 1, beta = 5, C = 10/9, l = 0.75 (Hindes et al., Phys. Rev. E 103,
# 062602, 2021).
name = "quickstart"
description = "N = 10 per swarm, lam across the scatter-mill transition, 2 angles, 2 replicas"

[grid]
theta = [0.1, 0.3]                             # collision angle (rad), 0 = head-on
lam = {start = 0.2, stop = 8.0, num = 12, log = true}
C = [1.1111111111111112]                       # 10/9
l = [0.75]
alpha = [1.0]
N = [10]                                       # agents per swarm
seeds = 2                                      # replicas per cell

[fixed]
beta = 5.0
D = 25.0                                       # initial distance of the centres of mass
T = 300.0
dt = 0.02
save_interval = 1.0                            # decimation of the stored time series

[run]
device = "cpu"
systems_per_batch = 64
cells_per_unit = 8
"""


def default_campaign() -> CampaignSpec:
    """The embedded quickstart campaign."""
    return parse_campaign(QUICKSTART, source="<quickstart>")
