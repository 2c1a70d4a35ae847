"""The fast build's one-exponential pair force (1/l = p/q): the NumPy reference, and per-system determinism."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params
from test_engine import random_systems

from sweepengine.engine import integrate, ratio_groups
from sweepengine.kernels.options import exponent_ratio
from sweepengine.kernels.reference import agent_mask, integrate_reference

DEVICES = device_params()


@pytest.mark.parametrize(
    ("l", "ratio"),
    [(0.75, (4, 3)), (0.5, (2, 1)), (1.0, (1, 1)), (2.0, (1, 2)), (1.25, (4, 5)), (0.6, (5, 3)), (0.125, (8, 1))],
)
def test_exponent_ratio_finds_p_over_q(l, ratio):
    p, q = exponent_ratio(l)
    assert (p, q) == ratio
    assert abs(p / q - 1.0 / l) <= 1e-12  # e^{-r} = u^q and e^{-r/l} = u^p with u = e^{-r/q}


@pytest.mark.parametrize("l", [0.7, 0.3, 1 / np.pi, 0.75 * (1 + 1e-6), 0.1, 0.0, -0.75, np.inf, np.nan])
def test_exponent_ratio_refuses_what_is_not_a_small_ratio(l):
    """0.7 = 7/10 and 0.3 need a term above 8, 1/pi is irrational, 0.75 (1 + 1e-6) is off 4/3 by
    more than float32 rounding, and the rest are not lengths."""
    assert exponent_ratio(l) is None


def test_ratio_groups_split_by_each_systems_own_l():
    l = np.array([0.75, 0.7, 0.75, 0.5, 0.7])
    rows = np.array([True, True, True, True, False])
    groups = {key: list(idx) for key, idx in ratio_groups(l, rows, fast=True)}
    assert groups == {(4, 3): [0, 2], None: [1], (2, 1): [3]}
    assert [(k, list(i)) for k, i in ratio_groups(l, rows, fast=False)] == [(None, [0, 1, 2, 3])]


@pytest.mark.parametrize("device", DEVICES)
def test_ratio_forms_match_numpy_reference_and_depend_only_on_own_l(device):
    """Systems with l = 0.75 (4/3), 1.25 (4/5: q > p), 0.5 (2/1) and 0.7 (the two-exponential
    form) in one fast-math batch: every system agrees with the float64 NumPy reference after 500
    steps, and each one's records are bit for bit those of the same system integrated alone, so a
    system's arithmetic does not depend on which systems share its batch."""
    rng = np.random.default_rng(11)
    pairs = [(20, 20), (20, 13), (9, 20), (15, 15)]
    x0, v0, alpha, lam, n_a, n_b, beta, C, _ = random_systems(rng, pairs, M=40)
    l = np.array([0.75, 1.25, 0.5, 0.7])  # noqa: E741
    assert [exponent_ratio(v) for v in l] == [(4, 3), (4, 5), (2, 1), None]
    dt, n_steps = 0.01, 500
    args = (x0, v0, alpha, lam, n_a, n_b, beta, C, l)
    batch = integrate(*args, dt=dt, n_steps=n_steps, save_every=100, device=device, fast_math=True)
    x_ref, v_ref = integrate_reference(*args, dt=dt, n_steps=n_steps)
    mask = agent_mask(n_a, n_b, 40)
    assert np.abs(x_ref - x0)[mask].max() > 1.0
    np.testing.assert_allclose(batch.x[mask], x_ref[mask], atol=2e-4, rtol=0)
    np.testing.assert_allclose(batch.v[mask], v_ref[mask], atol=2e-4, rtol=0)
    for s in range(len(pairs)):
        one = integrate(*(a[s : s + 1] for a in args), dt=dt, n_steps=n_steps, save_every=100, device=device,
                        fast_math=True)  # fmt: skip
        np.testing.assert_array_equal(one.features[0], batch.features[s])
        np.testing.assert_array_equal(one.x[0], batch.x[s])


@pytest.mark.parametrize("device", DEVICES)
def test_ratio_form_is_its_own_arithmetic_with_the_same_physics(device):
    """At l = 0.75 the kernel's (4, 3) form and its two-exponential fast form are different round-off
    (so the ratio path really ran) of the same forces: one RK4 step apart by float32 rounding only."""
    from sweepengine.engine import _kernels

    collide = _kernels()
    rng = np.random.default_rng(3)
    x0, v0, alpha, lam, n_a, n_b, beta, C, _ = random_systems(rng, [(20, 20), (12, 17)], M=40)
    l = np.full(2, 0.75)  # noqa: E741
    common = dict(dt=0.01, n_saves=2, save_every=1, snapshot_slot=np.full(2, -1, np.int32), snapshot_stride=1,
                  device=device, fast_math=True)  # fmt: skip
    inputs = (x0, v0, alpha, lam, n_a, n_b, beta, C, l, np.full(2, np.inf))
    two = collide.integrate(*inputs, **common)
    one = collide.integrate(*inputs, **common, exponent_ratio=(4, 3))
    mask = agent_mask(n_a, n_b, 40)
    step = np.abs(two["v"] - v0)[mask].max()
    diff = np.abs(one["v"] - two["v"])[mask].max()
    assert step > 1e-4 and 0 < diff < 1e-5 * max(1.0, float(np.abs(two["v"]).max()))


