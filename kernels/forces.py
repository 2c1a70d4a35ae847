"""The physics terms of every integrator, as Warp functions: self-propulsion, the Morse pair force
(accurate, fast-math and its parts), and the RK4 stage coefficients (docs/physics.md §1).

One place per physical term: kernels/collide.py, kernels/delay.py, kernels/relax.py,
kernels/serial.py and kernels/baselines.py all take them from here.
"""

from __future__ import annotations

import warp as wp

#: log2(e): e^{-x} = 2^{-x log2 e} in the fast builds
LOG2E = 1.4426950408889634


@wp.func
def self_propulsion(v: wp.vec2, alpha: float, beta: float):
    """Rayleigh self-propulsion and friction (alpha - beta |v|^2) v; zero at |v| = sqrt(alpha/beta)."""
    return (alpha - beta * wp.dot(v, v)) * v


@wp.func_native(
    """
#if defined(__CUDA_ARCH__)
    return rsqrtf(x);
#else
    return 1.0f / sqrtf(x);
#endif
"""
)
def rsqrt_approx(x: float) -> float:
    """1/sqrt(x): the MUFU.RSQ approximation on CUDA (one special-function op), exact on CPU."""
    ...


@wp.func_native("return exp2f(x);")
def exp2_approx(x: float) -> float:
    """2^x (Warp 1.19 has no exp2): one MUFU.EX2 under CUDA fast math, libm exp2f on CPU."""
    ...


@wp.func
def morse_force(d: wp.vec2, C_over_l: float, inv_l: float):
    """Force on agent i from agent j, d = r_j - r_i: -grad_{r_i} U(|d|) = U'(r) d / r.

    U'(r) = -(C/l) e^{-r/l} + e^{-r}, with 1/l hoisted by the caller (one IEEE division per pair,
    not two). The 1e-30 keeps r > 0: the self-pair (d = 0 exactly) adds 0 without a branch, and no
    force with |d| above ~1e-12 changes.
    """
    r = wp.sqrt(wp.dot(d, d) + 1.0e-30)
    return d * ((-C_over_l * wp.exp(-r * inv_l) + wp.exp(-r)) / r)


@wp.func
def morse_force_fast(d: wp.vec2, C_over_l: float, neg_log2e: float, neg_log2e_over_l: float):
    """``morse_force`` in fast-math form: e^{-x} = 2^{-x log2 e}, one rsqrt and no division per pair.

    Same physics; neg_log2e = -log2(e), neg_log2e_over_l = -log2(e)/l are hoisted by the caller.
    """
    r2 = wp.dot(d, d) + 1.0e-30
    rinv = rsqrt_approx(r2)
    r = r2 * rinv
    return morse_force_from(d, rinv, exp2_approx(r * neg_log2e), exp2_approx(r * neg_log2e_over_l), C_over_l)


@wp.func
def morse_force_from(d: wp.vec2, rinv: float, e_att: float, e_rep: float, C_over_l: float):
    """``morse_force`` from its parts: rinv = 1/r, e_att = e^{-r}, e_rep = e^{-r/l} (fast builds)."""
    return d * ((e_att - C_over_l * e_rep) * rinv)


def make_morse_force_ratio(p: int, q: int):
    """``morse_force`` in the fast build's exponent-ratio form for 1/l = p/q (kernels/options.py
    ``exponent_ratio``), as a Warp function of (d, C/l), d in scaled units a (r_j - r_i) with
    a = log2(e)/q: u = 2^{-|d|} = e^{-r/q} by one exp2, e^{-r} = u^q and e^{-r/l} = u^p by
    max(p, q) - 1 multiplications; rsqrt and exp2 are its two special-function ops a pair."""
    n_low = min(p, q) - 1  # multiplications: u -> u^min(p, q) -> u^max(p, q)
    n_high = abs(p - q)
    att_is_low = q <= p

    @wp.func
    def morse_force_ratio(d: wp.vec2, C_over_l: float):
        r2 = d[0] * d[0] + (d[1] * d[1] + 1.0e-30)  # two fused multiply-adds, not dot + add
        rinv = rsqrt_approx(r2)
        u = exp2_approx(-(r2 * rinv))
        low = u
        for _m in range(wp.static(n_low)):
            low = low * u
        high = low
        for _m in range(wp.static(n_high)):
            high = high * u
        if wp.static(att_is_low):
            return morse_force_from(d, rinv, low, high, C_over_l)
        return morse_force_from(d, rinv, high, low, C_over_l)

    return morse_force_ratio


@wp.func
def rk4_coefficients(stage: int):
    """Classical RK4 at stage 0..3: (weight of k_stage in the step's sum, 1, 2, 2, 1; c of the next
    stage's state x + c h k_stage, 1/2, 1/2, 1, 1 (the last unused)). The step is x + h/6 * sum."""
    weight = 1.0
    c = 0.5
    if stage == 1 or stage == 2:
        weight = 2.0
    if stage >= 2:
        c = 1.0
    return weight, c
