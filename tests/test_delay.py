"""Delay and noise (docs/delay-noise.md): the delayed/noisy kernel against independent references.

- the method-of-steps NumPy reference (same Hermite interpolation) at tau = 0.5 and 2, both scopes;
- tau = 0, D = 0 systems run in today's kernel, bit for bit, even beside delayed ones;
- the kernel's feature record equals the NumPy definitions on its snapshots;
- noise: a rerun gives the same bits; one self-propelled agent's speed variance is D/(2 alpha)
  and its heading diffuses with D_theta = D/v0^2, each within its statistical error;
- the history budget splits a batch (same results) or refuses it with the bytes it needs.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import device_params, warp_devices
from test_engine import C_PAPER, L_PAPER, random_systems

from sweepengine.engine import integrate, simulate
from sweepengine.features import feature_record, swarm_labels
from sweepengine.kernels.reference import agent_mask, integrate_reference
from sweepengine.kernels.reference_delay import integrate_delayed_reference
from sweepengine.specs import CollisionBatch

DEVICES = device_params()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("scope", ["all", "inter"])
@pytest.mark.parametrize("tau", [0.5, 2.0, 0.505])
def test_delay_kernel_matches_method_of_steps_reference_500_steps(device, scope, tau):
    """2 x 20 agents, unequal swarms: positions and velocities agree to float32 round-off.

    tau = 0.505 is not a whole number of steps (the stage times fall between stored states).
    """
    rng = np.random.default_rng(7)
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, [(20, 20), (20, 13), (9, 20)], M=40)
    dt, n = 0.01, 500
    r = integrate(
        x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=dt, n_steps=n, save_every=100, tau=tau, delay_scope=scope,
        device=device,
    )  # fmt: skip
    x_ref, v_ref = integrate_delayed_reference(
        x0, v0, alpha, lam, n_a, n_b, beta, C, l, tau=tau, dt=dt, n_steps=n, delay_scope=scope
    )
    mask = agent_mask(n_a, n_b, 40)
    # float32 round-off over 500 steps: ~1e-5 seen on CPU (the undelayed kernel's test allows 2e-4)
    np.testing.assert_allclose(r.x[mask], x_ref[mask], atol=1e-4, rtol=0)
    np.testing.assert_allclose(r.v[mask], v_ref[mask], atol=1e-4, rtol=0)
    # the delay matters: the undelayed solution is far outside that tolerance
    x_plain, _ = integrate_reference(x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=dt, n_steps=n)
    assert np.abs(x_plain - x_ref)[mask].max() > 100 * 1e-4
    assert not r.diverged.any()


def test_reference_without_delay_is_the_plain_reference():
    """tau = 0 in the delayed reference reduces to the undelayed RK4 reference (a check of the checker)."""
    rng = np.random.default_rng(3)
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, [(6, 5), (4, 7)], M=11)
    x_d, v_d = integrate_delayed_reference(x0, v0, alpha, lam, n_a, n_b, beta, C, l, tau=0.0, dt=0.02, n_steps=50)
    x_p, v_p = integrate_reference(x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=0.02, n_steps=50)
    np.testing.assert_allclose(x_d, x_p, atol=1e-12)
    np.testing.assert_allclose(v_d, v_p, atol=1e-12)


@pytest.mark.parametrize("device", DEVICES)
def test_zero_delay_and_noise_are_bit_identical_to_todays_kernel(device):
    """Systems with tau = 0 and D = 0 give the undelayed kernel's bits, even batched with delayed ones."""
    rng = np.random.default_rng(11)
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, [(8, 8), (8, 5), (6, 8), (8, 8)], M=16)
    common = dict(dt=0.02, n_steps=200, save_every=20, snapshot_systems=(0, 1, 3), device=device)
    plain = integrate(x0, v0, alpha, lam, n_a, n_b, beta, C, l, **common)
    mixed = integrate(
        x0, v0, alpha, lam, n_a, n_b, beta, C, l, tau=[0.0, 0.5, 0.0, 0.0], noise=[0.0, 0.0, 0.01, 0.0], **common
    )
    for k in (0, 3):
        np.testing.assert_array_equal(mixed.features[k], plain.features[k])
        np.testing.assert_array_equal(mixed.x[k], plain.x[k])
        np.testing.assert_array_equal(mixed.v[k], plain.v[k])
    np.testing.assert_array_equal(mixed.snapshot_x[[0, 2]], plain.snapshot_x[[0, 2]])
    # the delayed and the noisy system really differ from their undelayed, noiseless runs
    for k in (1, 2):
        assert np.abs(mixed.x[k] - plain.x[k]).max() > 1e-3
    assert np.abs(mixed.snapshot_x[1] - plain.snapshot_x[1]).max() > 1e-3


