"""CPU and CUDA agree, held to the committed CPU run (tests/cross_device_case.py).

Two comparisons, each well conditioned:

- the integrator: from the committed run's own t = 0 state (the relaxed, placed flocks), every
  device's trajectory and feature records over 200 RK4 steps equal the CPU run's to float32
  round-off;
- the relaxation: every device's FIRE flocks converge (max|F| below the tolerance, in float64) to
  the same flock sizes and placements as the CPU run's. Their agent positions are not compared:
  FIRE stops anywhere inside the tolerance, and the soft (near-rotational) modes of a flock let two
  devices' round-off take it to equally converged configurations that differ by more than 1e-4.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params
from cross_device_case import FIXTURE, cross_device_batch

from sweepengine.engine import RELAX_TOLERANCE, integrate, per_agent, prepare_initial_state
from sweepengine.features import INDEX, flock_radius
from sweepengine.kernels.reference import interaction_forces


@pytest.mark.parametrize("device", device_params())
def test_integrator_matches_committed_cpu_run(device):
    ref = np.load(FIXTURE)
    b = cross_device_batch(device)
    x0, v0 = ref["snapshot_x"][:, 0], ref["snapshot_v"][:, 0]  # the CPU run's initial state [S, M, 2]
    M = x0.shape[1]
    r = integrate(
        x0, v0, per_agent(b.alpha_a, b.alpha_b, b.n_a, M), per_agent(b.lam_a, b.lam_b, b.n_a, M),
        b.n_a, b.n_b, b.beta, b.C, b.l, dt=b.dt, n_steps=b.n_steps, save_every=b.save_every,
        speed_limit=b.speed_limit_factor * np.maximum(np.maximum(b.flock_speed_a, b.flock_speed_b), 1.0),
        snapshot_systems=b.snapshot_systems, snapshot_stride=b.snapshot_stride, device=device,
    )  # fmt: skip
    np.testing.assert_allclose(r.snapshot_x, ref["snapshot_x"], atol=2e-4, rtol=0)
    np.testing.assert_allclose(r.snapshot_v, ref["snapshot_v"], atol=2e-4, rtol=0)
    np.testing.assert_allclose(r.features, ref["features"], atol=2e-4, rtol=1e-4)
    # the case is a real collision: the swarms interpenetrate within the horizon
    assert ref["features"][:, :, INDEX["separation"]].min() < 2.0


@pytest.mark.parametrize("device", device_params())
def test_relaxed_flocks_match_committed_cpu_run(device):
    ref = np.load(FIXTURE)
    b = cross_device_batch(device)
    x0, v0, residual, radius = prepare_initial_state(b)
    assert np.all(residual < RELAX_TOLERANCE)
    na = int(b.n_a[0])
    x_ref = ref["snapshot_x"][:, 0].astype(np.float64)
    for sl, n in ((slice(0, na), na), (slice(na, na + int(b.n_b[0])), int(b.n_b[0]))):
        # converged in float64, where the kernel says it is (unit coupling, no self-propulsion)
        mask = np.ones((x0.shape[0], n), bool)
        f = interaction_forces(x0[:, sl].astype(np.float64), mask, b.C, b.l, 1.0, 1.0)
        assert np.sqrt((f * f).sum(-1)).max() < 1.1 * RELAX_TOLERANCE
        # the same flocks: size, placement and velocity as the CPU run's
        np.testing.assert_allclose(flock_radius(x0[:, sl]), flock_radius(x_ref[:, sl]), rtol=1e-3)
        np.testing.assert_allclose(x0[:, sl].mean(1), x_ref[:, sl].mean(1), atol=1e-4)
        np.testing.assert_allclose(v0[:, sl], ref["snapshot_v"][:, 0, sl], atol=1e-5)
