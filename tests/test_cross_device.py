"""CPU and CUDA give the same trajectories over a short horizon (via the committed CPU run)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params
from cross_device_case import FIXTURE, cross_device_batch

from sweepengine.engine import simulate
from sweepengine.features import INDEX


@pytest.mark.parametrize("device", device_params())
def test_trajectory_matches_committed_cpu_run(device):
    ref = np.load(FIXTURE)
    r = simulate(cross_device_batch(device))
    # FIRE relaxation (to max|F| < 1e-4) and 200 RK4 steps in float32: agreement to ~1e-4 in position
    np.testing.assert_allclose(r.snapshot_x, ref["snapshot_x"], atol=2e-4, rtol=0)
    np.testing.assert_allclose(r.snapshot_v, ref["snapshot_v"], atol=2e-4, rtol=0)
    np.testing.assert_allclose(r.features, ref["features"], atol=2e-4, rtol=1e-4)
    # the case is a real collision: the swarms interpenetrate within the horizon
    assert ref["features"][:, :, INDEX["separation"]].min() < 2.0