@pytest.mark.parametrize("device", DEVICES)
def test_delay_kernel_features_equal_numpy_definitions_on_its_snapshots(device):
    batch = CollisionBatch(
        n_a=10, n_b=8, alpha_a=1.0, alpha_b=[1.0, 0.5, 1.0], lam_a=[0.2, 2.0, 6.0], lam_b=[0.2, 2.0, 3.0],
        beta=5.0, C=C_PAPER, l=L_PAPER, theta=[0.0, 0.3, 1.0], D=12.0, seed=[1, 2, 3], T=40.0, dt=0.04,
        save_interval=2.0, snapshot_systems=(0, 1, 2), snapshot_interval=2.0, device=device,
        tau=[0.4, 1.0, 0.0], noise=[0.0, 0.001, 0.002], delay_scope="inter",
    )  # fmt: skip
    r = simulate(batch)
    expected = feature_record(r.snapshot_x, r.snapshot_v, swarm_labels(10, 8))
    scale = np.maximum(np.abs(expected), 1.0)
    np.testing.assert_array_less(np.abs(r.features.astype(np.float64) - expected) / scale, 2e-5)
    assert r.feature("separation").min() < 3.0


@pytest.mark.parametrize("order", ["all first", "inter first"])
def test_every_delay_variant_reads_its_feature_tiles_from_shared_memory(order):
    """Whichever variant is built first, no variant's source declares a register tile.

    Warp 1.19 builds a generic @wp.func once per signature (tile storage not part of it), and only
    that first build moved the caller's tiles to shared memory: the delay variant built second kept
    register tiles for the feature record, whose extraction costs three block barriers each (on CPU
    ~0.55 s per launch at M = 200, S = 16). ``record_features`` now builds its own tiles.
    """
    import warp as wp

    from sweepengine.kernels.delay import delay_kernel

    warp_devices()
    keys = [(f, i) for i in (False, True) for f in (False, True)]
    for fast, inter in keys if order == "all first" else keys[::-1]:
        module = delay_kernel(fast, inter).module
        source = module._run_codegen(module.resolve_options(wp.config, block_dim=40), True)[0]
        assert "tile_shared_t" in source
        assert "tile_register_t" not in source, f"fast_math={fast} inter={inter}: a register tile ({order})"


def lone_agents(S: int, alpha: float, beta: float):
    """S systems of two uncoupled agents (lam = 0) at the self-propelled speed, heading along x."""
    u0 = np.sqrt(alpha / beta)
    x0 = np.zeros((S, 2, 2), np.float32)
    x0[:, 1, 1] = 100.0
    v0 = np.zeros((S, 2, 2), np.float32)
    v0[..., 0] = u0
    return x0, v0, np.full((S, 2), alpha), np.zeros((S, 2)), 1, 1, beta, C_PAPER, L_PAPER


@pytest.mark.parametrize("device", DEVICES)
def test_noise_rerun_is_bit_identical_and_seeds_matter(device):
    args = lone_agents(64, 1.0, 1.0)
    kw = dict(dt=0.01, n_steps=300, save_every=100, noise=0.05, noise_seed=np.arange(64, dtype=np.int32) * 7 + 1)
    a = integrate(*args, **kw, device=device)
    b = integrate(*args, **kw, device=device)
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.v, b.v)
    c = integrate(*args, **{**kw, "noise_seed": kw["noise_seed"] + 1}, device=device)
    assert np.abs(c.v - a.v).min() > 0
    # the two agents of a system, and different systems, get different streams
    assert np.abs(a.v[:, 0] - a.v[:, 1]).min() > 0
    assert np.unique(a.v[:, 0, 1]).size == 64


