###########################################################################
# Batched two-swarm collisions (Morse swarms with Rayleigh self-propulsion)
#
# Integrates, for S independent systems at once, each holding two swarms,
#
#     r_i'' = (alpha_i - beta |r_i'|^2) r_i' - lam_i sum_{j != i} grad_{r_i} U(|r_j - r_i|)
#     U(r)  = C exp(-r / l) - exp(-r)
#
# with classical RK4. One system per thread block (a thread per agent, the system's stage
# positions gathered into a block-wide tile), the time loop inside the kernel, and the per-system
# feature record (centres of mass, polarizations, angular momentum, speeds, finite flag) reduced
# in the block at every save point.
#
# Reference publications
#   J. Hindes, V. Edwards, K. Kamimoto, I. Triandaf, I. B. Schwartz,
#   "Critical transition for colliding swarms", Phys. Rev. E 103, 062602 (2021).
#   C. Kolon, I. B. Schwartz, "The dynamics of interacting swarms", arXiv:1803.08817 (2018).
#   I. B. Schwartz, V. Edwards, J. Hindes, "Interacting swarm sensing and stabilization".
#
# Layout: batch axis first. Per-agent arrays are [S, M] (M = the batch's padded agent count);
# agents 0..n_a-1 of a system are swarm A, n_a..n_a+n_b-1 swarm B, the rest padding.
###########################################################################
"""Warp kernels: Morse forces, self-propulsion, the batched RK4 integrator and flock relaxation."""

from __future__ import annotations

import numpy as np
import warp as wp

# Tile-sharing kernels need cooperative CPU blocks (see shared/design/warp-notes.md); without this
# a CPU launch silently runs one thread per block.
wp.config.enable_cpu_blocks = True
wp.config.quiet = True

# Columns of the per-system feature record, in order. This mirrors
# ``sweepengine.features.FEATURE_NAMES`` (the NumPy definition, the single source of truth);
# ``tests/test_features.py`` holds the two equal, and the engine refuses to run if they differ.
FEATURE_NAMES: tuple[str, ...] = (
    "com_a_x",
    "com_a_y",
    "com_b_x",
    "com_b_y",
    "vel_a_x",
    "vel_a_y",
    "vel_b_x",
    "vel_b_y",
    "polarization",
    "polarization_a",
    "polarization_b",
    "angular_momentum",
    "separation",
    "com_speed",
    "mean_speed",
    "max_speed",
    "finite",
)
N_FEATURES = len(FEATURE_NAMES)

# per-agent contributions summed over the block at a save point
moment_vec = wp.types.vector(length=12, dtype=wp.float32)


@wp.func
def morse_force(d: wp.vec2, C: float, l: float):
    """Force on agent i from agent j, d = r_j - r_i: -grad_{r_i} U(|d|) = U'(r) d / r."""
    r2 = wp.dot(d, d)
    if r2 < 1.0e-24:
        return wp.vec2(0.0, 0.0)
    r = wp.sqrt(r2)
    dU = -(C / l) * wp.exp(-r / l) + wp.exp(-r)
    return d * (dU / r)


@wp.func
def self_propulsion(v: wp.vec2, alpha: float, beta: float):
    """Rayleigh self-propulsion and friction (alpha - beta |v|^2) v; zero at |v| = sqrt(alpha/beta)."""
    return (alpha - beta * wp.dot(v, v)) * v


