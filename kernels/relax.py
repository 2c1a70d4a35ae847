"""Flock relaxation (docs/physics.md §2): each swarm relaxed in isolation by FIRE to max|F| < tolerance.

The Morse pair force is ``forces.morse_force``, or ``forces.morse_force_fast`` in the fast-math
build (one place per physical term). One swarm per block, one thread per agent; Warp + NumPy only.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from sweepengine.kernels.forces import morse_force, morse_force_fast

# ---- flock relaxation (docs/physics.md §2): FIRE descent of the Morse energy ----------------------
# FIRE (Bitzek, Koskinen, Gähler, Moseler, Gumbsch, Phys. Rev. Lett. 97, 170201 (2006)), with the
# FIRE 2.0 half-step back-off on uphill moves (Guénolé et al., Comput. Mater. Sci. 175, 109584
# (2020)). N_min, f_inc, f_dec, alpha_start, f_alpha are the papers' defaults; the largest step scales as
# 1/sqrt(n (C/l^2 + 1)) because every agent feels every other (the stiffest mode grows with n); the
# scale 3.0 is ours (of 0.7, 1, 1.5, 2, 3, 4 tried at N = 10-400, it needed the fewest iterations).
FIRE_N_MIN = 5  # downhill steps before the step may grow
FIRE_F_INC = 1.1
FIRE_F_DEC = 0.5
FIRE_ALPHA_START = 0.1
FIRE_F_ALPHA = 0.99
FIRE_DT_MAX_SCALE = 3.0  # dt_max = FIRE_DT_MAX_SCALE / sqrt(n (C/l^2 + 1)); dt starts at dt_max / 10


def _make_relax(fast: bool):
    """The FIRE kernel's source; ``fast`` selects ``morse_force_fast`` (the batch's fast_math build)."""

    def _relax_flocks(
        n: wp.array(dtype=int),
        C: wp.array(dtype=float),
        l: wp.array(dtype=float),
        seed: wp.array(dtype=int),
        radius: wp.array(dtype=float),
        dt_max: wp.array(dtype=float),
        tolerance: float,
        max_iter: int,
        x_out: wp.array2d(dtype=wp.vec2),
        residual: wp.array(dtype=float),
        iterations: wp.array(dtype=int),
    ):
        """Draw n agents uniformly in a disk and relax them with FIRE until max_i |F_i| < tolerance.

        One swarm per block, one thread per agent. Velocities of the model play no part: in a
        translating flock at velocity consensus the self-propulsion term vanishes, so the co-moving
        equilibrium is a zero-force configuration, which does not depend on lam, alpha or beta (the
        FIRE "velocity" below is the minimiser's own, not the agents'). Every block-wide quantity (the
        power F.v, |v|, |F|, max |F|) comes from a tile reduction, so every thread of a block takes the
        same branch and leaves the loop together. Writes centred positions, max_i |F_i| at the returned
        positions, and the iterations used (max_iter + 1 if it did not converge).
        """
        s, i = wp.tid()
        ns = n[s]
        ls = l[s]
        Cl = C[s] / ls
        inv_l = 1.0 / ls
        nlog2e = -1.4426950408889634  # -log2(e): the fast build's exp2 arguments
        nlog2e_l = nlog2e / ls
        x = wp.vec2(0.0, 0.0)
        if i < ns:
            state = wp.rand_init(seed[s], i)
            r = radius[s] * wp.sqrt(wp.randf(state))
            phi = 6.283185307179586 * wp.randf(state)
            x = wp.vec2(r * wp.cos(phi), r * wp.sin(phi))
        u = wp.vec2(0.0, 0.0)  # the minimiser's velocity
        h_max = dt_max[s]
        h = 0.1 * h_max
        mix = float(FIRE_ALPHA_START)
        downhill = int(0)
        fmax = float(0.0)
        used = max_iter + 1
        for it in range(max_iter + 1):
            xt = wp.tile(x, preserve_type=True)
            f = wp.vec2(0.0, 0.0)
            if i < ns:
                for j in range(ns):
                    if j != i:
                        if wp.static(fast):
                            f += morse_force_fast(wp.tile_extract(xt, j) - x, Cl, nlog2e, nlog2e_l)
                        else:
                            f += morse_force(wp.tile_extract(xt, j) - x, Cl, inv_l)
            fmax = wp.tile_max(wp.tile(wp.length(f)))[0]
            if fmax < tolerance:
                used = it
                break
            if it == max_iter:
                break
            sums = wp.tile_sum(wp.tile(wp.vec3(wp.dot(f, u), wp.dot(u, u), wp.dot(f, f)), preserve_type=True))[0]
            if sums[0] > 0.0:
                u = (1.0 - mix) * u + mix * wp.sqrt(sums[1] / wp.max(sums[2], 1.0e-30)) * f
                downhill += 1
                if downhill > FIRE_N_MIN:
                    h = wp.min(h * FIRE_F_INC, h_max)
                    mix = mix * FIRE_F_ALPHA
            else:
                x = x - (0.5 * h) * u
                u = wp.vec2(0.0, 0.0)
                downhill = 0
                h = h * FIRE_F_DEC
                mix = float(FIRE_ALPHA_START)
            if i < ns:
                u = u + h * f
                x = x + h * u
        xm = wp.vec2(0.0, 0.0)
        if i < ns:
            xm = x
        com = wp.tile_sum(wp.tile(xm, preserve_type=True))[0] / float(ns)
        if i < ns:
            x_out[s, i] = x - com
        if i == 0:
            residual[s] = fmax
            iterations[s] = used

    return _relax_flocks


# Two builds of one source, as the integrator (kernels/collide.py): accurate, and fast_math (CUDA
# --use_fast_math, rsqrt and exp2 in the pair force; on CPU only the rearranged arithmetic), chosen
# by the batch's fast_math flag. The residual of either is its own force's max |F|.
relax_flocks = wp.kernel(_make_relax(False), name="relax_flocks")
relax_flocks_fast = wp.kernel(
    _make_relax(True), name="relax_flocks_fast", module="unique",
    module_options={"fast_math": True},
)  # fmt: skip


def block_size(n_agents: int, device: str) -> int:
    """Threads per block for one system of up to n_agents agents: a warp multiple on CUDA."""
    if wp.get_device(device).is_cuda:
        return max(32, -(-n_agents // 32) * 32)
    return max(2, n_agents)


def relax(
    n: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,
    seed: np.ndarray,
    *,
    tolerance: float,
    max_iter: int,
    device: str = "cpu",
    fast_math: bool = False,
    block_dim: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relaxed, centred flock shapes for swarms of n[k] agents (FIRE to max|F| < tolerance).

    ``fast_math`` selects the fast-math build (``relax_flocks_fast``). One block relaxes one swarm,
    so a swarm's result depends on its own inputs and the block size only: ``block_dim`` (default
    ``block_size(max n)``) fixes it, so that a subset of a batch relaxes bit for bit as in the batch.
    Returns shapes [K, max n, 2], the residual max_i |F_i| [K] and the FIRE iterations used [K]
    (max_iter + 1 where the residual is still above the tolerance).
    """
    K = len(n)
    M = int(n.max())
    n = np.asarray(n, dtype=np.int32)
    C = np.asarray(C, dtype=np.float32)
    l = np.asarray(l, dtype=np.float32)
    # initial disk of the compact catastrophic-regime flocks' size
    radius = (0.3 * np.sqrt(n) + 0.5).astype(np.float32)
    dt_max = (FIRE_DT_MAX_SCALE / np.sqrt(n * (C / l**2 + 1.0))).astype(np.float32)
    with wp.ScopedDevice(device):
        x_out = wp.zeros((K, M), dtype=wp.vec2)
        residual = wp.zeros(K, dtype=float)
        iterations = wp.zeros(K, dtype=int)
        wp.launch_tiled(
            relax_flocks_fast if fast_math else relax_flocks,
            dim=[K],
            inputs=[
                wp.array(n),
                wp.array(C),
                wp.array(l),
                wp.array(np.asarray(seed, dtype=np.int32)),
                wp.array(radius),
                wp.array(dt_max),
                float(tolerance),
                int(max_iter),
            ],
            outputs=[x_out, residual, iterations],
            block_dim=block_size(M, device) if block_dim is None else int(block_dim),
        )
        return x_out.numpy(), residual.numpy(), iterations.numpy()
