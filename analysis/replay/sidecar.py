"""The replay sidecar (TOML): what a recorded log lacks (docs/physics.md §6).

A motion-capture or ROS log holds positions and times only; the sidecar gives each agent's swarm
(A or B) and whether it is a real robot or a virtual agent, the log's units, and the experiment's
dimensional parameters (c_r, l_r, c_a, l_a, alpha, beta, lam), which ``sweepengine.units`` turns
into the model's (C, l, alpha, beta, lam). The keys are documented in ``docs/replay.md``. Every
error is a ``ReplayError`` whose one-line message names the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from sweepengine.units import DimensionalParameters

#: metres per unit of every accepted length unit
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
#: seconds per unit of every accepted time unit
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
FORMATS = ("long_csv", "vicon_csv", "ros2_bag")

_LOG_KEYS = {"format", "length_unit", "time_unit", "virtual_log", "time_source", "time_offset", "ignore"}
_REPLAY_KEYS = {"sample_interval", "max_gap", "smoothing_window", "theta", "tau"}
_PARAM_KEYS = {"c_r", "l_r", "c_a", "l_a", "alpha", "beta", "lam", "alpha_b", "lam_b"}
_AGENT_KEYS = {"swarm", "real", "topic"}


class ReplayError(ValueError):
    """A malformed log or sidecar: the message is one line naming the file and line or field."""


@dataclass(frozen=True)
class AgentInfo:
    """One agent: swarm 0 (A) or 1 (B), real robot or virtual, optional ROS topic."""

    name: str
    swarm: int
    real: bool
    topic: str | None = None


@dataclass(frozen=True)
class Sidecar:
    """Parsed, validated sidecar. Times in s and lengths in m after the units are applied."""

    path: str
    params: DimensionalParameters
    agents: dict[str, AgentInfo] = field(default_factory=dict)
    format: str | None = None
    length_unit: str = "m"
    time_unit: str = "s"
    virtual_log: str | None = None
    time_source: str = "header"
    time_offset: float = 0.0
    ignore: tuple[str, ...] = ()
    sample_interval: float | None = None
    max_gap: float | None = None
    smoothing_window: float | None = None
    theta: float | None = None
    tau: float | None = None

    @property
    def length_scale(self) -> float:
        """Metres per log length unit."""
        return LENGTH_UNITS[self.length_unit]

    @property
    def time_scale(self) -> float:
        """Seconds per log time unit."""
        return TIME_UNITS[self.time_unit]

    def resolve(self, relative: str) -> Path:
        """A path named in the sidecar, relative to the sidecar's folder."""
        p = Path(relative)
        return p if p.is_absolute() else Path(self.path).parent / p