@pytest.mark.parametrize("device", DEVICES)
def test_lone_agent_speed_variance_and_heading_diffusion_match_linear_theory(device):
    """One self-propelled agent with acceleration noise D (docs/delay-noise.md §3).

    Speed u = v0 + du, v0 = sqrt(alpha/beta): linearised du' = -2 alpha du + xi_par, so
    Var u -> D / (2 alpha). Heading: theta' = xi_perp / v0, so Var[theta(T) - theta(0)] = 2 D_theta T
    with D_theta = D / v0^2. 10^4 independent agents; each estimate within 3 standard errors (1.4 %).
    Corrections neglected here: O(alpha dt) = 0.5 % from the time step and O(D beta / alpha^2) = 0.7 %
    from the nonlinearity (docs/delay-noise.md §3); T = 3 is 12 speed-relaxation times 1/(4 alpha).
    """
    S, alpha, beta, D = 5_000, 1.0, 2.0, 0.002
    dt, T = 0.0025, 3.0
    n = int(round(T / dt))
    r = integrate(*lone_agents(S, alpha, beta), dt=dt, n_steps=n, save_every=40, noise=D, device=device)
    assert not r.diverged.any()
    vel = np.stack([r.features[..., 4:6], r.features[..., 6:8]], axis=1).astype(np.float64)  # [S, 2, K, 2]
    vel = vel.reshape(2 * S, -1, 2)
    v0 = np.sqrt(alpha / beta)
    u = np.linalg.norm(vel[:, -1], axis=-1)
    var_u, n_agents = u.var(ddof=1), u.size
    se_u = var_u * np.sqrt(2.0 / (n_agents - 1))
    predicted_u = D / (2 * alpha)
    assert abs(var_u - predicted_u) < 3 * se_u, (var_u, predicted_u, se_u)
    theta = np.unwrap(np.arctan2(vel[..., 1], vel[..., 0]), axis=1)
    dtheta = theta[:, -1] - theta[:, 0]
    var_t = dtheta.var(ddof=1)
    se_t = var_t * np.sqrt(2.0 / (n_agents - 1))
    predicted_t = 2 * (D / v0**2) * T
    assert abs(var_t - predicted_t) < 3 * se_t, (var_t, predicted_t, se_t)
    assert abs(dtheta.mean()) < 3 * np.sqrt(var_t / n_agents)
    print(f"Var u = {var_u:.6g} +- {se_u:.2g} (D/2alpha = {predicted_u:.6g}); "
          f"Var dtheta = {var_t:.6g} +- {se_t:.2g} (2 D T / v0^2 = {predicted_t:.6g})")  # fmt: skip


@pytest.mark.parametrize("device", DEVICES)
def test_history_budget_splits_the_batch_with_identical_results(device):
    rng = np.random.default_rng(5)
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, [(5, 5)] * 6, M=10)
    tau = np.array([0.5, 1.0, 0.2, 0.0, 2.0, 0.5])
    kw = dict(dt=0.05, n_steps=60, save_every=20, tau=tau, delay_scope="all", device=device)
    whole = integrate(x0, v0, alpha, lam, n_a, n_b, beta, C, l, **kw)
    # one system at tau = 2: (40 + 1) entries x 10 agents x 16 bytes = 6560 bytes
    split = integrate(x0, v0, alpha, lam, n_a, n_b, beta, C, l, history_budget=7000, **kw)
    np.testing.assert_array_equal(split.features, whole.features)
    with pytest.raises(ValueError, match="needs 6560 bytes"):
        integrate(x0, v0, alpha, lam, n_a, n_b, beta, C, l, history_budget=6000, **kw)


@pytest.mark.parametrize(
    "kw, problem",
    [
        (dict(tau=-0.1), "tau must be >= 0"),
        (dict(tau=0.01), "tau=0.01 is below dt"),
        (dict(noise=-1e-3), "noise must be >= 0"),
        (dict(delay_scope="intra"), "delay_scope='intra' is not one of all, inter"),
    ],
)
def test_collision_batch_refuses_bad_delay_and_noise(kw, problem):
    base = dict(
        n_a=4, n_b=4, alpha_a=1.0, alpha_b=1.0, lam_a=1.0, lam_b=1.0, beta=5.0, C=C_PAPER, l=L_PAPER, theta=0.0,
        D=10.0, seed=1, T=1.0, dt=0.05, save_interval=0.5,
    )  # fmt: skip
    with pytest.raises(ValueError, match=problem.replace("(", r"\(")):
        CollisionBatch(**base, **kw)


