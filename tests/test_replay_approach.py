"""theta and the approach come from the approach phase, whatever the recording's length (issue 14, item 1).

One engine run (N = 5 + 5, theta = 0.05, lam = 3, T = 400 model units) is written as a long CSV
in SI units (l_a = 0.5 m, tau = 0.5 s, 1 mm noise) and replayed whole and truncated at 100 and
200 model units: the estimated theta must not move. The same log with its first 12 units cut
starts when the swarms are already within interaction range: the report must say so.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import warp_devices

from sweepengine.analysis.replay import replay
from sweepengine.analysis.replay.approach import approach_window
from sweepengine.analysis.replay.command import text_report
from sweepengine.analysis.replay.compare import align_tracks
from sweepengine.features import INDEX

DATA = Path(__file__).parent / "data" / "replay"
THETA, L_A, TAU = 0.05, 0.5, 0.5
NAMES = ["cf1", "cf2", "cf3", "cf4", "va5", "vb1", "vb2", "vb3", "vb4", "vb5"]


def engine_run(theta: float = THETA, T: float = 400.0, lam: float = 3.0, seed: int = 4):
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    batch = CollisionBatch(
        n_a=5, n_b=5, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75,
        theta=theta, D=20.0, seed=seed, T=T, dt=0.02, save_interval=0.2, snapshot_systems=(0,),
        device=warp_devices()[0],
    )  # fmt: skip
    return simulate(batch)


def write_log(path: Path, times: np.ndarray, x: np.ndarray, t_min: float = 0.0, t_max: float = np.inf) -> Path:
    """Long CSV (SI) of model-unit positions x [K, 10, 2] at model times [K], t_min <= t <= t_max."""
    rng = np.random.default_rng(5)
    lines = ["time,agent,swarm,kind,x,y,z"]
    for k, t in enumerate(times):
        if not (t_min - 1e-9 <= t <= t_max + 1e-9):
            continue
        for m, name in enumerate(NAMES):
            real = name.startswith("cf")
            p = x[k, m] * L_A + (rng.normal(scale=1e-3, size=2) if real else 0.0)
            kind = "real" if real else "virtual"
            lines.append(f"{t * TAU:.4f},{name},{'AB'[m // 5]},{kind},{p[0]:.5f},{p[1]:.5f},0.6")
    path.write_text("\n".join(lines) + "\n")
    shutil.copy(DATA / "mill.toml", path.with_suffix(".toml"))
    return path


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    r = engine_run()
    return tmp_path_factory.mktemp("approach"), r.snapshot_times, r.snapshot_x[0]


def test_theta_does_not_depend_on_the_recording_length(long_run):
    tmp, times, x = long_run
    reports = {}
    for T in (100.0, 200.0, 400.0):
        log = write_log(tmp / f"run_{int(T)}.csv", times, x, t_max=T)
        reports[T] = replay(log, log.with_suffix(".toml"))
    thetas = [reports[T].report["theta"] for T in reports]
    assert thetas == pytest.approx([thetas[0]] * 3, abs=1e-6)
    assert thetas[0] == pytest.approx(THETA, abs=0.01)
    # the window is stated and ends before the swarms interact (the same in every length)
    windows = [reports[T].report["approach"] for T in reports]
    assert all(w["ended_by"] in ("interaction range", "deflection") and not w["mid_collision"] for w in windows)
    assert len({(w["t_start"], w["t_end"], w["frames"]) for w in windows}) == 1
    assert 5 < windows[0]["t_end"] < 20  # D = 20 at a closing speed of 0.89
    assert "approach window: t = " in text_report(reports[400.0].report)
    # the old estimator (mean headings over the first 10 % of the record) drifts with the length
    r = reports[400.0]
    k = int(0.1 * len(r.trajectory.times))
    va = r.series[:k, [INDEX["vel_a_x"], INDEX["vel_a_y"]]].mean(0)
    vb = r.series[:k, [INDEX["vel_b_x"], INDEX["vel_b_y"]]].mean(0)
    old = abs(np.angle(np.exp(1j * (np.arctan2(vb[1], vb[0]) - np.arctan2(va[1], va[0]) - np.pi))))
    assert abs(old - THETA) > 0.02


def test_log_starting_mid_collision_says_so(long_run):
    tmp, times, x = long_run
    log = write_log(tmp / "whole.csv", times, x, t_max=100.0)
    whole = replay(log, log.with_suffix(".toml"))
    assert not any("mid-collision" in w for w in whole.report["warnings"])
    cut = write_log(tmp / "late.csv", times, x, t_min=whole.report["approach"]["t_end"] + 4.0, t_max=100.0)
    r = replay(cut, cut.with_suffix(".toml"))
    assert r.report["approach"]["mid_collision"]
    assert r.report["approach"]["distance_at_start"] < r.report["approach"]["interaction_range"]
    assert any("starts mid-collision" in w for w in r.report["warnings"])


def test_alignment_uses_the_approach_window(long_run):
    """align_tracks rotates by A's heading over the approach window: A then heads along +x there."""
    tmp, times, x = long_run
    log = write_log(tmp / "align.csv", times, x, t_max=400.0)
    r = replay(log, log.with_suffix(".toml"))
    out = align_tracks(r.trajectory.times, r.series, times, np.zeros((1, len(times), r.series.shape[1])), r.approach)
    w = r.approach
    step = out["com_a"][w.stop - 1] - out["com_a"][w.start]
    assert abs(np.arctan2(step[1], step[0])) < 0.01
    # the default window (no distances) also stops before the late record
    assert approach_window(r.trajectory.times, r.series).stop < len(r.trajectory.times) // 4


def test_hover_before_the_approach_is_skipped(long_run):
    """Drones hovering for 8 time units before they fly: the window starts when both swarms fly."""
    tmp, times, x = long_run
    hover = np.arange(0.0, 8.0, 0.2)
    t2 = np.concatenate([hover, times + 8.0])
    x2 = np.concatenate([np.repeat(x[:1], len(hover), axis=0), x])
    log = write_log(tmp / "hover.csv", t2, x2, t_max=200.0)
    r = replay(log, log.with_suffix(".toml"))
    ref = write_log(tmp / "nohover.csv", times, x, t_max=192.0)
    want = replay(ref, ref.with_suffix(".toml")).report["theta"]
    ap = r.report["approach"]
    assert ap["t_start"] >= 8.0 - 0.6 and not ap["mid_collision"] and ap["ended_by"] == "interaction range"
    assert r.report["theta"] == pytest.approx(want, abs=0.003)
    assert r.report["unit_check"]["ok"]  # the speed is measured in flight, not in the hover
