"""Flock relaxation (FIRE, docs/physics.md §2) against an independent float64 force sum.

The kernel's residual max_i |F_i| is checked by recomputing every force in float64 with the NumPy
reference (``kernels/reference.interaction_forces``) at the positions the kernel returned, and the
recorded flock radius against its NumPy definition on the t = 0 snapshot.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params

from sweepengine.engine import RELAX_TOLERANCE, relax_flocks, simulate
from sweepengine.features import flock_radius
from sweepengine.kernels.reference import interaction_forces
from sweepengine.specs import CollisionBatch


def _float64_residual(x: np.ndarray, n: np.ndarray, C: np.ndarray, l: np.ndarray) -> np.ndarray:  # noqa: E741
    mask = np.arange(x.shape[1])[None, :] < n[:, None]
    f = interaction_forces(x.astype(np.float64), mask, C, l, 1.0, 1.0)
    return np.sqrt(np.sum(f * f, -1)).max(-1)


@pytest.mark.parametrize("device", device_params())
def test_fire_converges_at_N_200_to_the_stated_tolerance(device):
    """Two N = 200 swarms (C = 10/9 and 1.3): max|F| < RELAX_TOLERANCE, confirmed in float64, in
    well under the iteration cap (its cost is measured in bench/relax_cost.py, not here)."""
    n = np.array([200, 200])
    C = np.array([10 / 9, 1.3])
    l = np.array([0.75, 0.75])
    relax_flocks(n[:1] // 20, C[:1], l[:1], np.array([0]), iterations=10, device=device)  # compile first
    x, residual, used = relax_flocks(n, C, l, np.array([5, 6]), iterations=3000, device=device)
    assert np.all(residual < RELAX_TOLERANCE) and np.all(used < 3000)
    ref = _float64_residual(x, n, C, l)
    np.testing.assert_allclose(ref, residual, rtol=0.05)  # the kernel's own residual is the true one
    assert np.all(ref < 1.1 * RELAX_TOLERANCE)
    # centred, compact and not collapsed: agents keep a finite spacing (repulsion C/l > 1 at contact)
    np.testing.assert_allclose(x.mean(1), 0.0, atol=1e-5)
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1) + np.eye(200)[None] * 1e9
    assert d.min() > 0.02
    R = flock_radius(x, n)
    assert np.all((R > 0.5) & (R < 4.0)) and R[1] > R[0]  # stronger repulsion, larger flock


@pytest.mark.parametrize("device", device_params())
def test_unconverged_relaxation_says_so(device):
    x, residual, used = relax_flocks(np.array([60]), np.array([10 / 9]), np.array([0.75]), np.array([1]),
                                     iterations=5, device=device)  # fmt: skip
    assert used[0] == 6 and residual[0] > RELAX_TOLERANCE
    np.testing.assert_allclose(residual, _float64_residual(x, np.array([60]), np.array([10 / 9]), np.array([0.75])),
                               rtol=0.02)  # fmt: skip


@pytest.mark.parametrize("device", device_params())
@pytest.mark.parametrize("C", [1.0, 1.3])
def test_engine_records_the_radius_of_the_flocks_it_used(C, device):
    """BatchResult.flock_radius is features.flock_radius of the swarms at t = 0 (translation-free)."""
    batch = CollisionBatch(
        n_a=12, n_b=20, alpha_a=1.0, alpha_b=1.0, lam_a=0.5, lam_b=0.5, beta=5.0, C=C, l=0.75, theta=[0.1, 0.2],
        D=25.0, seed=[1, 2], T=2.0, dt=0.05, save_interval=1.0, snapshot_systems=(0, 1), snapshot_interval=2.0,
        device=device,
    )  # fmt: skip
    r = simulate(batch)
    x0 = r.snapshot_x[:, 0]
    np.testing.assert_allclose(r.flock_radius[:, 0], flock_radius(x0[:, :12]), rtol=1e-5)
    np.testing.assert_allclose(r.flock_radius[:, 1], flock_radius(x0[:, 12:32]), rtol=1e-5)
    assert np.all(r.relax_residual < RELAX_TOLERANCE)


@pytest.mark.parametrize("device", device_params())
def test_fast_math_relaxation_converges_to_the_accurate_flock(device):
    """The fast-math build (``forces.morse_force_fast``) meets the same tolerance, confirmed in
    float64 (its own residual comes from its approximate forces). On CPU, where it only rearranges
    the arithmetic, it relaxes to the accurate build's flock, round-off apart; on CUDA (approximate
    exp2/rsqrt) the float64 residual must stay under the classifier's 1e-3 and the radius agree."""
    n = np.array([37, 100])
    C = np.array([10 / 9, 1.3])
    l = np.array([0.75, 0.75])
    seed = np.array([3, 4])
    acc = relax_flocks(n, C, l, seed, iterations=3000, device=device)
    fast = relax_flocks(n, C, l, seed, iterations=3000, device=device, fast_math=True)
    x, residual, used = fast
    assert np.all(residual < RELAX_TOLERANCE) and np.all(used < 3000)
    ref = _float64_residual(x, n, C, l)
    assert not np.array_equal(x, acc[0])  # the fast build did run
    if device != "cpu":
        assert np.all(ref < 1e-3), ref
        np.testing.assert_allclose(flock_radius(x, n), flock_radius(acc[0], n), rtol=1e-2)
        return
    np.testing.assert_allclose(ref, residual, rtol=0.05)
    assert np.all(ref < 1.1 * RELAX_TOLERANCE)
    assert np.abs(x - acc[0]).max() < 1e-3  # forces of 1e-4 move agents by ~1e-4 (stiffness ~1)
    assert np.all(np.abs(used - acc[2]) <= 0.05 * acc[2] + 5)
    np.testing.assert_allclose(flock_radius(x, n), flock_radius(acc[0], n), rtol=1e-4)