def test_kernel_refuses_a_ratio_that_does_not_hold():
    from sweepengine.engine import _kernels

    collide = _kernels()
    rng = np.random.default_rng(3)
    x0, v0, alpha, lam, n_a, n_b, beta, C, _ = random_systems(rng, [(5, 5), (5, 5)], M=10)
    common = dict(dt=0.01, n_saves=2, save_every=1, snapshot_slot=np.full(2, -1, np.int32), snapshot_stride=1)
    inputs = (x0, v0, alpha, lam, n_a, n_b, beta, C, np.array([0.75, 0.7]), np.full(2, np.inf))
    with pytest.raises(ValueError, match="system 1: l=0.7"):
        collide.integrate(*inputs, **common, fast_math=True, exponent_ratio=(4, 3))
    with pytest.raises(ValueError, match="fast_math"):
        collide.integrate_kernel(fast_math=False, exponent_ratio=(4, 3))
    with pytest.raises(ValueError, match="serial"):
        collide.integrate_kernel(pair_loop="serial", exponent_ratio=(4, 3))


@pytest.mark.parametrize("device", DEVICES)
def test_ratio_groups_run_segmented_with_progress_bit_for_bit(device):
    """A fast-math batch of two ratio groups (l = 0.75 and 0.7) with a progress callback: each
    group runs as its own segmented launches, the callback counts up over both groups to the
    batch's total, and the records and exits are the single launches' exactly."""
    from early_exit_case import integrate_kwargs

    kw = integrate_kwargs(device)
    kw["l"] = np.where(np.arange(len(kw["l"])) % 3 == 0, 0.7, 0.75)
    one = integrate(**kw, fast_math=True)
    calls = []
    seg = integrate(**kw, fast_math=True, on_segment=lambda done, total: calls.append((done, total)),
                    segment_seconds=0.0)  # fmt: skip
    total = kw["n_steps"] // kw["save_every"]
    assert calls[-1] == (2 * total, 2 * total) and len(calls) == 2 * total
    assert all(b[0] > a[0] for a, b in zip(calls, calls[1:], strict=False))
    assert np.isfinite(one.exit_time).any()
    np.testing.assert_array_equal(seg.exit_time, one.exit_time)
    for name in ("features", "x", "v"):
        assert np.array_equal(getattr(seg, name), getattr(one, name), equal_nan=True), name


@pytest.mark.parametrize("device", DEVICES)
def test_ratio_loop_from_an_odd_slot_start_sums_every_pair_in_order(device):
    """Three systems per block with an odd padded size M = 23: the middle system's agents start at
    tile index 23, where the ratio loop takes its first pair alone so that its octets start on an
    even index (two positions per shared load on CUDA; kernels/collide.py). The records equal one
    system per block bit for bit (every pair, in the same order), and the NumPy reference."""
    from sweepengine.engine import _kernels

    collide = _kernels()
    rng = np.random.default_rng(5)
    x0, v0, alpha, lam, n_a, n_b, beta, C, _ = random_systems(rng, [(12, 11), (10, 13), (11, 12)], M=23)
    l = np.full(3, 0.75)  # noqa: E741
    common = dict(dt=0.01, n_saves=3, save_every=50, snapshot_slot=np.full(3, -1, np.int32), snapshot_stride=1,
                  device=device, fast_math=True, exponent_ratio=(4, 3))  # fmt: skip
    inputs = (x0, v0, alpha, lam, n_a, n_b, beta, C, l, np.full(3, np.inf))
    one = collide.integrate(*inputs, **common, systems_per_block=1)
    three = collide.integrate(*inputs, **common, systems_per_block=3)
    for key in ("features", "x", "v"):
        np.testing.assert_array_equal(three[key], one[key], err_msg=key)
    x_ref, v_ref = integrate_reference(x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=0.01, n_steps=100)
    mask = agent_mask(n_a, n_b, 23)
    assert np.abs(x_ref - x0)[mask].max() > 0.1
    np.testing.assert_allclose(three["x"][mask], x_ref[mask], atol=2e-4, rtol=0)
    np.testing.assert_allclose(three["v"][mask], v_ref[mask], atol=2e-4, rtol=0)
