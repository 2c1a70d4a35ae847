"""Readers of recorded mixed-reality experiments (docs/physics.md §6): long CSV, Vicon CSV, ROS 2 bags.

Every reader returns a ``RawLog``: per agent, its sample times (s) and 3-D positions (m, NaN rows
where the tracker lost the agent), its swarm and whether it is real. Readers only parse and check;
resampling, gaps, velocities and the projection onto the flight plane are ``kinematics``' work.

Formats (documented in ``docs/replay.md``):

* long CSV: one row per agent and sample, header ``time,agent,swarm,kind,x,y,z`` (``swarm``,
  ``kind`` and ``z`` optional; ``kind`` is ``real`` or ``virtual``), SI units unless the sidecar's
  ``log.length_unit`` / ``log.time_unit`` say otherwise; blank x/y/z cells are lost samples.
* Vicon CSV (Tracker / Nexus export): a section row (``Objects``, ``Segments`` or
  ``Trajectories``), the frame rate, the object-name row, the column row ``Frame, Sub Frame, ...``
  with ``TX, TY, TZ`` (or ``X, Y, Z``) per object, the units row (mm), then one row per frame with
  blank cells for lost frames. Virtual agents, which the tracker never sees, come from the
  sidecar's ``log.virtual_log`` (a long CSV on the same clock, shifted by ``log.time_offset``).
* ROS 2 bag (mcap or sqlite3 storage) read with ``rosbags`` (AnyReader): ``PoseStamped``,
  ``PointStamped``, ``TransformStamped`` topics, and ``tf2_msgs/TFMessage`` (agents are the
  ``child_frame_id``). Time is the header stamp (or the bag's receive time, ``log.time_source``).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from sweepengine.analysis.replay.rosbag import read_ros2_bag
from sweepengine.analysis.replay.sidecar import LENGTH_UNITS, ReplayError, Sidecar, parse_swarm
from sweepengine.analysis.replay.tracks import AgentTrack, RawLog, check_time_order


def detect_format(path: Path, sidecar: Sidecar) -> str:
    """The log's format: the sidecar's ``log.format``, else from the path (folder/.mcap/.db3 = bag)."""
    if sidecar.format:
        return sidecar.format
    if path.is_dir() or path.suffix in (".mcap", ".db3"):
        return "ros2_bag"
    try:
        with path.open(newline="") as fh:
            first = fh.readline().strip().strip(",").strip()
    except OSError as exc:
        raise ReplayError(f"{path.name}: cannot read the log ({exc.strerror})") from None
    return "vicon_csv" if first in ("Objects", "Segments", "Trajectories") else "long_csv"


def read_log(path: str | Path, sidecar: Sidecar) -> RawLog:
    """Read LOG in its format (``detect_format``), plus the sidecar's virtual log when given."""
    path = Path(path)
    if not path.exists():
        raise ReplayError(f"{path.name}: no such log file")
    fmt = detect_format(path, sidecar)
    if fmt == "long_csv":
        tracks = read_long_csv(path, sidecar)
    elif fmt == "vicon_csv":
        tracks = read_vicon_csv(path, sidecar)
    else:
        tracks = read_ros2_bag(path, sidecar)
    if sidecar.virtual_log:
        vpath = sidecar.resolve(sidecar.virtual_log)
        if not vpath.exists():
            raise ReplayError(f"{Path(sidecar.path).name}: log.virtual_log {sidecar.virtual_log!r}: no such file")
        for name, tr in read_long_csv(vpath, sidecar).items():
            if name in tracks:
                raise ReplayError(f"{vpath.name}: agent {name!r} is also in {path.name}")
            tracks[name] = tr
    _check_agents(path.name, tracks, sidecar)
    _check_span(path.name, tracks, sidecar)
    return RawLog(source=str(path), format=fmt, tracks=tracks)


def _check_agents(name: str, tracks: dict[str, AgentTrack], sidecar: Sidecar) -> None:
    if not tracks:
        raise ReplayError(f"{name}: the log holds no agent samples")
    missing = sorted(set(sidecar.agents) - set(tracks))
    if missing:
        raise ReplayError(f"{name}: agent(s) {', '.join(missing)} listed in the sidecar never appear in the log")
    swarms = {tr.swarm for tr in tracks.values()}
    if swarms != {0, 1}:
        raise ReplayError(f"{name}: the log must hold agents of both swarms A and B, found only {sorted(swarms)}")


#: largest plausible extent of a flight arena (m): a log spanning more was written in other units
MAX_SPAN_M = 500.0