@pytest.mark.parametrize("device", [p for p in device_params() if p.id == "cpu"])
def test_engine_relaxes_with_the_batchs_fast_math_build(device):
    """simulate(fast_math=True) prepares its flocks with the fast relaxation, the default with the
    accurate one (engine.prepare_initial_state passes the flag)."""
    from sweepengine.engine import prepare_initial_state
    from sweepengine.seeds import swarm_seeds

    kw = dict(n_a=12, n_b=20, alpha_a=1.0, alpha_b=1.0, lam_a=0.5, lam_b=0.5, beta=5.0, C=10 / 9, l=0.75)
    kw |= dict(theta=0.1, D=25.0, seed=[1, 2], T=1.0, dt=0.05, save_interval=1.0, device=device)
    seed_a, seed_b = swarm_seeds(np.array([1, 2]))
    n = np.array([12, 12, 20, 20])
    CC, ll = np.full(4, 10 / 9), np.full(4, 0.75)
    got = {}
    for fast_math in (False, True):
        _, _, residual, _ = got[fast_math] = prepare_initial_state(CollisionBatch(**kw, fast_math=fast_math))
        expect = relax_flocks(n, CC, ll, np.concatenate([seed_a, seed_b]), iterations=3000, device=device,
                              fast_math=fast_math)[1]  # fmt: skip
        np.testing.assert_array_equal(residual, np.stack([expect[:2], expect[2:]], axis=1))
        assert np.all(residual < RELAX_TOLERANCE)
    assert not np.array_equal(got[True][0], got[False][0])  # different builds, different round-off


def test_each_distinct_flock_is_relaxed_once_and_bit_for_bit_as_in_its_batch(monkeypatch):
    """relax_flocks relaxes each distinct (n, C, l, seed) once: repeats within a call and in later
    calls (a search's rounds) reuse it, and every shape, residual and iteration count equals the
    kernel's relaxation of the whole call at once, bit for bit (same block size)."""
    from sweepengine import engine
    from sweepengine.kernels import relax as relax_module

    n = np.array([40, 40, 24, 40, 24])
    C, l = np.full(5, 10 / 9), np.full(5, 0.75)
    seed = np.array([11, 12, 13, 11, 13])  # rows 3 and 4 repeat rows 0 and 2
    kw = dict(tolerance=RELAX_TOLERANCE, max_iter=3000, device="cpu")
    whole = relax_module.relax(n.astype(np.int32), C.astype(np.float32), l.astype(np.float32),
                               seed.astype(np.int32), **kw)  # fmt: skip
    monkeypatch.setattr(engine, "_flock_memo", type(engine._flock_memo)())
    relaxed = []
    real = relax_module.relax

    def counting(n_, *args, **kwargs):
        relaxed.append(len(n_))
        return real(n_, *args, **kwargs)

    monkeypatch.setattr(relax_module, "relax", counting)
    first = relax_flocks(n, C, l, seed, iterations=3000, device="cpu")
    again = relax_flocks(n[[4, 1]], C[:2], l[:2], seed[[4, 1]], iterations=3000, device="cpu")
    other = relax_flocks(n[:1], C[:1], l[:1], np.array([14]), iterations=3000, device="cpu")
    assert relaxed == [3, 1]  # three distinct flocks, none again, then the new seed
    for got, want in zip(first, whole, strict=True):
        np.testing.assert_array_equal(got, want)
    for got, want in zip(again, whole, strict=True):
        np.testing.assert_array_equal(got, want[[4, 1]])
    assert other[2][0] <= 3000 and np.isfinite(other[0]).all()
    monkeypatch.setattr(engine, "FLOCK_MEMO_SIZE", 2)
    relax_flocks(n[:3], C[:3], l[:3], seed[:3], iterations=3000, device="cpu")
    assert len(engine._flock_memo) == 3  # at most the memo's size, or one call's distinct flocks
