"""The smaller points of issue 14: gamma(r) only where defined (item 4), the initial separation from a
full frame, a gap of exactly max_gap, an unbiased default sample interval, figure limits that follow
the experiment (item 6), and a missing rosbags package (item 7).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from sweepengine.analysis.replay import replay
from sweepengine.analysis.replay.command import text_report
from sweepengine.analysis.replay.kinematics import build_trajectory
from sweepengine.analysis.replay.tracks import AgentTrack, RawLog
from sweepengine.cli import main
from sweepengine.features import INDEX
from sweepengine.units import Scales

DATA = Path(__file__).parent / "data" / "replay"
NAMES = ["cf1", "cf2", "cf3", "cf4", "va5", "vb1", "vb2", "vb3", "vb4", "vb5"]


# --- item 4: gamma(r) only for bound outcomes ---------------------------------------------------


def _scatter_log(tmp: Path) -> tuple[Path, Path]:
    """Two 5-agent flocks (the model's relaxed spacing) flying past each other at sqrt(alpha/beta): a scatter."""
    v = np.sqrt(1 / 5)
    shape = np.array([[0, 0], [0.9, 0], [-0.9, 0], [0.45, 0.78], [-0.45, -0.78]])
    lines = ["time,agent,swarm,kind,x,y,z"]
    for t in np.arange(0.0, 100.0, 0.2):  # model units; l_a = 0.5 m, tau = 0.5 s
        for m, name in enumerate(NAMES):
            a = m < 5
            c = np.array([-12 + v * t, -3.0]) if a else np.array([12 - v * t, 3.0])
            p = (c + shape[m % 5]) * 0.5
            kind = "real" if name.startswith("cf") else "virtual"
            lines.append(f"{t * 0.5:.4f},{name},{'AB'[m // 5]},{kind},{p[0]:.6f},{p[1]:.6f},0.6")
    (tmp / "scatter.csv").write_text("\n".join(lines) + "\n")
    shutil.copy(DATA / "mill.toml", tmp / "scatter.toml")
    return tmp / "scatter.csv", tmp / "scatter.toml"


def test_gamma_slope_not_defined_for_scatter(tmp_path):
    r = replay(*_scatter_log(tmp_path))
    assert r.report["outcome"] == "scatter"
    g = r.report["gamma"]
    assert not g["defined"] and g["slope"] is None and g["gamma"] == []
    assert g["reason"].startswith("not defined for scatter")
    assert "gamma(r) log-log slope: not defined for scatter" in text_report(r.report)


def test_gamma_slope_of_a_mill_states_its_window():
    r = replay(DATA / "mill_long.csv", DATA / "mill.toml")
    g = r.report["gamma"]
    assert g["defined"] and np.isfinite(g["slope"])
    t = r.trajectory.times
    assert g["window"]["t_end"] == pytest.approx(t[-1])
    assert g["window"]["t_start"] == pytest.approx(t[int(0.75 * len(t))])
    assert f"over t = {g['window']['t_start']:.4g} to" in text_report(r.report)


# --- item 6: smaller points ----------------------------------------------------------------------


def test_initial_separation_from_a_frame_holding_every_agent(tmp_path):
    """Four agents join 3 s late: the initial separation comes from the first frame with all ten."""
    lines = (DATA / "mill_long.csv").read_text().splitlines()
    late = ("cf1", "cf2", "vb1", "vb2")
    kept = [s for s in lines if not (s[:1].isdigit() and s.split(",")[1] in late and float(s.split(",")[0]) < 3.0)]
    (tmp_path / "log.csv").write_text("\n".join(kept) + "\n")
    r = replay(tmp_path / "log.csv", DATA / "mill.toml")
    f = r.report["initial_frame"]
    assert f["agents_present"] == f["agents"] == 10 and f["time"] >= 3.0 / 0.5
    assert np.sum(r.trajectory.swarm[0] >= 0) == 6  # the first frame holds only six of them
    e = np.load(DATA / "mill_expected.npz")
    want = np.interp(f["time"], e["times"], e["features"][:, INDEX["separation"]])
    assert r.report["initial_separation"] == pytest.approx(want, abs=0.01)
    assert abs(r.series[0, INDEX["separation"]] - np.interp(r.trajectory.times[0], e["times"],
               e["features"][:, INDEX["separation"]])) > 0.05  # fmt: skip  # the partial frame is off


def _regular_log(times: list[np.ndarray]) -> RawLog:
    tracks = {}
    for m, t in enumerate(times):
        xyz = np.stack([np.cos(0.3 * t + m), np.sin(0.3 * t + m), np.full_like(t, 1.0)], axis=-1) * (1 + m)
        tracks[f"r{m}"] = AgentTrack(f"r{m}", m % 2, True, t, xyz)
    return RawLog("synthetic", "long_csv", tracks)


@pytest.mark.parametrize("lost, masked", [(4, False), (5, True)])
def test_gap_of_exactly_max_gap_is_not_masked(lost, masked):
    """Samples every 0.2 s written to 4 decimals; a gap of exactly 5 steps (the default max_gap) is kept."""
    t = np.round(np.arange(300) * 0.2, 4)  # as parsed from a CSV: the median step is 0.19999999999999973
    assert np.median(np.diff(t)) < 0.2 and t[104] - t[99] > 5 * np.median(np.diff(t))
    cut = np.delete(t, np.arange(100, 100 + lost))
    traj = build_trajectory(_regular_log([t, cut, t, t]), Scales(1.0, 1.0))
    gaps = traj.report["agents"]["r1"]
    assert gaps["longest_gap_s"] == pytest.approx(0.2 * (lost + 1))
    assert traj.report["max_gap_s"] == pytest.approx(1.0)
    assert (gaps["masked_points"] > 0) == masked
    assert gaps["interpolated_points"] == (0 if masked else lost)


def test_dropouts_do_not_bias_the_default_sample_interval():
    """Jittered 0.2 s stamps with 15 % of rows dropped: the default step stays 0.2."""
    rng = np.random.default_rng(3)
    times = []
    for _ in range(6):
        t = np.arange(0.0, 120.0, 0.2) + rng.uniform(-0.03, 0.03, 600)
        times.append(np.sort(t[rng.random(600) > 0.15]))
    naive = np.median([np.median(np.diff(t)) for t in times])
    assert naive > 0.201  # the median spacing is pulled up by the dropouts
    traj = build_trajectory(_regular_log(times), Scales(1.0, 1.0))
    assert traj.report["sample_interval_s"] == pytest.approx(0.2, abs=5e-4)


def test_replay_figure_limits_follow_the_experiment(monkeypatch, tmp_path):
    from sweepengine.analysis import plots

    r = replay(DATA / "mill_long.csv", DATA / "mill.toml")
    ia, ib = [INDEX["com_a_x"], INDEX["com_a_y"]], [INDEX["com_b_x"], INDEX["com_b_y"]]
    com_a, com_b = r.series[:, ia], r.series[:, ib]
    runaway = np.linspace([0.0, 0.0], [60.0, -47.0], len(com_a))
    aligned = {"times": r.trajectory.times, "com_a": com_a, "com_b": com_b, "sim_times": r.trajectory.times,
               "sim_com_a": np.stack([com_a, runaway]), "sim_com_b": np.stack([com_b, -runaway])}  # fmt: skip
    seen = {}
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, d, n: seen.setdefault("axes", fig.axes) and save(fig, d, n))
    paths = plots.replay_com_figure(r.trajectory.times, r.series, tmp_path, aligned=aligned)
    assert all(p.exists() for p in paths)
    ax = seen["axes"][0]
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    pts = np.concatenate([com_a, com_b])
    assert x0 <= pts[:, 0].min() and x1 >= pts[:, 0].max() and y0 <= pts[:, 1].min() and y1 >= pts[:, 1].max()
    assert x1 < 30 and y0 > -30  # the seed that ran off to (60, -47) does not set the limits


# --- item 7: rosbags missing ---------------------------------------------------------------------


def test_bag_without_rosbags_is_one_line(monkeypatch, capsys):
    for name in [m for m in sys.modules if m == "rosbags" or m.startswith("rosbags.")] + ["rosbags"]:
        monkeypatch.setitem(sys.modules, name, None)
    assert main(["replay", str(DATA / "mill_bag"), "--meta", str(DATA / "mill_bag.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("sweepengine: error: mill_bag: ")
    assert "pip install rosbags" in err
