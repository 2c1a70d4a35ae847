"""The NumPy feature record on states whose observables are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

import sweepengine.kernels.collide
from sweepengine.features import FEATURE_NAMES, INDEX, feature, feature_record, swarm_labels


def test_kernel_mirrors_the_feature_names():
    assert sweepengine.kernels.collide.FEATURE_NAMES == FEATURE_NAMES
    assert sweepengine.kernels.collide.N_FEATURES == len(FEATURE_NAMES)


def test_translating_flock():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 2))
    v = np.tile([0.3, -0.4], (30, 1))
    f = feature_record(x, v, swarm_labels(18, 12))
    assert f[INDEX["polarization"]] == pytest.approx(1.0)
    assert f[INDEX["polarization_a"]] == pytest.approx(1.0)
    assert f[INDEX["com_speed"]] == pytest.approx(0.5)
    assert f[INDEX["mean_speed"]] == pytest.approx(0.5)
    assert f[INDEX["angular_momentum"]] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(f[[INDEX["com_a_x"], INDEX["com_a_y"]]], x[:18].mean(0))
    assert f[INDEX["finite"]] == 1.0


def test_rigid_mill_has_unit_angular_momentum_and_no_polarization():
    phi = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    x = np.stack([np.cos(phi), np.sin(phi)], -1) * 2.0 + [5.0, -1.0]
    v = np.stack([-np.sin(phi), np.cos(phi)], -1) * 0.45  # counter-clockwise
    labels = np.where(np.arange(40) % 2 == 0, 0, 1)  # the two swarms interleaved
    f = feature_record(x, v, labels)
    assert f[INDEX["angular_momentum"]] == pytest.approx(1.0)
    assert f[INDEX["polarization"]] == pytest.approx(0.0, abs=1e-12)
    assert f[INDEX["separation"]] == pytest.approx(0.0, abs=1e-12)
    assert f[INDEX["com_speed"]] == pytest.approx(0.0, abs=1e-12)
    assert feature_record(x, -v, labels)[INDEX["angular_momentum"]] == pytest.approx(-1.0)


def test_scattering_flocks_and_absent_agents():
    x = np.array([[-5.0, 0.0], [-5.0, 1.0], [5.0, 0.0], [5.0, 1.0], [99.0, 99.0]])
    v = np.array([[-0.4, 0.0], [-0.4, 0.0], [0.4, 0.0], [0.4, 0.0], [np.nan, np.nan]])
    f = feature_record(x, v, np.array([0, 0, 1, 1, -1]))  # the last agent was lost this frame
    assert f[INDEX["separation"]] == pytest.approx(10.0)
    assert f[INDEX["polarization"]] == pytest.approx(0.0)
    assert f[INDEX["polarization_a"]] == pytest.approx(1.0)
    assert f[INDEX["finite"]] == 1.0
    assert f[INDEX["vel_b_x"]] == pytest.approx(0.4)


def test_batched_shapes_and_non_finite_flag():
    x = np.zeros((3, 4, 6, 2))
    v = np.ones((3, 4, 6, 2))
    v[1, 2, 3, 0] = np.inf
    f = feature_record(x, v, swarm_labels(3, 3))
    assert f.shape == (3, 4, len(FEATURE_NAMES))
    assert feature(f, "finite")[1, 2] == 0.0
    assert feature(f, "finite").sum() == 11
    assert feature_record(x, v * 20, swarm_labels(3, 3), speed_limit=10.0)[..., INDEX["finite"]].max() == 0.0
    with pytest.raises(KeyError, match="known"):
        feature(f, "P")
