"""pair_loop "newton" (each pair evaluated once per RK4 stage, the reaction applied to the partner):
the same reference, the default build's results to float32 round-off, and forces that cancel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import device_params
from early_exit_case import integrate_kwargs
from test_engine import C_PAPER, L_PAPER, collision_batch, lattice_state, random_systems

import sweepengine.kernels.collide as kc
from sweepengine.campaign import CampaignError, parse_campaign
from sweepengine.engine import integrate
from sweepengine.grid import batch_kwargs, cell_seeds
from sweepengine.kernels.reference import agent_mask, integrate_reference, morse_derivative
from sweepengine.specs import CollisionBatch

DEVICES = device_params()
TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"
# odd and even n (the n/2-apart pair), n_a != n_b, padding up to M = 40, an n = 2 system
PAIRS = [(20, 20), (20, 13), (9, 20), (7, 6), (1, 1), (13, 14), (20, 19)]


def _kernel_args(p):
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = p
    S = x0.shape[0]
    return (x0, v0, alpha, lam, n_a, n_b, beta, C, l, np.full(S, np.inf, np.float32))


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("systems_per_block", [None, 3], ids=["default", "packed3"])
@pytest.mark.parametrize("fast_math", [False, True], ids=["accurate", "fastmath"])
def test_newton_equals_default_build_to_round_off_in_a_mixed_batch(device, systems_per_block, fast_math):
    """A mixed-size batch (odd/even n, padding, 3 systems per block with a half-empty last block),
    early exit on, 300 steps: newton and default agree to float32 round-off, both match the
    reference, and the padding lanes stay untouched."""
    rng = np.random.default_rng(11)
    p = random_systems(rng, PAIRS, M=40)
    S = len(PAIRS)
    dt, n_saves, every = 0.01, 4, 100
    kw = dict(
        dt=dt, n_saves=n_saves, save_every=every, snapshot_slot=np.array([-1, 0, -1, -1, 1, -1, -1], np.int32),
        snapshot_stride=1, device=device, systems_per_block=systems_per_block, fast_math=fast_math,
        exit_distance=np.full(S, 1e30),  # early exit on (nothing decides this early): its gathers run
    )  # fmt: skip
    out = {pl: kc.integrate(*_kernel_args(p), **kw, pair_loop=pl) for pl in ("all", "newton")}
    a, b = out["all"], out["newton"]
    mask = agent_mask(p[4], p[5], 40)
    x_ref, v_ref = integrate_reference(*p, dt=dt, n_steps=(n_saves - 1) * every)
    for o in (a, b):
        tol = 5e-4 if fast_math else 2e-4
        np.testing.assert_allclose(o["x"][mask], x_ref[mask], atol=tol, rtol=0)
        np.testing.assert_allclose(o["v"][mask], v_ref[mask], atol=tol, rtol=0)
        assert np.all(o["x"][~mask] == 0) and np.all(o["v"][~mask] == 0)
    assert not np.array_equal(a["x"], b["x"])  # really another sum order (not the same build twice)
    np.testing.assert_allclose(b["x"], a["x"], atol=5e-5, rtol=0)
    np.testing.assert_allclose(b["v"], a["v"], atol=5e-5, rtol=0)
    np.testing.assert_allclose(b["features"], a["features"], atol=5e-5, rtol=1e-4)
    np.testing.assert_allclose(b["snap_x"], a["snap_x"], atol=5e-5, rtol=0)
    np.testing.assert_array_equal(b["exit_index"], a["exit_index"])


@pytest.mark.parametrize("device", DEVICES)
def test_newton_and_default_give_the_same_collisions_with_early_exit(device):
    """The scatter-and-mill batch (tests/early_exit_case.py, T = 100, 5000 steps, early exit on):
    the same exit save points; the six scattering systems' records agree to round-off over the
    whole run, the four milling ones up to t = 20 (later a mill amplifies float32 round-off to
    O(1), as between any two builds: measured 2e-4 at t = 30, O(1) from t ~ 40)."""
    kw = integrate_kwargs(device) | {"early_exit": True}
    a, b = (integrate(**kw, pair_loop=pl) for pl in ("all", "newton"))
    assert np.isfinite(a.exit_time[:3]).all()  # systems exit early: the comparison covers it
    np.testing.assert_array_equal(b.exit_time, a.exit_time)
    np.testing.assert_allclose(b.features[:6], a.features[:6], atol=2e-3, rtol=0)
    np.testing.assert_allclose(b.features[6:, :21], a.features[6:, :21], atol=2e-4, rtol=0)
    assert not np.array_equal(b.features, a.features)


@pytest.mark.parametrize("device", DEVICES)
def test_newton_reaction_forces_cancel(device):
    """alpha = beta = 0, one lam for all: the internal forces leave the total momentum unchanged
    (to float32 round-off), through close encounters. A lost, doubled or misplaced reaction moves it
    by O(1): the same run with the reaction term dropped is checked to be far off."""
    rng = np.random.default_rng(5)
    pairs = [(12, 9), (6, 6), (15, 14)]
    M = 32
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, pairs, M=M)
    alpha[:] = 0.0
    lam[:] = 0.7
    beta = np.zeros(len(pairs))
    mask = agent_mask(n_a, n_b, M)
    p0 = np.where(mask[..., None], v0, 0).astype(float).sum(1)
    r = integrate(
        x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=0.01, n_steps=400, save_every=100, device=device,
        pair_loop="newton", early_exit=False,
    )  # fmt: skip
    p = np.where(mask[..., None], r.v, 0).astype(float).sum(1)
    moved = np.abs(np.where(mask[..., None], r.v - v0, 0)).sum((1, 2))
    assert moved.min() > 1.0  # forces did change the velocities
    np.testing.assert_allclose(p, p0, atol=2e-4)
    # the check has teeth: without the reactions (each pair's force on its i < j agent only) the
    # initial state alone would move the momentum by far more than atol within one step
    for s, (na, nb) in enumerate(pairs):
        x = x0[s, : na + nb].astype(float)
        d = x[None, :, :] - x[:, None, :]  # d[i, j] = x_j - x_i
        r = np.linalg.norm(d, axis=-1) + np.eye(na + nb)
        g = d * (morse_derivative(r, C[s], l[s]) / r)[..., None]
        one_sided = lam[s, 0] * np.triu(np.ones((na + nb,) * 2), 1)[..., None] * g
        assert np.linalg.norm(one_sided.sum((0, 1))) * 0.01 > 10 * 2e-4


@pytest.mark.parametrize("device", DEVICES)
def test_newton_conserves_momentum_on_a_lattice_like_the_default(device):
    """tests/test_engine.py's lattice (alpha = beta = 0): momentum from the kernel's own features."""
    from sweepengine.features import INDEX

    rng = np.random.default_rng(2)
    x0, v0, M = lattice_state(rng)
    S, na = 2, 5  # odd n_a, even n
    alpha, lam = np.zeros((S, M)), np.full((S, M), 1.0)
    r = integrate(
        x0, v0, alpha, lam, np.full(S, na), np.full(S, M - na), np.zeros(S), np.full(S, C_PAPER),
        np.full(S, L_PAPER), dt=0.2, n_steps=40, save_every=4, device=device, pair_loop="newton",
    )  # fmt: skip
    f = r.features
    p = na * f[..., [INDEX["vel_a_x"], INDEX["vel_a_y"]]] + (M - na) * f[..., [INDEX["vel_b_x"], INDEX["vel_b_y"]]]
    np.testing.assert_allclose(p, np.broadcast_to(v0.astype(float).sum(1)[:, None], p.shape), atol=5e-5)


def test_bad_pair_loop_is_refused():
    with pytest.raises(ValueError, match="pair_loop='pairs' is not one of 'all', 'newton'"):
        collision_batch([0.1, 0.2], theta=0.1, seed=[1, 2], device="cpu", pair_loop="pairs")
    with pytest.raises(ValueError, match="pair_loop"):
        collision_batch([0.1, 0.2], theta=0.1, seed=[1, 2], device="cpu", pair_loop=None)
    x0, v0, M = lattice_state(np.random.default_rng(0))
    with pytest.raises(ValueError, match="pair_loop"):
        integrate(x0, v0, np.zeros((2, M)), np.ones((2, M)), 6, 6, 0.0, 1.0, 0.75, dt=0.1, n_steps=1, save_every=1,
                  pair_loop="Newton")  # fmt: skip
    with pytest.raises(ValueError, match="pair_loop"):
        kc.integrate_kernel(pair_loop="half")


def test_campaign_pair_loop_key():
    """[run].pair_loop: validated, in the store's identity when not the default, not in the seeds."""
    text = TINY.read_text()
    base = parse_campaign(text)
    newton = parse_campaign(text.replace("[run]", '[run]\npair_loop = "newton"'))
    explicit = parse_campaign(text.replace("[run]", '[run]\npair_loop = "all"'))
    assert base.pair_loop == "all" and newton.pair_loop == "newton"
    assert explicit.campaign_hash == base.campaign_hash  # the default keeps old stores' hashes
    assert newton.campaign_hash != base.campaign_hash
    assert parse_campaign(newton.canonical).pair_loop == "newton"
    np.testing.assert_array_equal(cell_seeds(newton), cell_seeds(base))  # the same collisions
    flat = np.arange(2)
    assert CollisionBatch(**batch_kwargs(newton, flat, cell_seeds(newton).reshape(-1)[flat])).pair_loop == "newton"
    for bad in ('"Newton"', "1", "true"):
        with pytest.raises(CampaignError, match=r"\[run\]\.pair_loop: .* is not one of 'all', 'newton'") as e:
            parse_campaign(text.replace("[run]", f"[run]\npair_loop = {bad}"))
        assert "\n" not in str(e.value)


def test_bytes_per_system_counts_the_reaction_scratch():
    assert kc.bytes_per_system(40, 2, "newton") == kc.bytes_per_system(40, 2) + 8 * 40
