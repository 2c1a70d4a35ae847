"""The theory of a campaign cell uses the flocks that cell really simulated (docs/physics.md §4).

A small store at C = 1.0 and C = 1.3 (no snapshots) is analysed. Every cell's flocks are then
re-relaxed from the cell's own seeds, independently of the store. The theory's radius must be
their equivalent radius, and lam_min_theory the closed form for it. The disk closure must also
agree with the theory built from those exact flock shapes.
"""

from __future__ import annotations

import numpy as np
import pytest
from analysis_fixtures import make_store

from sweepengine.analysis import pipeline
from sweepengine.analysis.theory import symmetric_threshold
from sweepengine.engine import relax_flocks
from sweepengine.features import flock_radius
from sweepengine.seeds import swarm_seeds
from sweepengine.store import open_campaign

CAMPAIGN = """
name = "theory-flocks-test"
[grid]
theta = [0.05]
lam = [0.2, 0.6]
C = [1.0, 1.3]
l = [0.75]
alpha = [1.0]
N = [12, 30]
seeds = 2
[fixed]
beta = 5.0
D = 25.0
T = 4.0
dt = 0.05
save_interval = 1.0
[run]
device = "cpu"
systems_per_batch = 64
cells_per_unit = 4
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_store(tmp_path_factory.mktemp("theory") / "flocks.zarr", CAMPAIGN)


def test_theory_takes_the_radius_of_the_simulated_flocks_at_C_1_0_and_1_3(store):
    ds = open_campaign(store)
    assert "snapshot_x" not in ds  # no snapshots: the radius must come from the engine's record
    an = pipeline.analyze(ds)
    seeds = ds["cell_seed"]
    lam_t = {}
    for C in (1.0, 1.3):
        for N in (12, 30):
            cell = dict(C=C, l=0.75, alpha=1.0, N=N)
            s = np.asarray(seeds.sel(cell).values, dtype=np.uint64).reshape(-1)  # the cells' engine seeds
            seed_a, seed_b = swarm_seeds(s)
            n = np.full(2 * len(s), N)
            CC, ll = np.full(len(n), C), np.full(len(n), 0.75)
            shapes, _, _ = relax_flocks(n, CC, ll, np.concatenate([seed_a, seed_b]), iterations=3000, device="cpu")
            R = flock_radius(shapes, n)
            got = an["theory_radius"].sel(cell).values
            np.testing.assert_allclose(got, [R[: len(s)].mean(), R[len(s) :].mean()], rtol=1e-5)
            expected = symmetric_threshold(N, 1.0, 5.0, C, 0.75, R=float(R.mean()))
            assert float(an["lam_min_theory"].sel(cell)) == pytest.approx(expected.lam_min, rel=1e-4)
            assert float(an["orbit_radius_theory"].sel(cell)) == pytest.approx(expected.orbit_radius, rel=1e-3)
            dens = an["theory_density"].sel(cell).values
            np.testing.assert_allclose(dens, N / (np.pi * got**2), rtol=1e-6)
            # the uniform-disk closure is close to the theory built from one of those exact flocks
            exact = symmetric_threshold(N, 1.0, 5.0, C, 0.75, shape=shapes[0, :N])
            assert exact.lam_min == pytest.approx(expected.lam_min, rel=0.1)
            lam_t[C, N] = expected.lam_min
    # stronger repulsion: larger, sparser flocks and a larger lam_min (paper Fig. 6)
    assert lam_t[1.3, 12] > lam_t[1.0, 12] and lam_t[1.3, 30] > lam_t[1.0, 30]
    assert float(an["theory_radius"].sel(C=1.3, N=30).mean()) > float(an["theory_radius"].sel(C=1.0, N=30).mean())


def test_a_store_without_radii_gets_no_theory(store):
    ds = open_campaign(store).drop_vars("flock_radius")
    th = pipeline.theory_dataset(ds)
    assert np.all(np.isnan(th["lam_min_theory"].values))
    assert "no flock radii" in th.attrs["theory_radius"]
