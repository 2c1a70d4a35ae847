"""The classifier on constructed states (exact feature records) and on short CPU simulations."""

from __future__ import annotations

import numpy as np
import pytest

from sweepengine.analysis.classify import (
    FLAG_EARLY_BREAKUP,
    FLAG_NO_COLLISION,
    FLAG_UNRELAXED,
    FLAG_UNSTABLE,
    ClassifierThresholds,
    Outcome,
    classify,
    flags,
    outcome_fractions,
)
from sweepengine.features import feature_record, swarm_labels

V = np.sqrt(1 / 5)
TIMES = np.arange(0.0, 200.0 + 1e-9, 1.0)
SWARM = swarm_labels(10, 10)


def _disk(n: int, seed: int, radius: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = radius * np.sqrt(rng.random(n))
    phi = 2 * np.pi * rng.random(n)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], -1)


def translating_flock(t: np.ndarray) -> np.ndarray:
    """Both swarms merged into one rigid flock moving at v along a direction."""
    body = _disk(20, 1)
    u = np.array([np.cos(0.3), np.sin(0.3)])
    x = body[None] + V * t[:, None, None] * u
    v = np.broadcast_to(V * u, x.shape)
    return feature_record(x, v, SWARM)


def rigid_mill(t: np.ndarray, omega: float = 0.3) -> np.ndarray:
    """All agents on a ring rotating rigidly about the origin (swarms interleaved)."""
    phi0 = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    radius = V / omega
    phi = phi0[None] + omega * t[:, None]
    x = radius * np.stack([np.cos(phi), np.sin(phi)], -1)
    v = V * np.stack([-np.sin(phi), np.cos(phi)], -1)
    return feature_record(x, v, SWARM)


def orbiting_disks(t: np.ndarray, d: float = 2.0) -> np.ndarray:
    """Two rigid disks (each internally polarized) orbiting each other at separation d: a mill."""
    omega = 2 * V / d
    c = (d / 2) * np.stack([np.cos(omega * t), np.sin(omega * t)], -1)
    vc = V * np.stack([-np.sin(omega * t), np.cos(omega * t)], -1)
    body = _disk(10, 2, 0.3)
    x = np.concatenate([c[:, None] + body[None], -c[:, None] + body[None]], axis=1)
    v = np.concatenate([np.repeat(vc[:, None], 10, 1), np.repeat(-vc[:, None], 10, 1)], axis=1)
    return feature_record(x, v, SWARM)


def flying_apart(t: np.ndarray, theta: float = 0.0) -> np.ndarray:
    """Two flocks approach head-on (theta = 0: P = 0 throughout!), pass and recede."""
    body = _disk(10, 3)
    u_a = np.array([1.0, 0.0])
    u_b = -np.array([np.cos(theta), np.sin(theta)])
    ca = np.array([-12.5, 0.0]) + V * t[:, None] * u_a
    cb = -12.5 * u_b + V * t[:, None] * u_b
    x = np.concatenate([ca[:, None] + body[None], cb[:, None] + body[None]], axis=1)
    v = np.concatenate([np.broadcast_to(V * u_a, (len(t), 10, 2)), np.broadcast_to(V * u_b, (len(t), 10, 2))], 1)
    return feature_record(x, v, SWARM)


def test_constructed_states_are_classified():
    flock = translating_flock(TIMES)
    mill = rigid_mill(TIMES)
    orbit = orbiting_disks(TIMES)
    apart = flying_apart(TIMES)
    nan_run = flock.copy()
    nan_run[150:, :] = np.nan
    nan_run[150:, -1] = 0.0  # the kernel's finite flag
    series = np.stack([flock, mill, orbit, apart, nan_run])
    codes = classify(series, TIMES)
    assert codes.dtype == np.int8
    assert list(codes) == [Outcome.FLOCK, Outcome.MILL, Outcome.MILL, Outcome.SCATTER, Outcome.DIVERGED]
    # P alone cannot separate a head-on scatter from a mill: both are near 0
    assert apart[-1, 8] < 0.01 and mill[-1, 8] < 0.01


