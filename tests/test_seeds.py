"""Engine seeds keep all 64 bits: a stored ``cell_seed`` is the seed its cell was simulated with.

Cell seeds are splitmix64 outputs, spread over [0, 2**64); a float64 keeps 53 bits, so a seed that
passes through one names other flocks than the stored value does. Stores made before the
``engine_seed`` attribute did exactly that, and resuming one must keep doing it.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TINY_CAMPAIGN

from sweepengine.campaign import parse_campaign
from sweepengine.grid import batch_kwargs, cell_seeds
from sweepengine.seeds import ENGINE_SEED_RULE, engine_seeds, swarm_seeds
from sweepengine.specs import CollisionBatch

BIG = np.array([0, 2**53 + 1, 2**63 + 12345, 2**64 - 1], dtype=np.uint64)
#: two cells in two work units, so that a store can be left half written
TWO_UNITS = TINY_CAMPAIGN.replace("systems_per_batch = 2", "systems_per_batch = 1").replace(
    "cells_per_unit = 2", "cells_per_unit = 1"
)


def batch(seed, **kw) -> CollisionBatch:
    return CollisionBatch(n_a=3, n_b=3, alpha_a=1.0, alpha_b=1.0, lam_a=1.0, lam_b=1.0, beta=5.0, C=10 / 9, l=0.75,
                          theta=0.0, D=12.0, seed=seed, T=1.0, dt=0.05, save_interval=1.0, **kw)  # fmt: skip


def test_a_batch_keeps_every_bit_of_its_seeds():
    got = batch(BIG).seed
    assert got.dtype == np.uint64 and np.array_equal(got, BIG)
    assert batch(int(BIG[2])).seed[0] == BIG[2]  # a Python int above 2**63
    assert batch(np.arange(4, dtype=np.int64)).seed.tolist() == [0, 1, 2, 3]
    assert batch(7.0).seed[0] == 7
    # the bits matter: 2**53 + 1 through a float64 is 2**53, whose flocks are others
    rounded = BIG[:3].astype(np.float64).astype(np.uint64)
    assert rounded[1] == 2**53 and swarm_seeds(BIG[1:2])[0] != swarm_seeds(rounded[1:2])[0]


@pytest.mark.parametrize("seed", [-1, 1.5, float("nan"), 2.0**64, 2**64, "x", [[1, 2]], [1, -2]])
def test_a_seed_that_is_not_a_64_bit_whole_number_is_refused_naming_the_field(seed):
    with pytest.raises(ValueError, match="^seed must be"):
        batch(seed)


def test_engine_seeds_of_each_store_rule():
    assert np.array_equal(engine_seeds(BIG, ENGINE_SEED_RULE), BIG)
    old = engine_seeds(BIG[:3], None)  # the former float64 pass (2**64 - 1 overflows there: left out)
    assert old.tolist() == [0, 2**53, 2**63 + 12288]
    with pytest.raises(ValueError, match="engine_seed='float'"):
        engine_seeds(BIG, "float")


def one_cell(spec, flat: int, seed: np.ndarray) -> np.ndarray:
    """The feature series of grid cell ``flat`` simulated alone with engine seed ``seed``."""
    from sweepengine.engine import simulate

    r = simulate(CollisionBatch(**batch_kwargs(spec, np.array([flat]), np.asarray(seed, dtype=np.uint64))))
    return r.features[0].astype(np.float32)


def test_a_stored_cell_seed_reproduces_its_cell(tmp_path):
    from sweepengine.runner import run_campaign
    from sweepengine.store import open_campaign, read_attrs

    spec = parse_campaign(TWO_UNITS)
    path = tmp_path / "c.zarr"
    run_campaign(spec, path, progress=False, log=lambda s: None)
    assert read_attrs(path)["engine_seed"] == ENGINE_SEED_RULE
    ds = open_campaign(path).load()
    stored = ds.cell_seed.values.reshape(-1)
    assert np.array_equal(stored, cell_seeds(spec).reshape(-1)) and (stored > 2**53).all()
    series = ds.series.values.reshape(stored.size, *ds.series.shape[-2:])
    for flat in range(stored.size):
        np.testing.assert_array_equal(one_cell(spec, flat, stored[flat : flat + 1]), series[flat])


@pytest.mark.filterwarnings("ignore::UserWarning", "ignore:The data type")  # zarr's, from editing by hand
def test_a_store_made_before_the_seed_rule_resumes_with_its_own_rule(tmp_path):
    """A half-written store without ``engine_seed`` (as older versions made them) is finished with
    the float64-rounded seeds it was begun with; its first unit is untouched."""
    import zarr

    from sweepengine.runner import run_campaign
    from sweepengine.store import open_campaign, read_attrs

    spec = parse_campaign(TWO_UNITS)
    path = tmp_path / "old.zarr"
    run_campaign(spec, path, progress=False, log=lambda s: None, max_units=1)
    group = zarr.open_group(path, mode="r+")
    del group.attrs["engine_seed"]
    zarr.consolidate_metadata(path)
    before = open_campaign(path).load()
    run_campaign(spec, path, progress=False, log=lambda s: None)
    assert "engine_seed" not in read_attrs(path)
    after = open_campaign(path).load()
    stored = after.cell_seed.values.reshape(-1)
    series = after.series.values.reshape(stored.size, *after.series.shape[-2:])
    first = int(np.flatnonzero(np.isfinite(before.final.values.reshape(stored.size, -1)[:, 0]))[0])
    later = 1 - first
    np.testing.assert_array_equal(series[first], before.series.values.reshape(series.shape)[first])
    legacy = one_cell(spec, later, engine_seeds(stored[later : later + 1], None))
    np.testing.assert_array_equal(series[later], legacy)
    assert not np.array_equal(series[later], one_cell(spec, later, stored[later : later + 1]))  # the rule mattered