@pytest.mark.warp_cpu
def test_campaign_with_tau_and_noise_axes_stores_them_and_reruns_bit_identically(tmp_path):
    from pathlib import Path

    from sweepengine.cli import main
    from sweepengine.store import open_campaign

    tiny = (Path(__file__).parent / "data" / "campaigns" / "tiny.toml").read_text()
    text = tiny.replace("N = 5", "N = 5\ntau = [0.0, 1.0]\nnoise = [0.0, 0.01]").replace(
        "lam = [0.3, 2.0, 6.0]", "lam = 2.0"
    )
    path = tmp_path / "delay.toml"
    path.write_text(text.replace("relax_iterations = 500", 'relax_iterations = 500\ndelay_scope = "inter"'))
    stores = [tmp_path / "a.zarr", tmp_path / "b.zarr"]
    for store in stores:
        assert main(["run", str(path), "--store", str(store), "--no-progress"]) == 0
    a, b = (open_campaign(s) for s in stores)
    assert a["final"].dims[:-1] == ("theta", "lam", "C", "l", "alpha", "N", "tau", "noise", "seed")
    assert a["tau"].values.tolist() == [0.0, 1.0] and a["noise"].values.tolist() == [0.0, 0.01]
    assert a.attrs["fixed"]["delay_scope"] == "inter"
    final = a["final"].values
    assert np.isfinite(final).all() and not a["diverged"].values.any()
    np.testing.assert_array_equal(final, b["final"].values)  # same campaign, same cells: same bits
    # paired axes: a replica has one seed (flock shapes, noise stream) at every tau and noise level
    seeds = a["cell_seed"].values
    assert (seeds == seeds[..., :1, :1, :]).all() and np.unique(seeds).size == seeds.size // 4
    # delay and noise change the outcome of otherwise identical runs
    plain = a["final"].sel(tau=0.0, noise=0.0).values
    assert np.abs(a["final"].sel(tau=1.0, noise=0.0).values - plain).max() > 1e-3
    assert np.abs(a["final"].sel(tau=0.0, noise=0.01).values - plain).max() > 1e-3


@pytest.mark.warp_cpu
def test_campaign_whose_history_cannot_fit_is_refused_before_anything_runs(tmp_path, capsys):
    from pathlib import Path

    from sweepengine.cli import main

    tiny = (Path(__file__).parent / "data" / "campaigns" / "tiny.toml").read_text()
    path = tmp_path / "huge.toml"
    path.write_text(tiny.replace("N = 5", "N = 5\ntau = [1.0e9]"))
    store = tmp_path / "never.zarr"
    capsys.readouterr()
    assert main(["run", str(path), "--store", str(store), "--no-progress"]) == 2
    err = capsys.readouterr().err
    # (1e9 / 0.05 + 1) steps x 10 agents x 16 bytes
    assert err.count("\n") == 1 and f"needs {(20_000_000_000 + 1) * 10 * 16} bytes of delay history" in err, err
    assert not store.exists()


def rotating_state(tau: float, n: int, lam: float, alpha: float, beta: float, C: float, l: float, guess=(0.3, 2.0)):
    """Radius R and angular frequency w of the delay-induced rotating state (docs/delay-noise.md §5).

    All n agents at one point r(t) = R e^{i w t}, each pulled towards the others' delayed position
    r(t - tau): with d = 2 R |sin(w tau / 2)| and a = lam (n - 1) U'(d) / d, the equation of motion
    gives w^2 = a (1 - cos w tau) (radial) and (alpha - beta R^2 w^2) w = a sin w tau (tangential).
    """
    from scipy.optimize import fsolve

    def residual(p):
        R, w = p
        d = 2 * R * abs(np.sin(w * tau / 2))
        a = lam * (n - 1) * (-(C / l) * np.exp(-d / l) + np.exp(-d)) / d
        return [w * w - a * (1 - np.cos(w * tau)), (alpha - beta * (R * w) ** 2) * w - a * np.sin(w * tau)]

    (R, w), _, ok, _ = fsolve(residual, guess, full_output=True)
    assert ok == 1 and R > 0.05 and w > 0.1
    return R, w