def test_diverged_is_never_classified_otherwise():
    series = np.stack([translating_flock(TIMES), flying_apart(TIMES)])
    series[:, 3, -1] = 0.0  # one early non-finite save point (later records look fine)
    assert np.all(classify(series, TIMES) == Outcome.DIVERGED)
    nan_only = translating_flock(TIMES)
    nan_only[-1, 12] = np.nan  # NaN in the window without the flag
    assert classify(nan_only, TIMES) == Outcome.DIVERGED


def test_batch_shape_and_thresholds():
    series = np.stack([np.stack([translating_flock(TIMES), rigid_mill(TIMES)])] * 3)  # [3, 2, K, F]
    codes = classify(series, TIMES)
    assert codes.shape == (3, 2)
    assert np.all(codes[:, 0] == Outcome.FLOCK) and np.all(codes[:, 1] == Outcome.MILL)
    frac = outcome_fractions(codes, axis=0)
    np.testing.assert_allclose(frac[0], [0, 0, 1, 0, 0, 0])
    np.testing.assert_allclose(frac[1], [0, 1, 0, 0, 0, 0])
    # a flock threshold above 1 is rejected, a strict one turns the flock into a "mill"
    with pytest.raises(ValueError, match="flock_polarization"):
        ClassifierThresholds(flock_polarization=1.5)
    # with an unreachable flock threshold a translating flock is bound but never a mill (it drifts at v)
    assert classify(translating_flock(TIMES), TIMES, ClassifierThresholds(flock_polarization=1.0)) == Outcome.BOUND
    with pytest.raises(ValueError, match="times"):
        classify(series, TIMES[:-1])


def test_flags_early_breakup_and_no_collision():
    apart = flying_apart(TIMES)
    assert flags(apart, TIMES) == 0
    broken = apart.copy()
    broken[5:10, 9] = 0.2  # swarm A's polarization collapses during the approach
    assert flags(broken, TIMES) & FLAG_EARLY_BREAKUP
    passing = flying_apart(TIMES, theta=np.pi / 2)  # perpendicular paths, never close
    far = passing.copy()
    far[:, 12] += 10.0
    assert flags(far, TIMES) & FLAG_NO_COLLISION


def test_short_simulations_low_lam_scatters_high_lam_mills_or_flocks():
    """N = 10 per swarm: lam = 0.05 scatters (theory lam_min ~ 0.5). At lam = 3 and 20 an N = 10
    collision ends as a mill or a flock depending on the seed -- and on float rounding: the outcome
    is chaotic there (docs/physics.md §3), so no seed is pinned to an outcome. Instead every
    high-lam run whose late features are unambiguous (bound, and P < 0.5 or P > 0.95) must get the
    label those features say, and both outcomes must occur among them."""
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    lam = np.array([0.05] * 2 + [3.0] * 4 + [20.0] * 3)
    batch = CollisionBatch(
        n_a=10, n_b=10, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75,
        theta=np.array([0.1] * 6 + [2.0] * 3), D=25.0, seed=np.array([1, 2, 1, 2, 3, 4, 1, 2, 3]),
        T=150.0, dt=0.05, save_interval=1.0,
    )  # fmt: skip
    res = simulate(batch)
    codes = classify(res.features, res.times)
    late = res.features[:, -40:]
    sep_max, sep_min, pol = late[..., 12].max(-1), late[..., 12].min(-1), late[..., 8].mean(-1)
    assert list(codes[:2]) == [Outcome.SCATTER] * 2 and np.all(sep_min[:2] > 50)
    bound = sep_max < 3
    by_facts = np.where(bound & (pol < 0.5), Outcome.MILL, np.where(bound & (pol > 0.95), Outcome.FLOCK, -1))
    sure = by_facts[2:] >= 0
    assert np.array_equal(codes[2:][sure], by_facts[2:][sure])
    assert np.sum(by_facts[2:] == Outcome.MILL) >= 2 and np.sum(by_facts[2:] == Outcome.FLOCK) >= 1
    assert np.all(flags(res.features, res.times) & FLAG_EARLY_BREAKUP == 0)


