"""ROS 2 bag reader (mcap or sqlite3 storage) through ``rosbags`` (its AnyReader; no own parser).

Pose topics (``geometry_msgs/msg/PoseStamped``, ``PointStamped``, ``TransformStamped``) give one
agent each: the sidecar's ``agents.NAME.topic``, else the first namespace of the topic
(``/cf1/pose`` -> ``cf1``). ``tf2_msgs/msg/TFMessage`` topics give one agent per
``child_frame_id``. Times are header stamps (``log.time_source = "header"``) or the bag's record
times (``"bag"``), in s; positions in the sidecar's ``log.length_unit`` (ROS convention: m).
docs/physics.md §6: real robots from motion capture, virtual agents from the ground station.
``rosbags`` is a core dependency; where it cannot be imported, reading a bag is a ReplayError
naming ``pip install rosbags`` (one line, exit 2), not a traceback.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sweepengine.analysis.replay.sidecar import ReplayError, Sidecar
from sweepengine.analysis.replay.tracks import AgentTrack, check_time_order

POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": lambda m: m.pose.position,
    "geometry_msgs/msg/PointStamped": lambda m: m.point,
    "geometry_msgs/msg/TransformStamped": lambda m: m.transform.translation,
}
TF_TYPE = "tf2_msgs/msg/TFMessage"


def _agent_of_topic(topic: str, sidecar: Sidecar) -> str:
    for name, info in sidecar.agents.items():
        if info.topic == topic:
            return name
    parts = [p for p in topic.split("/") if p]
    return parts[0] if parts else topic


def _stamp(header) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def read_ros2_bag(path: Path, sidecar: Sidecar) -> dict[str, AgentTrack]:
    """Tracks of a ROS 2 bag folder (or its .mcap / .db3 file's folder)."""
    file = path.name
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ReplayError(f"{file}: reading a ROS 2 bag needs the rosbags package: pip install rosbags") from None
    bag = path if path.is_dir() else path.parent
    samples: dict[str, list[tuple[float, float, float, float]]] = {}
    where_of: dict[str, str] = {}
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises several types for unreadable bags
        raise ReplayError(f"{file}: not a readable ROS 2 bag ({type(exc).__name__}: {exc})") from None
    try:
        wanted = [c for c in reader.connections if c.msgtype in POSE_TYPES or c.msgtype == TF_TYPE]
        if not wanted:
            found = ", ".join(sorted(f"{c.topic} ({c.msgtype})" for c in reader.connections)) or "none"
            raise ReplayError(f"{file}: missing columns: no pose or transform topics (found: {found})")
        count: dict[str, int] = {}
        for conn, stamp_ns, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            count[conn.topic] = count.get(conn.topic, 0) + 1
            if conn.msgtype == TF_TYPE:
                entries = [(tf.child_frame_id, tf.header, tf.transform.translation) for tf in msg.transforms]
            else:
                entries = [(_agent_of_topic(conn.topic, sidecar), msg.header, POSE_TYPES[conn.msgtype](msg))]
            for agent, header, p in entries:
                if agent in sidecar.ignore:
                    continue
                if agent not in sidecar.agents:
                    raise ReplayError(
                        f"{file}: topic {conn.topic!r} message {count[conn.topic]}: unknown agent {agent!r} "
                        "(not in the sidecar's [agents]; or log.ignore it)"
                    )
                t = _stamp(header) if sidecar.time_source == "header" else stamp_ns * 1e-9
                samples.setdefault(agent, []).append((t, p.x, p.y, p.z))
                where_of.setdefault(agent, conn.topic)
    finally:
        reader.close()
    tracks = {}
    for agent, rows in samples.items():
        a = np.asarray(rows, dtype=np.float64)
        t = a[:, 0]  # ROS stamps are seconds
        check_time_order(f"{file}: topic {where_of[agent]!r} agent {agent!r}", t)
        info = sidecar.agents[agent]
        xyz = a[:, 1:4] * sidecar.length_scale
        xyz[~np.isfinite(xyz).all(axis=1)] = np.nan
        tracks[agent] = AgentTrack(agent, info.swarm, info.real, t, xyz)
    return tracks
