"""The CPU path, pair_loop "serial" (kernels/serial.py): a thread per system, each pair once.

Its force sums add agent i's pairs in the order j = 0, 1, ... like the default loop, and the
reaction -f(x_i - x_j) equals f(x_j - x_i) exactly, so on the CPU it reproduces the default build
bit for bit, early exit, snapshots and resumed launches included.
"""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY_CAMPAIGN
from early_exit_case import FIXTURE, integrate_kwargs, scatter_and_mill_kwargs

from sweepengine.campaign import CampaignError, parse_campaign
from sweepengine.engine import integrate, simulate
from sweepengine.kernels.exit import EXIT_APART, EXIT_FLOCK
from sweepengine.specs import CollisionBatch
from sweepengine.store import open_campaign


@functools.cache
def runs(pair_loop: str):
    """The scatter, mill and flock batch to T = 300 with early exit and snapshots."""
    kw = scatter_and_mill_kwargs("cpu", T=300.0) | {"snapshot_systems": tuple(range(10)), "snapshot_interval": 5.0}
    return simulate(CollisionBatch(**kw, pair_loop=pair_loop))


def test_serial_reproduces_the_committed_integrator_output_bit_for_bit():
    ref = np.load(FIXTURE)
    r = integrate(**integrate_kwargs("cpu"), early_exit=False, pair_loop="serial")
    assert np.array_equal(r.features, ref["features"])
    assert np.array_equal(r.x, ref["x"]) and np.array_equal(r.v, ref["v"])


def test_serial_equals_the_default_loop_with_early_exit_and_snapshots():
    default, serial = runs("all"), runs("serial")
    assert {EXIT_APART, EXIT_FLOCK} <= set(serial.exit_kind.tolist())  # both continuations happen
    for name in ("features", "x", "v", "snapshot_x", "snapshot_v", "exit_kind"):
        assert np.array_equal(getattr(serial, name), getattr(default, name)), name
    np.testing.assert_array_equal(serial.exit_time, default.exit_time)


def test_a_segmented_serial_run_equals_one_launch():
    batch = CollisionBatch(**scatter_and_mill_kwargs("cpu", T=120.0), pair_loop="serial")
    one = simulate(batch)
    calls = []
    seg = simulate(batch, on_segment=lambda done, total: calls.append(done), segment_seconds=0.0)
    assert len(calls) == 120 and np.isfinite(one.exit_time).sum() >= 2
    np.testing.assert_array_equal(seg.exit_time, one.exit_time)
    for name in ("features", "x", "v", "exit_kind"):
        assert np.array_equal(getattr(seg, name), getattr(one, name)), name


def test_serial_is_refused_off_the_cpu_in_one_line():
    with pytest.raises(ValueError, match="CPU only"):
        CollisionBatch(**scatter_and_mill_kwargs("cuda:0"), pair_loop="serial")
    text = TINY_CAMPAIGN.replace('device = "cpu"', "device = 'cuda:0'\npair_loop = 'serial'")
    with pytest.raises(CampaignError, match=r"\[run\]\.pair_loop.*CPU only"):
        parse_campaign(text, source="t.toml")
    cpu = parse_campaign(TINY_CAMPAIGN.replace('device = "cpu"', "pair_loop = 'serial'"), source="t.toml")
    with pytest.raises(ValueError, match="CPU only"):
        cpu.with_device("cuda:0")


def test_cli_refuses_serial_on_a_gpu_before_creating_the_store(tmp_path):
    campaign = tmp_path / "c.toml"
    campaign.write_text(TINY_CAMPAIGN.replace('device = "cpu"', "device = 'cpu'\npair_loop = 'serial'"))
    run = subprocess.run(
        [sys.executable, "-m", "sweepengine", "run", str(campaign), "--store", str(tmp_path / "s.zarr"), "--device",
         "cuda:0"], capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "CPU only" in lines[0] and lines[0].startswith("sweepengine: error:")
    assert not (tmp_path / "s.zarr").exists()
    # on its own device the same campaign runs, and gives the default loop's store (same seeds too)
    for name, text in (("s", campaign.read_text()), ("d", TINY_CAMPAIGN)):
        (tmp_path / f"{name}.toml").write_text(text)
        done = subprocess.run(
            [sys.executable, "-m", "sweepengine", "-q", "run", str(tmp_path / f"{name}.toml"), "--store",
             str(tmp_path / f"{name}.zarr")], capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
    serial, default = (open_campaign(tmp_path / f"{n}.zarr") for n in ("s", "d"))
    assert np.array_equal(serial.series.values, default.series.values)
