"""The batched Warp integrator against the NumPy reference, conservation laws and analytic limits."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params

from sweepengine.engine import RELAX_TOLERANCE, integrate, simulate
from sweepengine.features import INDEX, feature_record, swarm_labels
from sweepengine.kernels.reference import agent_mask, integrate_reference, total_energy
from sweepengine.specs import CollisionBatch

DEVICES = device_params()
C_PAPER, L_PAPER = 10 / 9, 0.75


def random_systems(rng, pairs, M):
    """Random two-swarm states and parameters for systems with (n_a, n_b) in ``pairs``."""
    S = len(pairs)
    n_a = np.array([p[0] for p in pairs])
    n_b = np.array([p[1] for p in pairs])
    x0 = np.zeros((S, M, 2), np.float32)
    v0 = np.zeros((S, M, 2), np.float32)
    alpha = np.zeros((S, M))
    lam = np.zeros((S, M))
    for s, (na, nb) in enumerate(pairs):
        # two blobs 3 apart moving towards each other, random parameters per swarm
        x0[s, :na] = rng.normal(0, 0.8, (na, 2)) + [-1.5, 0]
        x0[s, na : na + nb] = rng.normal(0, 0.8, (nb, 2)) + [1.5, 0]
        v0[s, :na] = rng.normal([0.4, 0], 0.1, (na, 2))
        v0[s, na : na + nb] = rng.normal([-0.4, 0], 0.1, (nb, 2))
        alpha[s, :na], alpha[s, na : na + nb] = rng.uniform(0.5, 2, 2)
        lam[s, :na], lam[s, na : na + nb] = rng.uniform(0.05, 0.5, 2)
    beta = rng.uniform(2, 6, S)
    C = rng.uniform(0.8, 1.5, S)
    l = rng.uniform(0.5, 0.9, S)
    return x0, v0, alpha, lam, n_a, n_b, beta, C, l


@pytest.mark.parametrize("pair_loop", ["all", "serial"])
@pytest.mark.parametrize("device", DEVICES)
def test_kernel_matches_numpy_reference_500_steps(device, pair_loop):
    """2 x 20 agents, N_A != N_B, alpha_A != alpha_B: positions agree to float32 tolerance, with
    every ordered pair summed, and with a thread per system applying each pair once (Newton's
    third law; the CPU path, tests/test_serial.py)."""
    if pair_loop == "serial" and device != "cpu":
        pytest.skip("pair_loop 'serial' is the CPU path")
    rng = np.random.default_rng(7)
    pairs = [(20, 20), (20, 13), (9, 20)]
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, pairs, M=40)
    dt, n_steps = 0.01, 500
    result = integrate(
        x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=dt, n_steps=n_steps, save_every=100, device=device,
        pair_loop=pair_loop,
    )  # fmt: skip
    x_ref, v_ref = integrate_reference(x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=dt, n_steps=n_steps)
    mask = agent_mask(n_a, n_b, 40)
    assert alpha[1, 0] != alpha[1, 20] and n_a[1] != n_b[1]
    # the agents really moved (the comparison is not of a trivially static state)
    assert np.abs(x_ref - x0)[mask].max() > 1.0
    np.testing.assert_allclose(result.x[mask], x_ref[mask], atol=2e-4, rtol=0)
    np.testing.assert_allclose(result.v[mask], v_ref[mask], atol=2e-4, rtol=0)
    assert not result.diverged.any()


def lattice_state(rng, S=2, rows=3, cols=4, jitter=0.1, speed=0.1):
    """Agents near a square lattice at the Morse equilibrium spacing: smooth, encounter-free dynamics."""
    grid = np.stack(np.meshgrid(np.arange(cols), np.arange(rows)), -1).reshape(-1, 2) * 1.2
    M = rows * cols
    x0 = (grid[None] + rng.normal(0, jitter, (S, M, 2))).astype(np.float32)
    v0 = rng.normal(0, speed, (S, M, 2)).astype(np.float32)
    return x0, v0, M


@pytest.mark.parametrize("device", DEVICES)
def test_rk4_global_error_is_fourth_order(device):
    """Error against a converged reference falls as dt^4 (slope of log error vs log dt).

    System 0 is one agent's self-propulsion transient (no coupling); system 1 a bound, rotating
    two-agent Morse pair with self-propulsion. Both stay smooth (no close encounters), so the
    asymptotic order shows at dt = 0.4 ... 0.1, above float32 round-off.
    """
    x0 = np.array([[[0, 0], [50, 0]], [[0, 0], [1.8, 0.3]]], np.float32)
    v0 = np.array([[[0.05, 0.02], [0, -0.1]], [[0.0, 0.3], [0.1, -0.3]]], np.float32)
    alpha = np.array([[3.0, 3.0], [1.5, 1.5]])
    lam = np.array([[0.0, 0.0], [6.0, 6.0]])
    args = (alpha, lam, np.ones(2), np.ones(2), np.array([15.0, 6.0]), np.full(2, C_PAPER), np.full(2, L_PAPER))
    T = 10.0
    x_exact, _ = integrate_reference(x0, v0, *args, dt=T / 10000, n_steps=10000)
    dts = np.array([0.4, 0.2, 0.1])
    errors = []
    for dt in dts:
        n = int(round(T / dt))
        r = integrate(x0, v0, *args, dt=float(dt), n_steps=n, save_every=n, device=device)
        x_same_dt, _ = integrate_reference(x0, v0, *args, dt=float(dt), n_steps=n)
        # the kernel takes the same discrete steps as the reference RK4 (not just any 4th-order
        # scheme), up to float32 round-off accumulated over n steps: 1.9e-6 on CPU and 2.2e-6 on
        # an H100 at dt = 0.1 (|x| ~ 3, i.e. ~8 ulp), while the scheme's own error there is 4e-6 to
        # 5e-3 (dt = 0.1 ... 0.4)
        np.testing.assert_allclose(r.x, x_same_dt, atol=2e-6, rtol=1e-6)
        errors.append(np.abs(r.x - x_exact).max(axis=(1, 2)))
    errors = np.array(errors)
    for s in range(2):
        slope = np.polyfit(np.log(dts), np.log(errors[:, s]), 1)[0]
        assert 3.6 < slope < 5.0, (s, errors[:, s], slope)


@pytest.mark.parametrize("device", DEVICES)
def test_momentum_conserved_and_energy_drift_at_integrator_order(device):
    """alpha = beta = 0: total momentum is conserved; energy drifts as dt^4 (or faster)."""
    rng = np.random.default_rng(2)
    x0, v0, M = lattice_state(rng)
    S, na = 2, 6
    n_a, n_b = np.full(S, na), np.full(S, M - na)
    alpha = np.zeros((S, M))
    lam = np.full((S, M), 1.0)
    C, l = np.full(S, C_PAPER), np.full(S, L_PAPER)
    mask = agent_mask(n_a, n_b, M)
    E0 = total_energy(x0.astype(float), v0.astype(float), lam, mask, C, l)
    p0 = v0.astype(float).sum(1)
    T = 8.0
    drift = []
    for dt in (0.4, 0.2):
        n = int(round(T / dt))
        every = int(round(0.8 / dt))
        r = integrate(
            x0, v0, alpha, lam, n_a, n_b, np.zeros(S), C, l,
            dt=dt, n_steps=n, save_every=every, snapshot_systems=(0, 1), device=device,
        )  # fmt: skip
        K = r.snapshot_x.shape[1]
        rep = lambda a, K=K: np.repeat(a, K, axis=0)  # noqa: E731
        E = total_energy(
            r.snapshot_x.reshape(-1, M, 2).astype(float), r.snapshot_v.reshape(-1, M, 2).astype(float),
            rep(lam), rep(mask), rep(C), rep(l),
        ).reshape(S, K)  # fmt: skip
        drift.append(np.abs(E - E0[:, None]).max())
        # momentum from the kernel's own per-swarm mean velocities at every save point
        f = r.features
        p = na * f[..., [INDEX["vel_a_x"], INDEX["vel_a_y"]]] + (M - na) * f[..., [INDEX["vel_b_x"], INDEX["vel_b_y"]]]
        np.testing.assert_allclose(p, np.broadcast_to(p0[:, None], p.shape), atol=5e-5)
    order = np.log2(drift[0] / drift[1])
    assert drift[1] > 1e-6  # above float32 round-off, so the ratio measures truncation
    assert order > 3.5, (drift, order)


@pytest.mark.parametrize("device", DEVICES)
def test_isolated_flock_keeps_speed_and_polarization(device):
    """Swarms far apart: each relaxed flock translates at sqrt(alpha/beta) with P = 1."""
    alpha = np.array([1.0, 2.0])
    batch = CollisionBatch(
        n_a=12, n_b=7, alpha_a=alpha, alpha_b=alpha, lam_a=0.3, lam_b=0.3, beta=5.0, C=C_PAPER, l=L_PAPER,
        theta=np.pi / 2, D=200.0, seed=[3, 4], T=60.0, dt=0.05, save_interval=5.0, device=device,
    )  # fmt: skip
    r = simulate(batch)
    v = np.sqrt(alpha / 5.0)
    np.testing.assert_allclose(r.feature("mean_speed"), np.broadcast_to(v[:, None], (2, r.times.size)), rtol=1e-4)
    # the relaxed flock's small residual force leaves internal motions of order 1e-4 v
    np.testing.assert_allclose(r.feature("max_speed"), np.broadcast_to(v[:, None], (2, r.times.size)), rtol=2e-3)
    for name in ("polarization_a", "polarization_b"):
        np.testing.assert_allclose(r.feature(name), 1.0, atol=1e-5)
    # the flock is relaxed (tiny residual force) and its centre moves at v: com_a_x(t) = -D/2 + v t
    assert r.relax_residual.max() < RELAX_TOLERANCE
    np.testing.assert_allclose(r.feature("com_a_x"), -100.0 + v[:, None] * r.times, atol=2e-3)


@pytest.mark.parametrize("device", DEVICES)
def test_kernel_features_equal_numpy_definitions_on_its_snapshots(device):
    batch = CollisionBatch(
        n_a=10, n_b=8, alpha_a=[1.0, 1.0, 2.0], alpha_b=[1.0, 0.5, 1.0], lam_a=[0.2, 2.0, 6.0], lam_b=[0.2, 2.0, 3.0],
        beta=5.0, C=C_PAPER, l=L_PAPER, theta=[0.0, 0.3, 1.0], D=12.0, seed=[1, 2, 3], T=40.0, dt=0.04,
        save_interval=2.0, snapshot_systems=(0, 1, 2), snapshot_interval=2.0, device=device,
    )  # fmt: skip
    r = simulate(batch)
    expected = feature_record(r.snapshot_x, r.snapshot_v, swarm_labels(10, 8))
    got = r.features.astype(np.float64)
    assert expected.shape == got.shape
    scale = np.maximum(np.abs(expected), 1.0)
    np.testing.assert_array_less(np.abs(got - expected) / scale, 2e-5)
    # the features cover a real collision: the swarms came within one unit of each other
    assert r.feature("separation").min() < 3.0


def collision_batch(lam, theta=0.1, seed=1, device="cpu", **kw):
    """A small N = 8 + 8 collision batch; keyword arguments override any field."""
    base = dict(
        n_a=8, n_b=8, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=C_PAPER, l=L_PAPER, theta=theta,
        D=10.0, seed=seed, T=20.0, dt=0.05, save_interval=1.0, device=device,
    )  # fmt: skip
    base.update(kw)
    return CollisionBatch(**base)


@pytest.mark.parametrize("device", DEVICES)
def test_systems_in_a_batch_are_independent(device):
    """A system's result is bit-identical whatever the other systems are and wherever it sits."""
    rng = np.random.default_rng(3)
    lam = rng.uniform(0.1, 3.0, 6)
    theta = rng.uniform(0, 1, 6)
    seed = np.arange(6) + 100
    full = simulate(collision_batch(lam, theta, seed, device))
    perm = rng.permutation(6)
    shuffled = simulate(collision_batch(lam[perm], theta[perm], seed[perm], device))
    np.testing.assert_array_equal(shuffled.features, full.features[perm])
    # replace the other systems by different ones: system 0 is unchanged
    other = simulate(
        collision_batch(np.r_[lam[0], lam[1:] * 2], np.r_[theta[0], -theta[1:]], np.r_[seed[0], seed[1:] + 7], device)
    )
    np.testing.assert_array_equal(other.features[0], full.features[0])
    assert not np.array_equal(other.features[1], full.features[1])


