"""Rebalanced launches (sweepengine/launches.py): the systems still integrating first in each later
launch, with the single launch's records, exits and final states bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_loop_params
from early_exit_case import scatter_and_mill_kwargs

from sweepengine import engine, launches
from sweepengine.kernels.exit import EXIT_NONE
from sweepengine.specs import CollisionBatch

T = 150.0


@pytest.mark.parametrize(("device", "pair_loop"), device_loop_params())
@pytest.mark.parametrize("n_launches", [2, 7])
def test_rebalanced_launches_give_the_single_launch_bit_for_bit(monkeypatch, device, pair_loop, n_launches):
    """The scatter-and-mill batch (10 collisions of 10 + 10 agents): its scattered collisions
    exit early, so each later launch reorders the rows, and the captured ones run to T. The
    rebalanced run is forced on every device (the engine takes it on CUDA only)."""
    batch = CollisionBatch(**scatter_and_mill_kwargs(device, T=T), pair_loop=pair_loop)
    monkeypatch.setattr(launches, "rebalances", lambda *a: False)
    one = engine.simulate(batch)
    calls = []

    def counted(*args, **kw):
        calls.append((kw["k_start"], args[0].shape[0], None if kw["resume"] is None else kw["resume"]["exit_index"]))
        return kernel(*args, **kw)

    kernel = engine._kernels().integrate
    monkeypatch.setattr(launches, "rebalances", lambda *a: True)
    monkeypatch.setattr(launches, "REBALANCE_LAUNCHES", n_launches)
    monkeypatch.setattr(engine, "_kernels", lambda: type("K", (), {"integrate": staticmethod(counted)}))
    re = engine.simulate(batch)
    assert len(calls) == n_launches
    assert [k for k, _, _ in calls] == np.linspace(0, T, n_launches + 1)[:-1].round().astype(int).tolist()
    # the rows were reordered: the last launch starts with the systems still integrating first,
    # and in batch order some system that had exited came before one still integrating
    last = calls[-1][0]
    gone = one.exit_time < last  # exited before the last launch (NaN: never)
    assert np.any(gone[:-1] & ~gone[1:])
    resumed = calls[-1][2]
    np.testing.assert_array_equal(np.sort(resumed >= 0), resumed >= 0)  # still integrating first
    assert (resumed >= 0).sum() == gone.sum()
    np.testing.assert_array_equal(re.exit_time, one.exit_time)
    np.testing.assert_array_equal(re.exit_kind, one.exit_kind)
    assert set(one.exit_kind.tolist()) - {EXIT_NONE}
    for name in ("features", "x", "v", "diverged"):
        assert np.array_equal(getattr(re, name), getattr(one, name), equal_nan=True), name


def test_only_one_wave_cuda_batches_with_early_exit_rebalance():
    """``rebalances`` declines a CPU batch, a batch with snapshots, without early exit or with
    fewer save intervals than launches (it does not need a GPU to say so)."""
    launch = {"device": "cpu", "n_saves": 101, "fast_math": True}
    none = np.full(8, -1)
    assert not launches.rebalances(launch, 8, 20, True, none)
    assert not launches.rebalances(launch | {"n_saves": launches.REBALANCE_LAUNCHES}, 8, 20, True, none)
    assert not launches.rebalances(launch, 8, 20, False, none)
    assert not launches.rebalances(launch, 8, 20, True, np.array([0, -1, -1, -1, -1, -1, -1, -1]))