@wp.kernel
def integrate_collisions(
    x0: wp.array2d(dtype=wp.vec2),
    v0: wp.array2d(dtype=wp.vec2),
    alpha: wp.array2d(dtype=float),
    lam: wp.array2d(dtype=float),
    n_a: wp.array(dtype=int),
    n_b: wp.array(dtype=int),
    beta: wp.array(dtype=float),
    C: wp.array(dtype=float),
    l: wp.array(dtype=float),
    speed_limit: wp.array(dtype=float),
    dt: float,
    n_saves: int,
    save_every: int,
    snapshot_slot: wp.array(dtype=int),
    snapshot_stride: int,
    features: wp.array3d(dtype=float),
    snap_x: wp.array3d(dtype=wp.vec2),
    snap_v: wp.array3d(dtype=wp.vec2),
    x_out: wp.array2d(dtype=wp.vec2),
    v_out: wp.array2d(dtype=wp.vec2),
):
    """Advance each system (one per block) n_saves-1 save intervals, recording features at each."""
    s, i = wp.tid()
    na = n_a[s]
    n = na + n_b[s]
    Cs = C[s]
    ls = l[s]
    bs = beta[s]
    h = dt
    x = wp.vec2(0.0, 0.0)
    v = wp.vec2(0.0, 0.0)
    a_i = float(0.0)
    lam_i = float(0.0)
    if i < n:
        x = x0[s, i]
        v = v0[s, i]
        a_i = alpha[s, i]
        lam_i = lam[s, i]
    slot = snapshot_slot[s]
    alive = int(1)
    for k in range(n_saves):
        if k > 0 and alive == 1:
            for _step in range(save_every):
                # classical RK4; stage positions gathered into a block-wide tile at each stage.
                # (The pair loop is written inline: passing a tile to a @wp.func copies it and is
                # ~8x slower on CPU, measured.)
                xk = x
                vk = v
                sum_kx = wp.vec2(0.0, 0.0)
                sum_kv = wp.vec2(0.0, 0.0)
                for stage in range(4):
                    xt = wp.tile(xk, preserve_type=True)
                    f = wp.vec2(0.0, 0.0)
                    for j in range(n):
                        xj = xt[j]
                        if j != i:
                            f += morse_force(xj - xk, Cs, ls)
                    kv = self_propulsion(vk, a_i, bs) + lam_i * f
                    kx = vk
                    weight = 1.0
                    c = 0.5
                    if stage == 1 or stage == 2:
                        weight = 2.0
                    if stage >= 2:
                        c = 1.0
                    sum_kx += weight * kx
                    sum_kv += weight * kv
                    xk = x + (c * h) * kx
                    vk = v + (c * h) * kv
                if i < n:
                    x = x + (h / 6.0) * sum_kx
                    v = v + (h / 6.0) * sum_kv

        # ---- feature record at save point k (mirrors sweepengine.features.feature_record) ----
        wa = float(0.0)
        wb = float(0.0)
        if i < na:
            wa = 1.0
        elif i < n:
            wb = 1.0
        speed = wp.length(v)
        bad = float(0.0)
        if i < n:
            if not (wp.isfinite(x[0]) and wp.isfinite(x[1]) and wp.isfinite(v[0]) and wp.isfinite(v[1])):
                bad = 1.0
        m = moment_vec()
        m[0] = wa * x[0]
        m[1] = wa * x[1]
        m[2] = wb * x[0]
        m[3] = wb * x[1]
        m[4] = wa * v[0]
        m[5] = wa * v[1]
        m[6] = wb * v[0]
        m[7] = wb * v[1]
        m[8] = wa * speed
        m[9] = wb * speed
        m[10] = bad
        sums = wp.tile_sum(wp.tile(m, preserve_type=True))[0]
        vmax = wp.tile_max(wp.tile((wa + wb) * speed))[0]
        fa = float(na)
        fb = float(n - na)
        fn = float(n)
        com = wp.vec2((sums[0] + sums[2]) / fn, (sums[1] + sums[3]) / fn)
        rel = x - com
        lm = wp.vec2(0.0, 0.0)
        if i < n:
            lm = wp.vec2(rel[0] * v[1] - rel[1] * v[0], wp.length(rel) * speed)
        lsum = wp.tile_sum(wp.tile(lm, preserve_type=True))[0]
        finite = 1.0
        if sums[10] > 0.0 or not wp.isfinite(sums[8] + sums[9] + lsum[0] + lsum[1]):
            finite = 0.0
        if vmax > speed_limit[s]:
            finite = 0.0
        if i == 0:
            cax = sums[0] / fa
            cay = sums[1] / fa
            cbx = sums[2] / fb
            cby = sums[3] / fb
            vax = sums[4] / fa
            vay = sums[5] / fa
            vbx = sums[6] / fb
            vby = sums[7] / fb
            sa = sums[8]
            sb = sums[9]
            vtx = sums[4] + sums[6]
            vty = sums[5] + sums[7]
            features[s, k, 0] = cax
            features[s, k, 1] = cay
            features[s, k, 2] = cbx
            features[s, k, 3] = cby
            features[s, k, 4] = vax
            features[s, k, 5] = vay
            features[s, k, 6] = vbx
            features[s, k, 7] = vby
            features[s, k, 8] = wp.sqrt(vtx * vtx + vty * vty) / wp.max(sa + sb, 1.0e-30)
            features[s, k, 9] = wp.sqrt(sums[4] * sums[4] + sums[5] * sums[5]) / wp.max(sa, 1.0e-30)
            features[s, k, 10] = wp.sqrt(sums[6] * sums[6] + sums[7] * sums[7]) / wp.max(sb, 1.0e-30)
            features[s, k, 11] = lsum[0] / wp.max(lsum[1], 1.0e-30)
            features[s, k, 12] = wp.sqrt((cax - cbx) * (cax - cbx) + (cay - cby) * (cay - cby))
            features[s, k, 13] = wp.sqrt(vtx * vtx + vty * vty) / fn
            features[s, k, 14] = (sa + sb) / fn
            features[s, k, 15] = vmax
            features[s, k, 16] = finite
        if finite == 0.0:
            alive = 0
        if slot >= 0 and i < n:
            if k % snapshot_stride == 0:
                snap_x[slot, k / snapshot_stride, i] = x
                snap_v[slot, k / snapshot_stride, i] = v
    if i < n:
        x_out[s, i] = x
        v_out[s, i] = v