@pytest.mark.parametrize("device", DEVICES)
def test_delay_makes_a_milling_swarms_centre_of_mass_oscillate(device):
    """A ring mill of 20 agents (C = l: a harmonic core, the regime of Szwaykowska et al. 2016).

    tau = 0 and tau = 0.5: the mill keeps a still centre of mass. tau = 2 (above the threshold,
    seen between tau = 1.45 and 1.5 here): the swarm collapses into the rotating state, its
    centre of mass circling with the radius and frequency of the rotating-state equations.
    """
    N, alpha, beta, lam, C, l = 20, 1.0, 5.0, 1.0, 0.75, 0.75
    u0 = np.sqrt(alpha / beta)
    R0 = u0 / np.sqrt(lam * (1 / l - 1) * (N - 1))  # the harmonic ring's radius
    phi = np.arange(N) * 2 * np.pi / N + 0.01 * np.random.default_rng(0).normal(size=N)
    taus = np.array([0.0, 0.5, 2.0])
    x0 = np.broadcast_to(np.stack([R0 * np.cos(phi), R0 * np.sin(phi)], -1), (3, N, 2))
    v0 = np.broadcast_to(u0 * np.stack([-np.sin(phi), np.cos(phi)], -1), (3, N, 2))
    dt, T, every = 0.02, 200.0, 10
    r = integrate(
        x0, v0, np.full((3, N), alpha), np.full((3, N), lam), N // 2, N // 2, beta, C, l, dt=dt,
        n_steps=int(T / dt), save_every=every, tau=taus, device=device,
    )  # fmt: skip
    f = r.features.astype(np.float64)
    com = 0.5 * (f[..., 0:2] + f[..., 2:4])
    late = com[:, r.times > T - 50]
    centre = late.mean(1, keepdims=True)
    radius = np.sqrt(((late - centre) ** 2).sum(-1))  # distance of the centre of mass from its mean
    amplitude = radius.mean(1)
    assert amplitude[0] < 1e-4 and amplitude[1] < 1e-4, amplitude  # still centre of mass
    assert abs(f[0, -1, 11]) > 0.99 and f[0, -1, 8] < 0.01  # and a mill (|L| = 1, P = 0)
    R, w = rotating_state(2.0, N, lam, alpha, beta, C, l)
    assert abs(amplitude[2] - R) < 1e-3 * R and radius[2].std() < 0.02 * R, (amplitude[2], R, radius[2].std())
    np.testing.assert_allclose(f[2, -1, 13], R * w, rtol=1e-3)  # centre-of-mass speed R w
    print(
        f"tau = 2: centre-of-mass amplitude {amplitude[2]:.6f} (rotating state R = {R:.6f}); "
        f"tau = 0: {amplitude[0]:.1e}, tau = 0.5: {amplitude[1]:.1e}"
    )


def test_split_by_bytes_covers_the_batch_in_order_within_the_budget():
    from sweepengine.engine import split_by_bytes

    rng = np.random.default_rng(9)
    need = rng.integers(0, 1000, 500)
    groups = split_by_bytes(need, 2500)
    np.testing.assert_array_equal(np.concatenate(groups), np.arange(500))
    sums = np.array([need[g].sum() for g in groups])
    assert sums.max() <= 2500
    # greedy: adding the next group's first system would have overflowed the budget
    assert all(s + need[g[0]] > 2500 for s, g in zip(sums[:-1], groups[1:], strict=True))


