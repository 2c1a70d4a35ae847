"""Early exit of decided collisions: swarms that can no longer interact, or one settled merged flock (docs/search.md).

A system stops integrating at a save point where all three of these hold:

(a) **out of range.** A lower bound on the smallest inter-swarm distance,
    ``separation - R_a - R_b`` (R = the largest distance of a swarm's agents from its centre of
    mass), exceeds the cutoff ``interaction_cutoff`` below, beyond which the whole pull of one
    swarm on any agent of the other is below float32 resolution of that agent's self-propulsion
    term. Derivation (docs/physics.md §1, U(r) = C e^{-r/l} - e^{-r}): per pair
    |U'(r)| = |-(C/l) e^{-r/l} + e^{-r}| <= (1 + C/l) e^{-r/L} with L = max(1, l), so the
    interaction force on agent i from the n_o agents of the other swarm is at most
    lam_i n_o (1 + C/l) e^{-d_min/L}. The self-propulsion terms alpha v and beta |v|^2 v have
    magnitude alpha v0 at the free-flock speed v0 = sqrt(alpha/beta); their float32 rounding
    unit is eps alpha v0 (eps = 2^-23). The force is below it for

        d_min > r_cut = L ln( lam n_o (1 + C/l) / (eps alpha v0) )

    (largest lam and n_o, smallest alpha v0 of the system). For the paper's parameters
    (C = 10/9, l = 0.75, alpha = 1, beta = 5, lam = 1, N = 100) r_cut = 22.3.
(b) **separating.** (c_a - c_b) . (V_a - V_b) > 0 for the centres of mass c and mean velocities V.
    Under the continuation below the centre separation then grows for ever, and with it the
    bound of (a), so the swarms stay out of range.
(c) **settled.** Each swarm is a free flock to ``SETTLE_TOLERANCE``: its own polarization is at
    least 1 - tol and every agent's speed is within tol v0_i of v0_i = sqrt(alpha_i/beta).

Continuation: from the exit save point on, each swarm translates rigidly at its mean (exit)
velocity V, x_i(t) = x_i(t_e) + V_swarm(i) (t - t_e), and every agent keeps its exit velocity;
the feature records of the remaining save points are the same reductions of this state (so the
velocity columns keep their exit values and the centres of mass move at V). It is accurate to
the tolerance of (c): a settled free flock moves rigidly at V up to O(tol) velocity spread.
Records after ``exit_time`` are continued; the record at ``exit_time`` itself is integrated.

**Merged flocks** exit too: once the swarms overlap, |c_a - c_b| < min(R_a, R_b) (each centre
inside the other swarm's extent: merged, not two flocks orbiting each other), condition (c) holds
for each swarm, and |V_a - V_b| <= tol vbar (vbar: the mean speed of all agents), at
``MERGED_STREAK`` save points in a row: one settled translating flock. Continuation: every agent
translates at the common mean velocity V, x_i(t) = x_i(t_e) + V (t - t_e), and keeps its exit
velocity.

**Separating swarms out of range integrate without their cross-swarm pairs** until they exit (while
they settle, typically half of a scattered collision's integrated time): at a save point where
conditions (a) and (b) hold, (a) with the gap reduced by the most the swarms can close in the next
save interval (``swarms_out_of_reach``), each agent sums only its own swarm's pairs until the next
save point. Approaching swarms keep every pair, so a collision that is captured integrates exactly
as without early exit. The pairs left out are the ones (a) bounds below float32 resolution of the
self-propulsion term, so the integration differs from the full one by round-off; it costs half the
pairs. The closing is bounded by two agents moving head-on at ``SKIP_SPEED_HEADROOM`` times the
fastest agent's speed at the save point for the whole interval. (A free flock's agents move at v0;
self-propulsion brakes any agent faster than v0, at 2 v0 by 3 alpha v per unit time.)

Mills do not exit. A continuation that is accurate to a tolerance would need a settled mill
(centre at rest, every agent on a circle about it at its free speed). Captured swarms are far
from that within the paper's T = 400: in the most settled snapshot of each mill at N = 25-100,
speeds are still 12-66 % off v0 and radial velocities 0.2-0.8 v0, against the 1 % an exit would
need (bench/mill_settling.py, bench/results/mill-settling-cpu.json), while the classifier
already calls them mills.

``exit_kind`` says which continuation a system's records follow (``EXIT_KINDS``).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from sweepengine.kernels.record import RecordSums

#: relative tolerance of "settled" (condition c): 1 - polarization and |speed - v0| / v0
SETTLE_TOLERANCE = 1.0e-2
#: save points in a row at which a merged system must be the same settled kind before it exits
MERGED_STREAK = 2
#: exit_kind values: 0 integrated to the end, 1 apart (conditions a-c), 2 merged flock
EXIT_NONE, EXIT_APART, EXIT_FLOCK = 0, 1, 2
EXIT_KINDS = {EXIT_NONE: "none", EXIT_APART: "apart", EXIT_FLOCK: "flock"}
#: factor on the fastest agent's speed in the closing bound of ``swarms_out_of_reach``
SKIP_SPEED_HEADROOM = 2.0
#: kernel early_exit modes: off; exits with out-of-range pairs left out (the engine's); exits only
EARLY_EXIT_OFF, EARLY_EXIT_SKIP, EARLY_EXIT_ONLY = 0, 1, 2
#: whether the engine leaves out-of-range pairs out (``EARLY_EXIT_SKIP``); a switch for benchmarks
SKIP_OUT_OF_RANGE = True
#: float32 resolution (unit roundoff of one ulp at 1) used for the cutoff of condition (a)
FLOAT32_RESOLUTION = float(np.finfo(np.float32).eps)


def interaction_cutoff(
    lam_max: np.ndarray,
    n_other: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,  # noqa: E741 - the paper's name for the repulsion length
    alpha_min: np.ndarray,
    beta: np.ndarray,
) -> np.ndarray:
    """r_cut [S] of condition (a): beyond it lam n_o |U'| < eps alpha v0 (see the module doc).

    lam_max: largest coupling of the system's agents; n_other: the larger swarm's agent count;
    alpha_min: smallest self-propulsion; beta > 0 friction (beta = 0 has no free-flock speed).
    No coupling gives 0; no self-propulsion scale (alpha = 0, beta = 0) gives inf (never exits).
    """
    lam_max, n_other, C, l, alpha_min, beta = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (lam_max, n_other, C, l, alpha_min, beta))
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = alpha_min * np.sqrt(alpha_min / beta)  # alpha v0
        ratio = lam_max * n_other * (1.0 + C / l) / (FLOAT32_RESOLUTION * scale)
        r_cut = np.maximum(1.0, l) * np.log(ratio)
    r_cut = np.where(np.isnan(r_cut) | (beta <= 0), np.inf, np.maximum(r_cut, 0.0))  # no scale: never
    return np.where(lam_max > 0, r_cut, 0.0)


@wp.func
def speed_deviation(v: wp.vec2, alpha: float, beta: float):
    """| |v| - v0 | / v0 with v0 = sqrt(alpha/beta), the free-flock speed (condition c)."""
    v0 = wp.sqrt(alpha / beta)
    return wp.abs(wp.length(v) - v0) / v0


@wp.func
def swarms_apart(sums: RecordSums, n_a: float, n_b: float, spread: wp.vec4, cutoff: float, margin: float):
    """Conditions (a) and (b) of the module doc from one save point's reductions of a system: the
    gap bound less ``margin`` exceeds the cutoff, and the centres of mass separate.

    sums: the record's per-swarm sums of positions, velocities and speeds (kernels/record.py);
    n_a, n_b: the swarms' agent counts; spread: (R_a, R_b, largest speed deviation, largest
    speed) over the system's agents (``agent_spread``).
    """
    dc = sums.sxa / n_a - sums.sxb / n_b
    out_of_range = wp.length(dc) - spread[0] - spread[1] - margin > cutoff
    separating = wp.dot(dc, sums.sva / n_a - sums.svb / n_b) > 0.0
    return out_of_range and separating


@wp.func
def swarms_decided(sums: RecordSums, n_a: float, n_b: float, spread: wp.vec4, cutoff: float, tol: float):
    """Conditions (a)-(c) of the module doc; tol: the tolerance of (c), the other arguments as
    ``swarms_apart``'s."""
    return swarms_apart(sums, n_a, n_b, spread, cutoff, 0.0) and swarms_settled(sums, spread, tol)