@pytest.mark.parametrize("device", DEVICES)
def test_diverging_system_is_flagged_and_leaves_the_others_alone(device):
    lam = np.array([0.5, 1e5, 0.5])  # the middle system is far too stiff for dt
    batch = collision_batch(lam, [0.1, 0.1, 0.2], [1, 2, 3], device)
    r = simulate(batch)
    assert r.diverged.tolist() == [False, True, False]
    alone = simulate(collision_batch(lam[[0, 2]], [0.1, 0.2], [1, 3], device))
    np.testing.assert_array_equal(r.features[[0, 2]], alone.features)
    # a huge dt makes every system diverge; the run still completes and says so
    huge = simulate(collision_batch(lam[[0, 2]], [0.1, 0.2], [1, 3], device, dt=5.0, save_interval=5.0))
    assert huge.diverged.all()
    assert np.all(huge.feature("finite")[:, -1] == 0.0)


@pytest.mark.parametrize(
    "change, field",
    [
        ({"n_a": -3}, "n_a"),
        ({"n_b": 0}, "n_b"),
        ({"n_a": 2.5}, "n_a"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"lam_a": float("nan")}, "lam_a"),
        ({"C": float("inf")}, "C"),
        ({"beta": 0.0}, "beta"),
        ({"T": 20.5}, "T"),
        ({"save_interval": 3.0}, "T"),
        ({"save_interval": 0.07}, "save_interval"),
        ({"device": "tpu"}, "device"),
        ({"theta": [0.1, 0.2]}, "disagree"),
        ({"snapshot_systems": (5,)}, "snapshot_systems"),
    ],
)
def test_bad_parameters_raise_naming_the_parameter(change, field):
    with pytest.raises(ValueError, match=field):
        collision_batch([0.1, 0.2, 0.3], **{"theta": 0.1, "seed": [1, 2, 3], "device": "cpu", **change})


def test_unknown_device_is_refused_by_the_engine():
    with pytest.raises(ValueError, match="device"):
        simulate(collision_batch(0.1, device="cuda:7"))