def warp_normals(seed: np.ndarray, agent: np.ndarray, step: int, cos_first: bool) -> np.ndarray:
    """The kernel's two normal deviates of (system seed, agent, step), recomputed in NumPy.

    Warp's PCG hash (warp/native/rand.h): rand_init(seed, offset) = pcg(seed + pcg(offset)),
    randf = (pcg(state) >> 8) / 2^24, randn = sqrt(-2 log(u1 + 5.96e-8)) cos(2 pi u2). C++ leaves the
    order of the two randf calls inside randn unspecified, so both orders are offered.
    """
    m = np.uint64(0xFFFFFFFF)

    def pcg(state):
        b = (state * np.uint64(747796405) + np.uint64(2891336453)) & m
        c = (((b >> ((b >> np.uint64(28)) + np.uint64(4))) ^ b) * np.uint64(277803737)) & m
        return (c >> np.uint64(22)) ^ c

    def rand_init(s, offset):
        return pcg((np.asarray(s).astype(np.int64).astype(np.uint64) & m) + pcg(np.asarray(offset, np.uint64))) & m

    state = rand_init(rand_init(seed, agent), np.full(np.shape(agent), step))
    out = []
    for _ in range(2):
        draws = []
        for _ in range(2):
            state = pcg(state)
            draws.append((state >> np.uint64(8)).astype(np.float64) / 16777216.0)
        u_log, u_cos = (draws[1], draws[0]) if cos_first else (draws[0], draws[1])
        out.append(np.sqrt(-2 * np.log(u_log + 5.96e-8)) * np.cos(2 * np.pi * u_cos))
    return np.stack(out, -1)


@pytest.mark.parametrize("device", DEVICES)
def test_noise_is_the_documented_increment_after_the_rk4_step(device):
    """Kernel = NumPy reference fed with v += sqrt(2 D dt) N(0, 1) from the same counter-based draws."""
    S, n_steps, dt, D = 6, 200, 0.01, 0.05
    args = lone_agents(S, 1.0, 1.0)
    seeds = (np.arange(S, dtype=np.int64) * 7919 - 123456).astype(np.int32)
    r = integrate(*args, dt=dt, n_steps=n_steps, save_every=n_steps, noise=D, noise_seed=seeds, device=device)
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = args
    agents = np.broadcast_to(np.arange(2), (S, 2))
    errors = []
    for cos_first in (False, True):
        kicks = np.sqrt(2 * D * dt) * np.stack(
            [warp_normals(seeds[:, None], agents, n, cos_first) for n in range(n_steps)]
        )
        x, v = integrate_delayed_reference(
            x0, v0, alpha, lam, np.full(S, n_a), np.full(S, n_b), np.full(S, beta), C, l, tau=0.0, dt=dt,
            n_steps=n_steps, kicks=kicks,
        )  # fmt: skip
        errors.append(max((np.abs(r.x - x) / (1 + np.abs(x))).max(), np.abs(r.v - v).max()))
    # float32 log/cos and round-off over 200 steps (~6e-7 in v; x reaches 100: relative error)
    assert min(errors) < 5e-6, errors
    assert max(errors) > 1e-3  # the other order is a different stream: the comparison has teeth


@pytest.mark.parametrize("device", DEVICES)
def test_delay_with_noise_matches_the_reference_fed_the_same_increments(device):
    """Coupled swarms, tau = 0.5 (inter) and D = 0.01 together: kernel = reference to round-off."""
    rng = np.random.default_rng(21)
    x0, v0, alpha, lam, n_a, n_b, beta, C, l = random_systems(rng, [(8, 8), (8, 5)], M=16)
    S, n_steps, dt, D = 2, 200, 0.01, 0.01
    seeds = np.array([5, -77], np.int32)
    kw = dict(tau=0.5, noise=D, noise_seed=seeds, delay_scope="inter", device=device)
    r = integrate(x0, v0, alpha, lam, n_a, n_b, beta, C, l, dt=dt, n_steps=n_steps, save_every=n_steps, **kw)
    agents = np.broadcast_to(np.arange(16), (S, 16))
    errors = []
    for cos_first in (False, True):
        kicks = np.sqrt(2 * D * dt) * np.stack(
            [warp_normals(seeds[:, None], agents, n, cos_first) for n in range(n_steps)]
        )
        x, v = integrate_delayed_reference(
            x0, v0, alpha, lam, n_a, n_b, beta, C, l, tau=0.5, dt=dt, n_steps=n_steps, delay_scope="inter",
            kicks=kicks,
        )  # fmt: skip
        mask = agent_mask(n_a, n_b, 16)
        errors.append(max(np.abs(r.x - x)[mask].max(), np.abs(r.v - v)[mask].max()))
    assert min(errors) < 1e-4, errors
    assert max(errors) > 1e-3
