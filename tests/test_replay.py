"""Replaying an engine run recorded in every log format gives the engine's features and outcome.

The fixtures (tests/data/replay, made by make_fixtures.py from one engine run that ends in a mill)
are degraded like real logs: 1 mm noise, lost samples, a 0.4 s and a 3 s outage, mm units (Vicon),
3-D with a hover wobble, irregular time stamps (long CSV, bag), six virtual agents exact.

Stated tolerances (model units: lengths in l_a, velocities in l_a/tau), on every frame where all
agents are present: centres of mass and separation 0.01; mean velocities 0.03 (the flock speed is
0.447); polarizations and angular momentum 0.05; mean/max/com speed 0.05. Over the classifier's late
window (all frames): its statistics within 0.03, and the same outcome. The 5 Hz flock log (2-D, mm
and ms, swarm/kind only in the sidecar) gets twice these tolerances.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from sweepengine.analysis.classify import Outcome, classify, window_statistics
from sweepengine.analysis.replay import replay
from sweepengine.features import FEATURE_NAMES, INDEX

DATA = Path(__file__).parent / "data" / "replay"
TOLERANCE = {name: 0.01 for name in ("com_a_x", "com_a_y", "com_b_x", "com_b_y", "separation")}
TOLERANCE |= {name: 0.03 for name in ("vel_a_x", "vel_a_y", "vel_b_x", "vel_b_y")}
TOLERANCE |= {n: 0.05 for n in ("polarization", "polarization_a", "polarization_b", "angular_momentum")}
TOLERANCE |= {n: 0.05 for n in ("com_speed", "mean_speed", "max_speed")}
TOLERANCE["finite"] = 0.0


def sqlite3_copy(tmp_path: Path) -> Path:
    """The mcap fixture bag rewritten with rosbags into sqlite3 storage (same messages, same stamps)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    out = tmp_path / "mill_sqlite"
    with Reader(DATA / "mill_bag") as reader, Writer(out, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {}
        for conn in reader.connections:
            conns[conn.id] = w.add_connection(conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=conn.digest)
        for conn, stamp, raw in reader.messages():
            w.write(conns[conn.id], stamp, raw)
    shutil.copy(DATA / "mill_bag.toml", tmp_path / "mill_sqlite.toml")
    return out


CASES = {
    "long_csv": ("mill_long.csv", "mill.toml"),
    "vicon_csv": ("mill_vicon.csv", "mill_vicon.toml"),
    "ros2_mcap": ("mill_bag", "mill_bag.toml"),
    "ros2_sqlite3": (None, None),
    "long_csv_mm_ms_2d": ("flock_long.csv", "flock.toml"),
}
EXPECTED = {"long_csv_mm_ms_2d": ("flock_expected.npz", Outcome.FLOCK)}
#: the flock log has 5 Hz frames (the others 10 Hz): its features get twice the tolerance
LOW_RATE = {"long_csv_mm_ms_2d"}


def load_expected(name: str = "mill_expected.npz") -> tuple[np.ndarray, np.ndarray]:
    e = np.load(DATA / name)
    return e["times"], e["features"].astype(np.float64)


@pytest.fixture(scope="module")
def expected():
    return load_expected()


@pytest.mark.parametrize("case", list(CASES))
def test_replay_matches_simulation(case, tmp_path):
    npz, outcome = EXPECTED.get(case, ("mill_expected.npz", Outcome.MILL))
    times, features = load_expected(npz)
    log, meta = CASES[case]
    if log is None:
        log_path = sqlite3_copy(tmp_path)
        meta_path = tmp_path / "mill_sqlite.toml"
        assert (log_path / "mill_sqlite.db3").exists()
    else:
        log_path, meta_path = DATA / log, DATA / meta
    r = replay(log_path, meta_path)
    assert r.report["format"] == {"ros2": "ros2_bag", "long": "long_csv", "vico": "vicon_csv"}[case[:4]]
    # same outcome as the simulation, and it is the outcome the fixture was made from
    assert int(classify(features, times)) == outcome
    assert r.outcome == outcome
    # features on every fully present frame, at the simulation's save times
    full = np.all(r.trajectory.swarm >= 0, axis=1)
    t_rep = np.round(r.trajectory.times[full], 6)
    common, i_rep, i_sim = np.intersect1d(t_rep, np.round(times, 6), return_indices=True)
    frame_ratio = round((r.trajectory.times[1] - r.trajectory.times[0]) / (times[1] - times[0]))
    assert len(common) > 0.8 * len(times) / frame_ratio  # most frames compared (outages and lost samples aside)
    got, want = r.series[full][i_rep], features[i_sim]
    for name in FEATURE_NAMES:
        err = np.abs(got[:, INDEX[name]] - want[:, INDEX[name]]).max()
        tol = TOLERANCE[name] * (2 if case in LOW_RATE else 1)
        assert err <= tol, f"{case}: {name} off by {err:.4g} > {tol}"
    # late-window statistics over all frames (absent agents masked)
    ws_rep, ws_sim = window_statistics(r.series, r.trajectory.times), window_statistics(features, times)
    for key in ("polarization", "angular_momentum", "separation", "speed", "separation_trend"):
        assert abs(float(ws_rep[key]) - float(ws_sim[key])) < 0.03, key
    # geometry, units and gap bookkeeping
    assert r.report["theta"] == pytest.approx(0.1, abs=0.01)
    assert r.report["dimensionless"]["lam"] == pytest.approx(8.0 if npz == "flock_expected.npz" else 3.0)
    assert r.report["kinematics"]["out_of_plane_rms_m"] < 0.02
    gaps = r.report["kinematics"]["agents"]
    step = r.report["kinematics"]["sample_interval_s"]
    assert gaps["cf3"]["masked_points"] >= 2.5 / step  # the 3 s outage is masked
    assert gaps["cf2"]["interpolated_points"] > 0
    assert all(gaps[a]["lost_samples"] == 0 and gaps[a]["masked_points"] == 0 for a in ("va5", "vb1", "vb5"))
    assert r.report["agents"] == {"A": 5, "B": 5, "real": 4, "virtual": 6}


def test_noise_free_velocity_estimate_is_accurate(expected):
    """Savitzky-Golay velocities of the exact virtual swarm B match the engine's mean velocity closely."""
    times, features = expected
    r = replay(DATA / "mill_vicon.csv", DATA / "mill_vicon.toml")
    k = np.searchsorted(np.round(times, 6), np.round(r.trajectory.times, 6))
    for name in ("vel_b_x", "vel_b_y", "com_b_x", "com_b_y"):
        err = np.abs(r.series[:, INDEX[name]] - features[k, INDEX[name]]).max()
        assert err < (0.01 if name.startswith("vel") else 1e-3), name


def test_gamma_slope_is_reported():
    r = replay(DATA / "mill_long.csv", DATA / "mill.toml")
    g = r.report["gamma"]
    assert g["slope"] is not None and 0.5 < g["slope"] < 4.0
    gamma = np.asarray(g["gamma"])
    assert np.all(np.diff(gamma) >= 0) and 24.5 < gamma[-1] <= 25.0  # saturates at n_A n_B (less when masked)


def test_documented_sidecar_example_is_valid(tmp_path):
    """The sidecar example in docs/replay.md parses (the docs stay true to the reader)."""
    from sweepengine.analysis.replay import load_sidecar

    text = (Path(__file__).parents[1] / "docs" / "replay.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "meta.toml").write_text(block)
    sc = load_sidecar(tmp_path / "meta.toml")
    assert sc.format == "vicon_csv" and sc.agents["cf1"].real and sc.agents["cf1"].topic == "/cf1/pose"
    assert sc.params.l_a == 0.5 and sc.tau == 0.5 and sc.ignore == ("Wand",)