@wp.kernel
def relax_flocks(
    n: wp.array(dtype=int),
    C: wp.array(dtype=float),
    l: wp.array(dtype=float),
    seed: wp.array(dtype=int),
    radius: wp.array(dtype=float),
    step: wp.array(dtype=float),
    n_iter: int,
    x_out: wp.array2d(dtype=wp.vec2),
    residual: wp.array(dtype=float),
):
    """Draw n agents uniformly in a disk and descend the Morse energy (overdamped, x' = F).

    One swarm per block. Velocities play no part: in a translating flock at velocity consensus the
    self-propulsion term vanishes, so the co-moving equilibrium is a zero-force configuration,
    which does not depend on lam, alpha or beta. Writes centred positions and max_i |F_i|.
    """
    s, i = wp.tid()
    ns = n[s]
    Cs = C[s]
    ls = l[s]
    eta = step[s]
    x = wp.vec2(0.0, 0.0)
    if i < ns:
        state = wp.rand_init(seed[s], i)
        r = radius[s] * wp.sqrt(wp.randf(state))
        phi = 6.283185307179586 * wp.randf(state)
        x = wp.vec2(r * wp.cos(phi), r * wp.sin(phi))
    f = wp.vec2(0.0, 0.0)
    for it in range(n_iter + 1):
        xt = wp.tile(x, preserve_type=True)
        f = wp.vec2(0.0, 0.0)
        for j in range(ns):
            xj = xt[j]
            if j != i:
                f += morse_force(xj - x, Cs, ls)
        if i < ns and it < n_iter:
            x = x + eta * f
    fmag = float(0.0)
    xm = wp.vec2(0.0, 0.0)
    if i < ns:
        fmag = wp.length(f)
        xm = x
    fmax = wp.tile_max(wp.tile(fmag))[0]
    com = wp.tile_sum(wp.tile(xm, preserve_type=True))[0] / float(ns)
    if i < ns:
        x_out[s, i] = x - com
    if i == 0:
        residual[s] = fmax


