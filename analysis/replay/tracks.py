"""What every log reader returns: per-agent raw tracks and the parsed log (no parsing here).

``readers`` (CSV, Vicon) and ``rosbag`` (ROS 2 bags) both build these; ``kinematics`` consumes
them. Times in s, positions in m (NaN rows where the tracker lost the agent).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sweepengine.analysis.replay.sidecar import ReplayError


@dataclass(frozen=True)
class AgentTrack:
    """One agent's raw samples: times t [n] (s), positions xyz [n, 3] (m; NaN where lost)."""

    name: str
    swarm: int
    real: bool
    t: np.ndarray
    xyz: np.ndarray


@dataclass(frozen=True)
class RawLog:
    """A parsed recording: its tracks by agent name, the format and source file."""

    source: str
    format: str
    tracks: dict[str, AgentTrack]


def check_time_order(where: str, t: np.ndarray, lines: np.ndarray | None = None) -> None:
    """ReplayError naming the first sample whose time is not after the previous one."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = bad[0] + 1
        at = f"line {lines[k]}" if lines is not None else f"sample {k}"
        prev = f"line {lines[k - 1]}" if lines is not None else f"sample {k - 1}"
        raise ReplayError(f"{where} {at}: time {t[k]:.6g} is not after the previous sample's {t[k - 1]:.6g} ({prev})")