@wp.func
def swarms_out_of_reach(sums: RecordSums, n_a: float, n_b: float, spread: wp.vec4, cutoff: float, interval: float):
    """Conditions (a) and (b), (a) for the whole next save ``interval`` (model time): the gap bound
    less the most two agents can close in it, 2 ``SKIP_SPEED_HEADROOM`` (largest speed) interval,
    exceeds the cutoff (module doc). Arguments as ``swarms_apart``'s."""
    closing = wp.static(2.0 * SKIP_SPEED_HEADROOM) * spread[3] * interval
    return swarms_apart(sums, n_a, n_b, spread, cutoff, closing)


@wp.func
def swarms_settled(sums: RecordSums, spread: wp.vec4, tol: float):
    """Condition (c): each swarm's own polarization >= 1 - tol, every speed within tol of v0."""
    return (
        wp.length(sums.sva) >= (1.0 - tol) * sums.sa
        and wp.length(sums.svb) >= (1.0 - tol) * sums.sb
        and spread[2] <= tol
    )


@wp.func
def merged_flock(sums: RecordSums, n_a: float, n_b: float, spread: wp.vec4, tol: float):
    """The merged-flock condition of the module doc at this save point (arguments as ``swarms_decided``'s)."""
    overlap = wp.length(sums.sxa / n_a - sums.sxb / n_b) < wp.min(spread[0], spread[1])
    aligned = wp.length(sums.sva / n_a - sums.svb / n_b) <= tol * (sums.sa + sums.sb) / (n_a + n_b)
    return overlap and aligned and swarms_settled(sums, spread, tol)