def _number(where: str, value, *, positive: bool = False, allow_zero: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ReplayError(f"{where}: expected a finite number, got {value!r}")
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        raise ReplayError(f"{where}: must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return float(value)


def _table(where: str, value) -> dict:
    if not isinstance(value, dict):
        raise ReplayError(f"{where}: expected a table, got {value!r}")
    return value


def _unknown(where: str, table: dict, known: set[str]) -> None:
    extra = sorted(set(table) - known)
    if extra:
        raise ReplayError(f"{where}: unknown key(s) {', '.join(extra)} (known: {', '.join(sorted(known))})")


def parse_swarm(where: str, value) -> int:
    """'A'/'B' (any case) or 0/1 -> 0/1, else ReplayError naming ``where``."""
    if isinstance(value, str) and value.strip().upper() in ("A", "B"):
        return 0 if value.strip().upper() == "A" else 1
    if isinstance(value, int) and not isinstance(value, bool) and value in (0, 1):
        return int(value)
    raise ReplayError(f"{where}: expected swarm 'A' or 'B', got {value!r}")


def load_sidecar(path: str | Path) -> Sidecar:
    """Read and validate META.toml; ReplayError with a one-line message on any problem."""
    path = Path(path)
    name = path.name
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ReplayError(f"{name}: no such sidecar file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ReplayError(f"{name}: not valid TOML ({str(exc).splitlines()[0]})") from None
    _unknown(name, raw, {"log", "replay", "params", "agents"})
    log = _table(f"{name} [log]", raw.get("log", {}))
    _unknown(f"{name} [log]", log, _LOG_KEYS)
    rep = _table(f"{name} [replay]", raw.get("replay", {}))
    _unknown(f"{name} [replay]", rep, _REPLAY_KEYS)
    if "params" not in raw:
        raise ReplayError(f"{name}: missing table [params] (c_r, l_r, c_a, l_a, alpha, beta, lam)")
    par = _table(f"{name} [params]", raw["params"])
    _unknown(f"{name} [params]", par, _PARAM_KEYS)
    values = {}
    for key in ("c_r", "l_r", "c_a", "l_a", "alpha", "beta", "lam", "alpha_b", "lam_b"):
        if key not in par:
            if key in ("alpha_b", "lam_b"):
                continue
            raise ReplayError(f"{name}: params.{key} is missing")
        values[key] = _number(f"{name}: params.{key}", par[key])
    try:
        params = DimensionalParameters(**values)
    except ValueError as exc:
        raise ReplayError(f"{name}: params.{exc}") from None

    kw: dict = {}
    fmt = log.get("format")
    if fmt is not None and fmt not in FORMATS:
        raise ReplayError(f"{name}: log.format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    kw["format"] = fmt
    for key, units in (("length_unit", LENGTH_UNITS), ("time_unit", TIME_UNITS)):
        if key in log:
            if log[key] not in units:
                raise ReplayError(f"{name}: log.{key}: unknown unit {log[key]!r} (known: {', '.join(units)})")
            kw[key] = log[key]
    if "virtual_log" in log:
        if not isinstance(log["virtual_log"], str) or not log["virtual_log"]:
            raise ReplayError(f"{name}: log.virtual_log must be a file name, got {log['virtual_log']!r}")
        kw["virtual_log"] = log["virtual_log"]
    if "time_source" in log:
        if log["time_source"] not in ("header", "bag"):
            raise ReplayError(f"{name}: log.time_source must be 'header' or 'bag', got {log['time_source']!r}")
        kw["time_source"] = log["time_source"]
    if "time_offset" in log:
        kw["time_offset"] = _number(f"{name}: log.time_offset", log["time_offset"])
    if "ignore" in log:
        if not isinstance(log["ignore"], list) or not all(isinstance(s, str) for s in log["ignore"]):
            raise ReplayError(f"{name}: log.ignore must be a list of agent names")
        kw["ignore"] = tuple(log["ignore"])
    for key in ("sample_interval", "max_gap", "smoothing_window", "tau"):
        if key in rep:
            kw[key] = _number(f"{name}: replay.{key}", rep[key], positive=True, allow_zero=False)
    if "theta" in rep:
        kw["theta"] = _number(f"{name}: replay.theta", rep["theta"])
    if params.alpha == 0 and "tau" not in kw:  # the default time scale is 1/alpha (sweepengine.units)
        why = "the time scale in s; the default 1/alpha is undefined"
        raise ReplayError(f"{name}: params.alpha = 0 needs replay.tau ({why})")

    agents = {}
    for agent, info in _table(f"{name} [agents]", raw.get("agents", {})).items():
        where = f"{name}: agents.{agent}"
        info = _table(where, info)
        _unknown(where, info, _AGENT_KEYS)
        if "swarm" not in info:
            raise ReplayError(f"{where}.swarm is missing")
        real = info.get("real", False)
        if not isinstance(real, bool):
            raise ReplayError(f"{where}.real: expected true or false, got {real!r}")
        topic = info.get("topic")
        if topic is not None and not isinstance(topic, str):
            raise ReplayError(f"{where}.topic: expected a topic name, got {topic!r}")
        agents[str(agent)] = AgentInfo(str(agent), parse_swarm(f"{where}.swarm", info["swarm"]), real, topic)
    return Sidecar(path=str(path), params=params, agents=agents, **kw)
