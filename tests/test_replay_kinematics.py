"""Kinematics of replay against analytic motion: a rigid mill in a tilted plane, sampled irregularly.

Agents on circles about a common centre with angular velocity omega (a perfect mill: |v| = omega r,
normalised angular momentum +-1, polarization 0 for a symmetric ring), recorded in 3-D in a plane
tilted by 8 degrees, with 1 mm noise, jittered time stamps and two outages of known length.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_coeffs

from sweepengine.analysis.replay.kinematics import build_trajectory, flight_plane
from sweepengine.analysis.replay.tracks import AgentTrack, RawLog
from sweepengine.features import INDEX, feature_record
from sweepengine.units import Scales

OMEGA, RADIUS, H = 0.8, 1.5, 0.05  # rad/s, m, s


def _tilt(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])


def _ring_log(noise: float, rng: np.random.Generator, outages=()) -> RawLog:
    tracks = {}
    for m in range(8):
        t = np.arange(0.0, 20.0, H) + rng.uniform(-0.2 * H, 0.2 * H, size=400)
        t[0], t[-1] = 0.0, 399 * H  # all agents span the same interval
        phase = 2 * np.pi * m / 8
        p = np.stack([RADIUS * np.cos(OMEGA * t + phase), RADIUS * np.sin(OMEGA * t + phase), np.full_like(t, 1.0)], -1)
        xyz = p @ _tilt(8.0).T + rng.normal(scale=noise, size=p.shape)
        keep = np.ones(t.size, bool)
        for agent, t0, t1 in outages:
            if agent == m:
                keep &= ~((t >= t0) & (t < t1))
        tracks[f"r{m}"] = AgentTrack(f"r{m}", m % 2, True, t[keep], xyz[keep])
    return RawLog("ring", "long_csv", tracks)


def test_flight_plane_recovers_tilt():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, size=(500, 3)) * [1, 1, 0] + [0, 0, 1.0]
    pts = pts @ _tilt(8.0).T + rng.normal(scale=1e-3, size=pts.shape)
    basis, normal, rms = flight_plane(pts)
    assert np.degrees(np.arccos(normal[2])) == pytest.approx(8.0, abs=0.05)
    assert rms == pytest.approx(1e-3, rel=0.2)
    np.testing.assert_allclose(basis @ normal, 0.0, atol=1e-12)
    np.testing.assert_allclose(basis @ basis.T, np.eye(2), atol=1e-12)


@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_rigid_mill_velocities_and_features(noise):
    rng = np.random.default_rng(1)
    traj = build_trajectory(_ring_log(noise, rng), Scales(length=1.0, time=1.0), sample_interval=H)
    speed_err = np.linalg.norm(traj.v, axis=-1) - OMEGA * RADIUS
    speed_err = speed_err[np.isfinite(speed_err)]
    if noise == 0:
        assert np.abs(speed_err).max() < 2e-3  # bias of the cubic spline + Savitzky-Golay estimate
    else:
        # white noise sigma through the 7-point cubic derivative filter: sigma * |c| / h per axis
        predicted = noise * np.linalg.norm(savgol_coeffs(7, 3, deriv=1, delta=H))
        assert np.sqrt(np.mean(speed_err**2)) < 1.5 * predicted
        assert np.sqrt(np.mean(speed_err**2)) > 0.5 * predicted  # the noise is really there
    radial = np.einsum("kmi,kmi->km", traj.v, traj.x - np.nanmean(traj.x, axis=1, keepdims=True))
    assert np.nanmax(np.abs(radial)) / (OMEGA * RADIUS**2) < 0.05  # velocities are tangential
    f = feature_record(traj.x, traj.v, traj.swarm)
    assert np.all(np.abs(f[:, INDEX["angular_momentum"]] - 1.0) < 0.01)  # counter-clockwise rigid mill
    assert np.all(f[:, INDEX["polarization"]] < 0.03)
    assert traj.report["out_of_plane_rms_m"] < 2e-3


def test_gap_bookkeeping():
    rng = np.random.default_rng(2)
    log = _ring_log(0.0, rng, outages=[(2, 5.0, 5.2), (5, 10.0, 12.0)])
    traj = build_trajectory(log, Scales(length=1.0, time=1.0), sample_interval=H, max_gap=0.4)
    gaps = traj.report["agents"]
    assert gaps["r2"]["masked_points"] == 0 and 3 <= gaps["r2"]["interpolated_points"] <= 5  # 0.2 s filled
    assert 39 <= gaps["r5"]["masked_points"] <= 42  # 2 s masked (40 grid points, +- jitter)
    assert gaps["r0"]["masked_points"] == 0 and gaps["r0"]["interpolated_points"] == 0
    # the masked agent is absent there (and its velocity window around it); everyone else present
    k = np.searchsorted(traj.times, 11.0)
    assert traj.swarm[k, traj.names.index("r5")] == -1
    assert np.all(np.delete(traj.swarm[k], traj.names.index("r5")) >= 0)
    # the interpolated stretch is still close to the circle (cubic spline across 0.2 s)
    k = np.searchsorted(traj.times, 5.1)
    r2 = traj.x[k, traj.names.index("r2")]
    assert abs(np.linalg.norm(r2 - np.nanmean(traj.x[k], axis=0)) - RADIUS) < 5e-3