@wp.func
def exit_decision(sums: RecordSums, n_a: float, n_b: float, spread: wp.vec4, cutoff: float, tol: float, streak: int):
    """(kind, streak) at this save point of a system still integrating: kind EXIT_APART if
    conditions (a)-(c) hold, EXIT_FLOCK if the merged-flock condition has held ``MERGED_STREAK``
    save points in a row, else EXIT_NONE; streak, the save points in a row it has held (pass the
    previous one in). Arguments as ``swarms_decided``'s."""
    run = wp.where(merged_flock(sums, n_a, n_b, spread, tol), streak + 1, 0)
    kind = int(EXIT_NONE)
    if swarms_decided(sums, n_a, n_b, spread, cutoff, tol):
        kind = int(EXIT_APART)
    elif run >= MERGED_STREAK:
        kind = int(EXIT_FLOCK)
    return kind, run


@wp.func
def continuation_velocity(kind: int, sums: RecordSums, in_a: bool, n_a: float, n_b: float):
    """The velocity V an agent's continuation translates at: its swarm's mean velocity (EXIT_APART),
    or the merged flock's common mean velocity (EXIT_FLOCK)."""
    if kind == EXIT_FLOCK:
        return (sums.sva + sums.svb) / (n_a + n_b)
    return wp.where(in_a, sums.sva / n_a, sums.svb / n_b)


@wp.func
def agent_spread(x: wp.vec2, v: wp.vec2, com_own: wp.vec2, in_a: bool, alpha: float, beta: float):
    """This agent's share of ``swarms_decided``'s spread: (|x - c| in A or 0, in B or 0, deviation,
    speed)."""
    rho = wp.length(x - com_own)
    dev = speed_deviation(v, alpha, beta)
    if in_a:
        return wp.vec4(rho, 0.0, dev, wp.length(v))
    return wp.vec4(0.0, rho, dev, wp.length(v))


@wp.func
def rigid_translation(x_exit: wp.vec2, velocity: wp.vec2, elapsed: float):
    """The continuation: position of an agent whose swarm translates rigidly at ``velocity``."""
    return x_exit + elapsed * velocity


def early_exit_mode(on: bool) -> int:
    """The kernels' early_exit argument: off, or on with out-of-range pairs left out unless
    ``SKIP_OUT_OF_RANGE`` is False (a benchmark switch: exits only)."""
    if not on:
        return EARLY_EXIT_OFF
    return EARLY_EXIT_SKIP if SKIP_OUT_OF_RANGE else EARLY_EXIT_ONLY
