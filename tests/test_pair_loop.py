"""[run].pair_loop and CollisionBatch(pair_loop=...): validated with one-line errors, part of the
store's identity when not the default, not of the seeds; the serial path's buffers.

(The kernels' results per pair loop are held to the reference in tests/test_engine.py and
tests/test_serial.py. A block loop with Newton's third law, pair_loop "newton", was removed after
its GPU measurement, bench/README.md; a campaign naming it is refused with that reason.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_engine import collision_batch, lattice_state

import sweepengine.kernels.collide as kc
from sweepengine.campaign import CampaignError, parse_campaign
from sweepengine.engine import integrate
from sweepengine.grid import batch_kwargs, cell_seeds
from sweepengine.kernels.options import PAIR_LOOPS
from sweepengine.specs import CollisionBatch

TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"


def test_bad_pair_loop_is_refused():
    assert PAIR_LOOPS == ("all", "serial", "tiles")
    with pytest.raises(ValueError, match="pair_loop='pairs' is not one of 'all', 'serial', 'tiles'"):
        collision_batch([0.1, 0.2], theta=0.1, seed=[1, 2], device="cpu", pair_loop="pairs")
    with pytest.raises(ValueError, match="pair_loop"):
        collision_batch([0.1, 0.2], theta=0.1, seed=[1, 2], device="cpu", pair_loop=None)
    x0, v0, M = lattice_state(np.random.default_rng(0))
    with pytest.raises(ValueError, match="pair_loop"):
        integrate(x0, v0, np.zeros((2, M)), np.ones((2, M)), 6, 6, 0.0, 1.0, 0.75, dt=0.1, n_steps=1, save_every=1,
                  pair_loop="newton")  # fmt: skip
    with pytest.raises(ValueError, match="pair_loop"):
        kc.integrate_kernel(pair_loop="half")


def test_campaign_pair_loop_key():
    """[run].pair_loop: validated, in the store's identity when not the default, not in the seeds."""
    text = TINY.read_text()
    base = parse_campaign(text)
    serial = parse_campaign(text.replace("[run]", '[run]\npair_loop = "serial"'))
    explicit = parse_campaign(text.replace("[run]", '[run]\npair_loop = "all"'))
    assert base.pair_loop == "all" and serial.pair_loop == "serial"
    assert explicit.campaign_hash == base.campaign_hash  # the default keeps old stores' hashes
    assert serial.campaign_hash != base.campaign_hash
    assert parse_campaign(serial.canonical).pair_loop == "serial"
    np.testing.assert_array_equal(cell_seeds(serial), cell_seeds(base))  # the same collisions
    flat = np.arange(2)
    assert CollisionBatch(**batch_kwargs(serial, flat, cell_seeds(serial).reshape(-1)[flat])).pair_loop == "serial"
    for bad in ('"Serial"', "1", "true"):
        with pytest.raises(CampaignError, match=r"\[run\]\.pair_loop: .* is not one of 'all', 'serial', 'tiles'") as e:
            parse_campaign(text.replace("[run]", f"[run]\npair_loop = {bad}"))
        assert "\n" not in str(e.value)
    with pytest.raises(CampaignError, match=r'"newton" was removed: slower than "all" on the GPU') as e:
        parse_campaign(text.replace("[run]", '[run]\npair_loop = "newton"'))
    assert "\n" not in str(e.value)


def test_bytes_per_system_counts_the_serial_scratch():
    # five vec2 (ten float32) of scratch per agent for the thread-per-system path, none for "all"
    assert kc.bytes_per_system(40, 2, "serial") == kc.bytes_per_system(40, 2) + 4 * 10 * 40
    assert kc.bytes_per_system(40, 2, "all") == kc.bytes_per_system(40, 2)
