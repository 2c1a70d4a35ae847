"""Make the replay test fixtures: one engine run, degraded the way real mixed-reality logs are.

docs/physics.md §6 (the paper's "8 real vs 8 virtual" case, scaled down): N = 5 agents per swarm,
swarm A = four Crazyflies tracked by motion capture (cf1..cf4) + one virtual agent (va5), swarm
B = five virtual agents (vb1..vb5). The engine (``sweepengine.engine.simulate``) runs one
collision that ends in a mill (alpha = 1, beta = 5, C = 10/9, l = 0.75, lam = 3, theta = 0.1,
D = 20, T = 100, seed 4); its states are turned into SI units with l_a = 0.5 m, c_a = 1,
tau = 0.5 s (``sweepengine.units.to_dimensional``) and written as

* ``mill_long.csv``: the documented long CSV, frames every 0.1 s with +-0.02 s jitter (irregular
  time stamps), z = 0.6 m plus a 1 cm hover wobble for real robots (3-D, near-constant height);
* ``mill_vicon.csv``: a Vicon Tracker export of the real robots (regular 10 Hz frames, mm, blank
  cells for lost frames) + ``mill_virtual.csv`` (the ground station's long CSV of virtual agents,
  without swarm/kind columns: the sidecar gives them);
* ``mill_bag/``: a ROS 2 bag (mcap, zstd chunks): ``/cfN/pose`` PoseStamped with per-message
  jittered header stamps for real robots, ``/tf`` TFMessage for the virtual agents;
* ``mill.toml`` / ``mill_vicon.toml`` / ``mill_bag.toml``: the sidecars;
* ``mill_expected.npz``: the engine's own feature record (times, features) to compare with;
* ``flock_long.csv`` + ``flock.toml`` + ``flock_expected.npz``: a second run (lam = 8, seed 7) that
  ends in a combined flock, as a 2-D long CSV in mm and ms without swarm/kind columns (the sidecar
  gives them), frames every 0.2 s.

Degradation of real robots only (virtual agents are exact): Gaussian noise of 1 mm per axis, 3 %
of samples lost at random, cf2 loses 0.4 s at t = 20 s (interpolated by the replay), cf3 loses 3 s
at t = 30 s (masked). Positions between the engine's save points come from cubic Hermite
interpolation of its saved (x, v) (error ~1e-6 model lengths). Run from the repository root:

    PYTHONPATH=. python tests/data/replay/make_fixtures.py
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from sweepengine.engine import simulate
from sweepengine.specs import CollisionBatch
from sweepengine.units import DimensionlessParameters, Scales, to_dimensional

HERE = Path(__file__).resolve().parent
N, LAM, SEED, THETA, D, T, DT, SAVE = 5, 3.0, 4, 0.1, 20.0, 100.0, 0.02, 0.2
MODEL = DimensionlessParameters(C=10 / 9, l=0.75, alpha=1.0, beta=5.0, lam=LAM, alpha_b=1.0, lam_b=LAM)
SCALES = Scales(length=0.5, time=0.5, energy=1.0)
NAMES = ["cf1", "cf2", "cf3", "cf4", "va5", "vb1", "vb2", "vb3", "vb4", "vb5"]
REAL = np.array([True] * 4 + [False] * 6)
SWARM = np.array([0] * 5 + [1] * 5)
HEIGHT, NOISE, FRAME = 0.6, 1e-3, 0.1  # m, m, s


FLOCK_LAM = 8.0  # the flock run's coupling (its sidecar declares the same)


def run_engine(lam: float = LAM, seed: int = SEED):
    batch = CollisionBatch(
        n_a=N, n_b=N, alpha_a=MODEL.alpha, alpha_b=MODEL.alpha_b, lam_a=lam, lam_b=lam, beta=MODEL.beta,
        C=MODEL.C, l=MODEL.l, theta=THETA, D=D, seed=seed, T=T, dt=DT, save_interval=SAVE,
        snapshot_systems=(0,),
    )  # fmt: skip
    return simulate(batch)


def hermite(times: np.ndarray, x: np.ndarray, v: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of states x, v [K, M, 2] saved at uniform times [K] to tq [Q]."""
    h = times[1] - times[0]
    i = np.clip(np.floor((tq - times[0]) / h).astype(int), 0, len(times) - 2)
    s = ((tq - times[i]) / h)[:, None, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * x[i] + h10 * h * v[i] + h01 * x[i + 1] + h11 * h * v[i + 1]


def lab_positions(result, t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """SI 3-D positions [Q, M, 3] at times t_s (s), real robots degraded."""
    x = hermite(result.snapshot_times, result.snapshot_x[0], result.snapshot_v[0], t_s / SCALES.time)
    xyz = np.concatenate([x * SCALES.length, np.full(x.shape[:2] + (1,), HEIGHT)], axis=-1)
    phase = rng.uniform(0, 2 * np.pi, size=len(NAMES))
    wobble = 0.01 * np.sin(2 * np.pi * t_s[:, None] / 7.0 + phase[None])
    xyz[..., 2] += np.where(REAL[None], wobble, 0.0)
    xyz += np.where(REAL[None, :, None], rng.normal(scale=NOISE, size=xyz.shape), 0.0)
    return xyz


def lost_mask(t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """[Q, M] True where a real robot's sample is lost (virtual agents never are)."""
    lost = (rng.random((len(t_s), len(NAMES))) < 0.03) & REAL[None]
    lost[(t_s >= 20.0) & (t_s < 20.4), NAMES.index("cf2")] = True
    lost[(t_s >= 30.0) & (t_s < 33.0), NAMES.index("cf3")] = True
    return lost


def fmt(value: float, real: bool) -> str:
    return f"{value:.4f}" if real else f"{value:.7f}"


def write_long_csv(
    path: Path, t_frames: np.ndarray, xyz: np.ndarray, lost: np.ndarray, agents, labels: bool = True
) -> None:
    """Long CSV; without ``labels`` the swarm and kind columns are left out (the sidecar has them)."""
    header = "time,agent,swarm,kind,x,y,z" if labels else "time,agent,x,y,z"
    lines = ["# replay fixture (tests/data/replay/make_fixtures.py): SI units, one row per agent and sample", header]
    for k, t in enumerate(t_frames):
        for m in agents:
            if lost[k, m] and NAMES[m] == "cf3" and 30.0 <= t < 33.0:
                continue  # a long outage: the logger wrote no rows at all
            label = f"{'AB'[SWARM[m]]},{'real' if REAL[m] else 'virtual'}," if labels else ""
            cells = ",," if lost[k, m] else ",".join(fmt(c, REAL[m]) for c in xyz[k, m])
            lines.append(f"{t:.4f},{NAMES[m]},{label}{cells}")
    path.write_text("\n".join(lines) + "\n")


def write_vicon_csv(path: Path, t_frames: np.ndarray, xyz: np.ndarray, lost: np.ndarray) -> None:
    real = [m for m in range(len(NAMES)) if REAL[m]]
    names = ",," + ",".join(f"Global Angle {NAMES[m]}:{NAMES[m]},,,,," for m in real)
    cols = "Frame,Sub Frame," + ",".join("RX,RY,RZ,TX,TY,TZ" for _ in real)
    units = ",," + ",".join("deg,deg,deg,mm,mm,mm" for _ in real)
    lines = ["Objects", f"{1 / FRAME:g}", names, cols, units]
    for k in range(len(t_frames)):
        cells = []
        for m in real:
            if lost[k, m]:
                cells += [""] * 6
            else:
                cells += ["0.00", "0.00", "0.00"] + [f"{1000 * c:.2f}" for c in xyz[k, m]]
        lines.append(f"{1000 + k},0," + ",".join(cells))
    path.write_text("\n".join(lines) + "\n")


def write_bag(path: Path, result, rng: np.random.Generator) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    Pose, PoseStamped = ts.types["geometry_msgs/msg/Pose"], ts.types["geometry_msgs/msg/PoseStamped"]
    Point, Quat = ts.types["geometry_msgs/msg/Point"], ts.types["geometry_msgs/msg/Quaternion"]
    Tf, Tfs, Vec = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Transform", "TransformStamped", "Vector3"))
    TFMessage = ts.types["tf2_msgs/msg/TFMessage"]
    epoch = 1_765_000_000.0

    def stamp(t):
        sec = int(np.floor(epoch + t))
        return Time(sec=sec, nanosec=int(round((epoch + t - sec) * 1e9)) % 1_000_000_000)

    if path.exists():
        shutil.rmtree(path)
    nominal = np.arange(0.0, T * SCALES.time + 1e-9, FRAME)
    messages = []  # (time s, topic, msgtype, message)
    for m in np.flatnonzero(REAL):
        t = np.clip(nominal + rng.uniform(-0.02, 0.02, size=nominal.size), 0.0, T * SCALES.time)
        t[0] = 0.0
        xyz = lab_positions(result, t, rng)[:, m]
        lost = lost_mask(t, rng)[:, m]
        for k in np.flatnonzero(~lost):
            q = Quat(x=0.0, y=0.0, z=0.0, w=1.0)
            pose = Pose(position=Point(x=xyz[k, 0], y=xyz[k, 1], z=xyz[k, 2]), orientation=q)
            msg = PoseStamped(header=Header(stamp=stamp(t[k]), frame_id="world"), pose=pose)
            messages.append((t[k], f"/{NAMES[m]}/pose", PoseStamped.__msgtype__, msg))
    xyz = lab_positions(result, nominal, rng)
    for k, t in enumerate(nominal):
        tfs = [
            Tfs(header=Header(stamp=stamp(t), frame_id="world"), child_frame_id=NAMES[m],
                transform=Tf(translation=Vec(x=xyz[k, m, 0], y=xyz[k, m, 1], z=xyz[k, m, 2]),
                             rotation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
            for m in np.flatnonzero(~REAL)
        ]  # fmt: skip
        messages.append((t, "/tf", TFMessage.__msgtype__, TFMessage(transforms=tfs)))
    messages.sort(key=lambda item: item[0])
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for t, topic, msgtype, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], int(round((epoch + t + 0.003) * 1e9)), ts.serialize_cdr(msg, msgtype))


SIDECAR = """# replay fixture sidecar (tests/data/replay/make_fixtures.py)
[log]
format = "{fmt}"
{extra}
[replay]
sample_interval = 0.1  # s: the loggers' nominal frame interval

[params]  # SI: l_a = 0.5 m, c_a = 1, tau = 1/alpha = 0.5 s
c_r = {p.c_r!r}
l_r = {p.l_r!r}
c_a = {p.c_a!r}
l_a = {p.l_a!r}
alpha = {p.alpha!r}
beta = {p.beta!r}
lam = {p.lam!r}

{agents}"""


def sidecar(fmt: str, extra: str = "", topics: bool = False, lam: float = LAM) -> str:
    p = to_dimensional(dataclasses.replace(MODEL, lam=lam, lam_b=lam), SCALES)
    agents = []
    for m, name in enumerate(NAMES):
        line = f'[agents.{name}]\nswarm = "{"AB"[SWARM[m]]}"\nreal = {"true" if REAL[m] else "false"}\n'
        if topics and REAL[m]:
            line += f'topic = "/{name}/pose"\n'
        agents.append(line)
    return SIDECAR.format(fmt=fmt, extra=extra, p=p, agents="\n".join(agents))


def write_flock(rng: np.random.Generator) -> None:
    """The flock run: 2-D long CSV in mm and ms, agents' swarm and kind only in the sidecar."""
    result = run_engine(lam=FLOCK_LAM, seed=7)
    np.savez_compressed(HERE / "flock_expected.npz", times=result.times, features=result.features[0])
    t = np.arange(0.0, T * SCALES.time + 1e-9, 0.2)
    xyz = lab_positions(result, t, rng)
    lost = lost_mask(t, rng)
    lines = ["# replay fixture (make_fixtures.py): mm and ms, 2-D, swarm and kind in flock.toml",
             "time,agent,x,y"]  # fmt: skip
    for k in range(len(t)):
        for m, name in enumerate(NAMES):
            cells = "," if lost[k, m] else f"{1000 * xyz[k, m, 0]:.1f},{1000 * xyz[k, m, 1]:.1f}"
            if not REAL[m] and not lost[k, m]:
                cells = f"{1000 * xyz[k, m, 0]:.4f},{1000 * xyz[k, m, 1]:.4f}"
            lines.append(f"{1000 * t[k]:.0f},{name},{cells}")
    (HERE / "flock_long.csv").write_text("\n".join(lines) + "\n")
    text = sidecar("long_csv", 'length_unit = "mm"\ntime_unit = "ms"\n', lam=FLOCK_LAM).replace(
        "sample_interval = 0.1  # s: the loggers' nominal frame interval",
        "sample_interval = 0.2  # s: 5 Hz frames\nsmoothing_window = 1.0  # s: 5 frames",
    )
    (HERE / "flock.toml").write_text(text)


def main() -> None:
    rng = np.random.default_rng(20261214)
    result = run_engine()
    np.savez_compressed(HERE / "mill_expected.npz", times=result.times, features=result.features[0])
    duration = T * SCALES.time
    nominal = np.arange(0.0, duration + 1e-9, FRAME)
    jittered = np.clip(nominal + rng.uniform(-0.02, 0.02, size=nominal.size), 0.0, duration)
    jittered[0] = 0.0
    xyz = lab_positions(result, jittered, rng)
    write_long_csv(HERE / "mill_long.csv", jittered, xyz, lost_mask(jittered, rng), range(len(NAMES)))
    (HERE / "mill.toml").write_text(sidecar("long_csv"))
    xyz = lab_positions(result, nominal, rng)
    lost = lost_mask(nominal, rng)
    write_vicon_csv(HERE / "mill_vicon.csv", nominal, xyz, lost)
    write_long_csv(HERE / "mill_virtual.csv", nominal, xyz, lost, np.flatnonzero(~REAL), labels=False)
    (HERE / "mill_vicon.toml").write_text(sidecar("vicon_csv", 'virtual_log = "mill_virtual.csv"\n'))
    write_bag(HERE / "mill_bag", result, rng)
    (HERE / "mill_bag.toml").write_text(sidecar("ros2_bag", 'time_source = "header"\n', topics=True))
    write_flock(rng)


if __name__ == "__main__":
    main()