def block_size(n_agents: int, device: str) -> int:
    """Threads per block for systems of up to n_agents agents: a warp multiple on CUDA."""
    if wp.get_device(device).is_cuda:
        return max(32, -(-n_agents // 32) * 32)
    return max(2, n_agents)


def integrate(
    x0: np.ndarray,
    v0: np.ndarray,
    alpha: np.ndarray,
    lam: np.ndarray,
    n_a: np.ndarray,
    n_b: np.ndarray,
    beta: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,
    speed_limit: np.ndarray,
    *,
    dt: float,
    n_saves: int,
    save_every: int,
    snapshot_slot: np.ndarray,
    snapshot_stride: int,
    device: str = "cpu",
) -> dict[str, np.ndarray]:
    """Launch ``integrate_collisions`` once for the whole batch; NumPy in, NumPy out.

    Shapes: x0, v0 [S, M, 2]; alpha, lam [S, M]; n_a, n_b, beta, C, l, speed_limit,
    snapshot_slot [S] (slot -1: no snapshots). Returns ``features`` [S, n_saves, N_FEATURES],
    ``snap_x``/``snap_v`` [n_slots, n_snap_times, M, 2], ``x``/``v`` [S, M, 2] (final state).
    """
    S, M = x0.shape[:2]
    n_slots = int(max(snapshot_slot.max(initial=-1) + 1, 1))
    n_snap_t = (n_saves - 1) // snapshot_stride + 1
    with wp.ScopedDevice(device):
        f32 = np.float32
        arr2 = lambda a: wp.array(np.ascontiguousarray(a, dtype=f32), dtype=wp.vec2)  # noqa: E731
        arr = lambda a, t=f32: wp.array(np.ascontiguousarray(a, dtype=t))  # noqa: E731
        features = wp.zeros((S, n_saves, N_FEATURES), dtype=float)
        snap_x = wp.zeros((n_slots, n_snap_t, M), dtype=wp.vec2)
        snap_v = wp.zeros((n_slots, n_snap_t, M), dtype=wp.vec2)
        x_out = wp.zeros((S, M), dtype=wp.vec2)
        v_out = wp.zeros((S, M), dtype=wp.vec2)
        wp.launch_tiled(
            integrate_collisions,
            dim=[S],
            inputs=[
                arr2(x0),
                arr2(v0),
                arr(alpha),
                arr(lam),
                arr(n_a, np.int32),
                arr(n_b, np.int32),
                arr(beta),
                arr(C),
                arr(l),
                arr(speed_limit),
                float(dt),
                int(n_saves),
                int(save_every),
                arr(snapshot_slot, np.int32),
                int(snapshot_stride),
            ],
            outputs=[features, snap_x, snap_v, x_out, v_out],
            block_dim=block_size(M, device),
        )
        return {
            "features": features.numpy(),
            "snap_x": snap_x.numpy(),
            "snap_v": snap_v.numpy(),
            "x": x_out.numpy(),
            "v": v_out.numpy(),
        }


def relax(
    n: np.ndarray,
    C: np.ndarray,
    l: np.ndarray,
    seed: np.ndarray,
    *,
    n_iter: int,
    device: str = "cpu",
) -> tuple[np.ndarray, np.ndarray]:
    """Relaxed, centred flock shapes for swarms of n[k] agents: ([K, max n, 2], residual [K])."""
    K = len(n)
    M = int(n.max())
    n = np.asarray(n, dtype=np.int32)
    C = np.asarray(C, dtype=np.float32)
    l = np.asarray(l, dtype=np.float32)
    # initial disk of the compact catastrophic-regime flocks' size; stable explicit descent step
    radius = (0.3 * np.sqrt(n) + 0.5).astype(np.float32)
    step = (0.5 / (n * (C / l**2 + 1.0))).astype(np.float32)
    with wp.ScopedDevice(device):
        x_out = wp.zeros((K, M), dtype=wp.vec2)
        residual = wp.zeros(K, dtype=float)
        wp.launch_tiled(
            relax_flocks,
            dim=[K],
            inputs=[
                wp.array(n),
                wp.array(C),
                wp.array(l),
                wp.array(np.asarray(seed, dtype=np.int32)),
                wp.array(radius),
                wp.array(step),
                int(n_iter),
            ],
            outputs=[x_out, residual],
            block_dim=block_size(M, device),
        )
        return x_out.numpy(), residual.numpy()
