"""Dimensional <-> dimensionless conversion (sweepengine.units): a dimensional run of the NumPy
reference integrator and its dimensionless twin give the same trajectory after rescaling."""

from __future__ import annotations

import numpy as np
import pytest

from sweepengine.kernels.reference import integrate_reference
from sweepengine.units import DimensionalParameters, Scales, invariants, to_dimensional, to_dimensionless


def _two_flocks(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Two small swarms heading at each other (model units), [1, 2n, 2]."""
    xa = rng.normal(scale=0.6, size=(n, 2)) + [-2.5, 0.0]
    xb = rng.normal(scale=0.6, size=(n, 2)) + [2.5, 0.3]
    v = np.concatenate([np.tile([0.45, 0.0], (n, 1)), np.tile([-0.45, 0.0], (n, 1))])
    return np.concatenate([xa, xb])[None], (v + rng.normal(scale=0.05, size=v.shape))[None]


@pytest.mark.parametrize("tau", [None, 0.37])
def test_dimensional_run_matches_dimensionless_twin(tau):
    rng = np.random.default_rng(5)
    n = 6
    p = DimensionalParameters(c_r=2.2, l_r=0.3, c_a=1.7, l_a=0.45, alpha=2.5, beta=9.0, lam=0.8, alpha_b=1.5, lam_b=1.2)
    q, s = to_dimensionless(p, tau)
    # the dimensionless twin starts from the rescaled state
    x_dim, v_dim = _two_flocks(rng, n)
    x_dim, v_dim = x_dim * p.l_a, v_dim * s.velocity  # SI initial state
    alpha_dim = np.array([[p.alpha] * n + [p.alpha_b] * n])
    lam_dim = np.array([[p.lam] * n + [p.lam_b] * n])
    dt_dim, steps = 0.01, 400
    xd, vd = integrate_reference(
        x_dim, v_dim, alpha_dim, lam_dim, [n], [n], p.beta, p.c_r, p.l_r, p.c_a, p.l_a,
        dt=dt_dim, n_steps=steps, save_every=50,
    )  # fmt: skip
    alpha_m = np.array([[q.alpha] * n + [q.alpha_b] * n])
    lam_m = np.array([[q.lam] * n + [q.lam_b] * n])
    xm, vm = integrate_reference(
        s.positions(x_dim), s.velocities(v_dim), alpha_m, lam_m, [n], [n], q.beta, q.C, q.l,
        dt=dt_dim / s.time, n_steps=steps, save_every=50,
    )  # fmt: skip
    moved = np.abs(s.positions(xd[:, -1]) - s.positions(xd[:, 0])).max()
    assert moved > 0.5  # the run is not trivial: agents travelled several tenths of l_a
    np.testing.assert_allclose(s.positions(xd), xm, rtol=0, atol=1e-10)
    np.testing.assert_allclose(s.velocities(vd), vm, rtol=0, atol=1e-10)


def test_wrong_scaling_does_not_match():
    """The check can fail: using tau instead of tau^2 in lam gives a different trajectory."""
    rng = np.random.default_rng(1)
    n = 5
    p = DimensionalParameters(c_r=2.0, l_r=0.35, c_a=1.0, l_a=0.5, alpha=2.0, beta=10.0, lam=3.0)
    q, s = to_dimensionless(p)
    x, v = _two_flocks(rng, n)
    a = np.full((1, 2 * n), p.alpha)
    xd, _ = integrate_reference(x * p.l_a, v * s.velocity, a, np.full((1, 2 * n), p.lam), [n], [n], p.beta,
                                p.c_r, p.l_r, p.c_a, p.l_a, dt=0.01, n_steps=300)  # fmt: skip
    wrong_lam = p.lam * p.c_a * s.time / p.l_a**2
    xm, _ = integrate_reference(x, v, np.full((1, 2 * n), q.alpha), np.full((1, 2 * n), wrong_lam), [n], [n],
                                q.beta, q.C, q.l, dt=0.01 / s.time, n_steps=300)  # fmt: skip
    assert np.abs(s.positions(xd) - xm).max() > 1e-3


def test_paper_values_round_trip_and_invariants():
    p = DimensionalParameters(c_r=1.0, l_r=0.1, c_a=0.9, l_a=0.2, alpha=2.0, beta=25.0, lam=0.4)
    q, s = to_dimensionless(p)
    assert q.alpha == pytest.approx(1.0)  # default tau = 1/a
    assert q.C == pytest.approx(1.0 / 0.9) and q.l == pytest.approx(0.5)
    assert np.sqrt(q.alpha / q.beta) * s.velocity == pytest.approx(np.sqrt(p.alpha / p.beta))  # flock speed
    back = to_dimensional(q, s)
    for name in ("c_r", "l_r", "c_a", "l_a", "alpha", "beta", "lam"):
        assert getattr(back, name) == pytest.approx(getattr(p, name))
    q2, _ = to_dimensionless(p, tau=0.123)
    for key, value in invariants(q).items():
        assert invariants(q2)[key] == pytest.approx(value)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"l_a": 0.0}, "l_a"), ({"beta": -1.0}, "beta"), ({"c_r": float("nan")}, "c_r"), ({"lam": "x"}, "lam")],
)
def test_bad_parameters_name_the_field(kwargs, field):
    base = dict(c_r=1.0, l_r=0.1, c_a=1.0, l_a=0.2, alpha=1.0, beta=5.0, lam=1.0)
    with pytest.raises(ValueError, match=f"^{field} "):
        DimensionalParameters(**{**base, **kwargs})
    with pytest.raises(ValueError, match="^time "):
        Scales(length=1.0, time=0.0)