def _check_span(name: str, tracks: dict[str, AgentTrack], sidecar: Sidecar) -> None:
    pts = np.concatenate([tr.xyz for tr in tracks.values()])
    pts = pts[np.isfinite(pts).all(axis=1)]
    span = float(np.max(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 0.0
    if span > MAX_SPAN_M:
        raise ReplayError(
            f"{name}: wrong units? positions span {span:.4g} m (> {MAX_SPAN_M:g} m) with "
            f"log.length_unit = {sidecar.length_unit!r}"
        )


def _cell_number(file: str, line: int, column: str, text: str, *, blank_ok: bool) -> float:
    text = text.strip()
    if not text:
        if blank_ok:
            return np.nan
        raise ReplayError(f"{file} line {line}, column '{column}': empty cell")
    try:
        value = float(text)
    except ValueError:
        raise ReplayError(f"{file} line {line}, column '{column}': not a number: {text!r}") from None
    if not np.isfinite(value):
        raise ReplayError(f"{file} line {line}, column '{column}': not a finite number: {text!r}")
    return value


LONG_COLUMNS = ("time", "agent", "swarm", "kind", "x", "y", "z")
_REQUIRED = ("time", "agent", "x", "y")


def read_long_csv(path: Path, sidecar: Sidecar) -> dict[str, AgentTrack]:
    """Tracks of a long CSV (see module docstring); lines starting with '#' are comments."""
    file = path.name
    with path.open(newline="") as fh:
        rows = [(k + 1, row) for k, row in enumerate(csv.reader(fh)) if row and not row[0].lstrip().startswith("#")]
    if not rows:
        raise ReplayError(f"{file}: empty log (no header line)")
    hline, raw_header = rows[0]
    header = [h.strip().lower() for h in raw_header]
    if any(not h or h[0].isdigit() or h[0] in "+-." for h in header):
        raise ReplayError(f"{file} line {hline}: bad header {','.join(raw_header)!r}: expected column names")
    unknown = [h for h in header if h not in LONG_COLUMNS]
    if unknown or len(set(header)) != len(header):
        what = f"unknown column(s) {', '.join(unknown)}" if unknown else "duplicate column names"
        raise ReplayError(f"{file} line {hline}: bad header: {what} (known: {', '.join(LONG_COLUMNS)})")
    missing = [h for h in _REQUIRED if h not in header]
    if missing:
        raise ReplayError(f"{file} line {hline}: missing column(s) {', '.join(missing)}")
    col = {h: k for k, h in enumerate(header)}
    samples: dict[str, list] = {}
    meta: dict[str, tuple[int, bool, int]] = {}
    for line, row in rows[1:]:
        if len(row) != len(header):
            raise ReplayError(f"{file} line {line}: expected {len(header)} fields, got {len(row)}")
        agent = row[col["agent"]].strip()
        if not agent:
            raise ReplayError(f"{file} line {line}, column 'agent': empty agent name")
        if agent in sidecar.ignore:
            continue
        info = sidecar.agents.get(agent)
        if sidecar.agents and info is None:
            raise ReplayError(f"{file} line {line}: unknown agent {agent!r} (not in the sidecar's [agents])")
        if "swarm" in col:
            swarm = parse_swarm(f"{file} line {line}, column 'swarm'", row[col["swarm"]])
        elif info is not None:
            swarm = info.swarm
        else:
            raise ReplayError(f"{file} line {line}: no swarm for agent {agent!r} (no swarm column, not in [agents])")
        if "kind" in col:
            kind = row[col["kind"]].strip().lower()
            if kind not in ("real", "virtual"):
                raise ReplayError(f"{file} line {line}, column 'kind': expected real or virtual, got {kind!r}")
            real = kind == "real"
        else:
            real = info.real if info is not None else False
        if info is not None and (info.swarm, info.real) != (swarm, real):
            raise ReplayError(
                f"{file} line {line}: agent {agent!r} is swarm {'AB'[swarm]}, {'real' if real else 'virtual'} "
                f"here but swarm {'AB'[info.swarm]}, {'real' if info.real else 'virtual'} in the sidecar"
            )
        if agent in meta and meta[agent][:2] != (swarm, real):
            raise ReplayError(
                f"{file} line {line}: agent {agent!r} changes swarm or kind (first seen line {meta[agent][2]})"
            )
        meta.setdefault(agent, (swarm, real, line))
        t = _cell_number(file, line, "time", row[col["time"]], blank_ok=False)
        xyz = [_cell_number(file, line, c, row[col[c]], blank_ok=True) for c in ("x", "y", "z") if c in col]
        if np.isnan(xyz).any() and not np.isnan(xyz).all():
            raise ReplayError(f"{file} line {line}: some of x, y, z are blank (a lost sample blanks them all)")
        if len(xyz) == 2:
            xyz.append(np.nan if np.isnan(xyz[0]) else 0.0)
        samples.setdefault(agent, []).append((line, t, *xyz))
    tracks = {}
    for agent, rows_a in samples.items():
        a = np.asarray(rows_a, dtype=np.float64)
        t = a[:, 1] * sidecar.time_scale
        check_time_order(f"{file}: agent {agent!r},", t, a[:, 0].astype(int))
        swarm, real, _ = meta[agent]
        tracks[agent] = AgentTrack(agent, swarm, real, t, a[:, 2:5] * sidecar.length_scale)
    return tracks


_VICON_SECTIONS = ("Objects", "Segments", "Trajectories")


def _vicon_object(name: str) -> str:
    """'Global Angle cf1:cf1' or 'cf1:cf1' or 'cf1' -> 'cf1'."""
    name = name.strip()
    if ":" in name:
        name = name.rsplit(":", 1)[1]
    return name.split(" ")[-1].strip()


def read_vicon_csv(path: Path, sidecar: Sidecar) -> dict[str, AgentTrack]:
    """Tracks of a Vicon Tracker/Nexus CSV export (mm; blank cells = lost frames)."""
    file = path.name
    with path.open(newline="") as fh:
        lines = list(csv.reader(fh))
    if len(lines) < 5:
        raise ReplayError(f"{file}: bad header: a Vicon export needs 5 header rows, the file has {len(lines)}")
    section = lines[0][0].strip() if lines[0] else ""
    if section not in _VICON_SECTIONS:
        raise ReplayError(f"{file} line 1: bad header: expected {' or '.join(_VICON_SECTIONS)}, got {section!r}")
    rate = _cell_number(file, 2, "frame rate", lines[1][0] if lines[1] else "", blank_ok=False)
    if rate <= 0:
        raise ReplayError(f"{file} line 2: frame rate must be > 0, got {rate:g}")
    names, columns, units = lines[2], [c.strip() for c in lines[3]], [u.strip() for u in lines[4]]
    if columns[:2] != ["Frame", "Sub Frame"]:
        raise ReplayError(
            f"{file} line 4: bad header: expected 'Frame, Sub Frame, ...', got {', '.join(columns[:2])!r}"
        )
    starts = [(k, _vicon_object(n)) for k, n in enumerate(names) if k >= 2 and n.strip()]
    if not starts:
        raise ReplayError(f"{file} line 3: no object names")
    objects = {}
    for j, (k0, obj) in enumerate(starts):
        k1 = starts[j + 1][0] if j + 1 < len(starts) else len(columns)
        block = {c: k for k, c in enumerate(columns[k0:k1], start=k0)}
        axes = [a for a in ("TX", "TY", "TZ") if a in block] or [a for a in ("X", "Y", "Z") if a in block]
        if len(axes) != 3:
            raise ReplayError(f"{file} line 4: missing columns: object {obj!r} has no TX, TY, TZ (or X, Y, Z) columns")
        idx = [block[a] for a in axes]
        scale = []
        for a, k in zip(axes, idx, strict=True):
            unit = units[k] if k < len(units) else ""
            if unit not in LENGTH_UNITS:
                known = ", ".join(LENGTH_UNITS)
                raise ReplayError(f"{file} line 5, column '{obj} {a}': unknown length unit {unit!r} (expected {known})")
            scale.append(LENGTH_UNITS[unit])
        if obj in sidecar.ignore:
            continue
        if obj not in sidecar.agents:
            raise ReplayError(f"{file} line 3: unknown agent {obj!r} (not in the sidecar's [agents]; or log.ignore it)")
        if obj in objects:
            raise ReplayError(f"{file} line 3: object {obj!r} appears twice")
        objects[obj] = (idx, np.asarray(scale))
    data = []
    for k, row in enumerate(lines[5:], start=6):
        if not any(c.strip() for c in row):
            break  # a blank row ends the section
        if len(row) < len(columns):
            row = row + [""] * (len(columns) - len(row))
        frame = _cell_number(file, k, "Frame", row[0], blank_ok=False)
        sub = _cell_number(file, k, "Sub Frame", row[1], blank_ok=True)
        cells = [_cell_number(file, k, columns[c], row[c], blank_ok=True) for obj in objects for c in objects[obj][0]]
        data.append((k, frame + (0.0 if np.isnan(sub) else sub) * 1e-3, *cells))
    if not data:
        raise ReplayError(f"{file}: no frames after the header")
    a = np.asarray(data, dtype=np.float64)
    rows_at, frames = a[:, 0].astype(int), a[:, 1]
    bad = np.flatnonzero(np.diff(frames) <= 0)
    if bad.size:
        k = bad[0] + 1
        raise ReplayError(
            f"{file} line {rows_at[k]}: non-monotonic time: frame {frames[k]:g} does not follow frame {frames[k - 1]:g}"
        )
    t = (np.floor(frames) - np.floor(frames[0])) / rate + sidecar.time_offset
    tracks = {}
    for j, (obj, (_, scale)) in enumerate(objects.items()):
        xyz = a[:, 2 + 3 * j : 5 + 3 * j] * scale
        lost = np.isnan(xyz).any(axis=1)
        xyz[lost] = np.nan
        info = sidecar.agents[obj]
        tracks[obj] = AgentTrack(obj, info.swarm, info.real, t.copy(), xyz)
    return tracks