def escaping_orbit(t: np.ndarray, t_escape: float, d: float = 2.5, drift: float = 0.0) -> np.ndarray:
    """Two rigid disks orbit each other at separation d (a settled mill) until t_escape, then each flies
    off along its tangent at the flock speed v; ``drift`` moves the whole pair at drift x v along x."""
    omega = 2 * V / d
    phase = omega * np.minimum(t, t_escape)
    after = np.maximum(t - t_escape, 0.0)[:, None]
    e = np.stack([np.cos(phase), np.sin(phase)], -1)
    tangent = np.stack([-np.sin(phase), np.cos(phase)], -1)
    shift = drift * V * t[:, None] * np.array([1.0, 0.0])
    c = (d / 2) * e + V * after * tangent + shift
    c_b = -(d / 2) * e - V * after * tangent + shift
    body = _disk(10, 2, 0.3)
    x = np.concatenate([c[:, None] + body[None], c_b[:, None] + body[None]], axis=1)
    u = np.repeat((V * tangent + drift * V * np.array([1.0, 0.0]))[:, None], 10, 1)
    u_b = np.repeat((-V * tangent + drift * V * np.array([1.0, 0.0]))[:, None], 10, 1)
    return feature_record(x, np.concatenate([u, u_b], axis=1), SWARM)


def test_orbit_that_escapes_at_096_T_is_not_a_mill():
    """The issue's case: an orbit that escapes late in the run (t = 0.96 T). The same orbit without the
    escape is a mill (control); with it, it is not, and the window halves disagree (FLAG_UNSTABLE)."""
    T = TIMES[-1]
    radius = np.array([0.8, 0.8])  # the disks' size sets the bound 2 (R_A + R_B) = 3.2 > d = 2.5
    settled = escaping_orbit(TIMES, t_escape=10 * T)
    assert classify(settled, TIMES, flock_radius=radius) == Outcome.MILL
    assert flags(settled, TIMES, flock_radius=radius) & FLAG_UNSTABLE == 0
    for frac in (0.96, 0.9, 0.85):
        late = escaping_orbit(TIMES, t_escape=frac * T)
        code = classify(late, TIMES, flock_radius=radius)
        assert code != Outcome.MILL, frac
        assert code in (Outcome.SCATTER, Outcome.BOUND)
        assert flags(late, TIMES, flock_radius=radius) & FLAG_UNSTABLE, frac


def test_bound_but_unsettled_states_are_not_mills():
    radius = np.array([0.8, 0.8])
    # still orbiting at a separation well beyond the merged bound
    wide = escaping_orbit(TIMES, t_escape=10 * TIMES[-1], d=6.0)
    assert classify(wide, TIMES, flock_radius=radius) == Outcome.BOUND
    # a merged orbit whose centre drifts at half the flock speed
    drifting = escaping_orbit(TIMES, t_escape=10 * TIMES[-1], drift=0.5)
    assert classify(drifting, TIMES, flock_radius=radius) == Outcome.BOUND
    # an unconverged flock is left out whatever its dynamics, and flagged
    orbit = orbiting_disks(TIMES)
    residual = np.array([2e-2, 1e-5])
    assert classify(orbit, TIMES, relax_residual=residual) == Outcome.UNRELAXED
    assert flags(orbit, TIMES, relax_residual=residual) & FLAG_UNRELAXED
    assert classify(orbit, TIMES, relax_residual=np.array([1e-4, 1e-4])) == Outcome.MILL


def test_real_cell_outcomes_do_not_depend_on_the_run_length():
    """One engine cell family (N = 10, theta = 0.1, lam across scatter / mill / flock, 3 replicas) run
    at T = 150 and 2T = 300: every replica unambiguous at T (clean outcome, halves agree, flocks
    relaxed) keeps its outcome at 2T."""
    from sweepengine.analysis.classify import unambiguous
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    lam = np.repeat([0.1, 0.8, 1.5, 3.0, 20.0], 3)
    seed = np.tile([1, 2, 3], 5)

    def run(T: float):
        r = simulate(CollisionBatch(
            n_a=10, n_b=10, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75,
            theta=0.1, D=25.0, seed=seed, T=T, dt=0.05, save_interval=1.0,
        ))  # fmt: skip
        kw = dict(flock_radius=r.flock_radius, relax_residual=r.relax_residual)
        return classify(r.features, r.times, **kw), flags(r.features, r.times, **kw)

    short, short_flags = run(150.0)
    long, long_flags = run(300.0)
    sure = unambiguous(short, short_flags)
    assert sure.sum() >= 8  # most replicas are unambiguous: the test is not vacuous
    np.testing.assert_array_equal(long[sure], short[sure])
    assert {Outcome.SCATTER, Outcome.MILL} <= set(short[sure].tolist())
