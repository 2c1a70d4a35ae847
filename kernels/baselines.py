###########################################################################
# Baseline integrators for the benchmark (sweepengine.bench)
#
# The same classical RK4 step of the same equations as kernels/collide.py,
#
#     r_i'' = (alpha_i - beta |r_i'|^2) r_i' + lam_i sum_{j != i} U'(r_ij) (r_j - r_i) / r_ij
#     U'(r) = -(C / l) exp(-r / l) + exp(-r)
#
# (Hindes et al., Phys. Rev. E 103, 062602, 2021, eq. 1), written the ways one would write it
# without a fused kernel, so that the benchmark can put the fast kernel next to them in one run:
#   - NumpyRK4:  batched NumPy over the full (S, M, M) pair tensor, float32;
#   - NaiveWarpRK4: a thread per agent reading positions from global memory, one launch per RK4
#     stage (8 launches per step), graph-captured on CUDA;
#   - TorchRK4:  batched PyTorch over (S, M, M), eager or torch.compile (where torch imports).
# All hold their state on the device between steps; ``step(n)`` advances n RK4 steps, and
# ``state()`` returns (x, v) [S, M, 2] as float32 NumPy arrays.
###########################################################################
"""Baseline RK4 integrators (NumPy, naive Warp, PyTorch) of the two-swarm model, for benchmarks."""

from __future__ import annotations

import numpy as np
import warp as wp

from sweepengine.kernels.forces import morse_force, self_propulsion

wp.config.quiet = True


def _common(x0, v0, alpha, lam, n_a, n_b, beta, C, l):
    """float32 copies, per-system constants and the [S, M] real-agent mask."""
    x0 = np.ascontiguousarray(x0, dtype=np.float32)
    S, M = x0.shape[:2]
    n = (np.broadcast_to(n_a, (S,)) + np.broadcast_to(n_b, (S,))).astype(np.int32)
    mask = np.arange(M)[None, :] < n[:, None]
    C = np.broadcast_to(np.asarray(C, np.float32), (S,))
    l = np.broadcast_to(np.asarray(l, np.float32), (S,))
    return dict(
        x=x0,
        v=np.ascontiguousarray(v0, dtype=np.float32),
        alpha=np.ascontiguousarray(alpha, dtype=np.float32),
        lam=np.ascontiguousarray(lam, dtype=np.float32),
        n=n,
        mask=mask,
        beta=np.ascontiguousarray(np.broadcast_to(np.asarray(beta, np.float32), (S,))),
        Cl=np.ascontiguousarray(C / l),
        l=np.ascontiguousarray(l),
        inv_l=np.ascontiguousarray(1.0 / l),
    )


class NumpyRK4:
    """Batched NumPy RK4 over the (S, M, M) pair tensor (float32; memory ~ 40 S M^2 bytes)."""

    name = "numpy"

    def __init__(self, x0, v0, alpha, lam, n_a, n_b, beta, C, l, *, dt: float):
        p = _common(x0, v0, alpha, lam, n_a, n_b, beta, C, l)
        S, M = p["x"].shape[:2]
        self.x, self.v, self.dt = p["x"], p["v"], np.float32(dt)
        mask = p["mask"]
        self.pair = (mask[:, :, None] & mask[:, None, :] & ~np.eye(M, dtype=bool)[None]).astype(np.float32)
        self.alpha = p["alpha"] * mask
        self.lam = p["lam"] * mask
        self.beta = p["beta"][:, None]
        self.Cl = p["Cl"][:, None, None]
        self.inv_l = p["inv_l"][:, None, None]

    def accel(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """[S, M, 2] accelerations at stage state (x, v)."""
        d = x[:, None, :, :] - x[:, :, None, :]  # d[s, i, j] = r_j - r_i
        r = np.sqrt(np.einsum("sijk,sijk->sij", d, d) + np.float32(1e-30))
        w = (np.exp(-r) - self.Cl * np.exp(-r * self.inv_l)) / r * self.pair
        f = np.einsum("sij,sijk->sik", w, d)
        return (self.alpha - self.beta * np.einsum("sik,sik->si", v, v))[..., None] * v + self.lam[..., None] * f

    def step(self, n_steps: int = 1) -> None:
        h = self.dt
        for _ in range(n_steps):
            x, v = self.x, self.v
            k1v = self.accel(x, v)
            k2x = v + 0.5 * h * k1v
            k2v = self.accel(x + 0.5 * h * v, k2x)
            k3x = v + 0.5 * h * k2v
            k3v = self.accel(x + 0.5 * h * k2x, k3x)
            k4x = v + h * k3v
            k4v = self.accel(x + h * k3x, k4x)
            self.x = x + (h / 6) * (v + 2 * k2x + 2 * k3x + k4x)
            self.v = v + (h / 6) * (k1v + 2 * k2v + 2 * k3v + k4v)

    def synchronize(self) -> None:
        pass

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x.astype(np.float32), self.v.astype(np.float32)


@wp.kernel(enable_backward=False)
def accel_naive(
    xs: wp.array2d(dtype=wp.vec2),
    vs: wp.array2d(dtype=wp.vec2),
    alpha: wp.array2d(dtype=float),
    lam: wp.array2d(dtype=float),
    n: wp.array(dtype=int),
    beta: wp.array(dtype=float),
    Cl: wp.array(dtype=float),
    l: wp.array(dtype=float),
    kv: wp.array2d(dtype=wp.vec2),
):
    """Thread (s, i): acceleration of agent i of system s; positions read from global memory.

    The physics is sweepengine.kernels.forces' own ``morse_force`` and ``self_propulsion``: only the memory
    layout and the launch structure differ from the fused kernel.
    """
    s, i = wp.tid()
    ns = n[s]
    if i >= ns:
        kv[s, i] = wp.vec2(0.0, 0.0)
        return
    xi = xs[s, i]
    vi = vs[s, i]
    c = Cl[s]
    inv_l = 1.0 / l[s]
    f = wp.vec2(0.0, 0.0)
    for j in range(ns):
        if j != i:
            f += morse_force(xs[s, j] - xi, c, inv_l)
    kv[s, i] = self_propulsion(vi, alpha[s, i], beta[s]) + lam[s, i] * f


@wp.kernel(enable_backward=False)
def rk4_stage(
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    vs: wp.array2d(dtype=wp.vec2),
    kv: wp.array2d(dtype=wp.vec2),
    c: float,
    w: float,
    h: float,
    first: int,
    acc_x: wp.array2d(dtype=wp.vec2),
    acc_v: wp.array2d(dtype=wp.vec2),
    xs_out: wp.array2d(dtype=wp.vec2),
    vs_out: wp.array2d(dtype=wp.vec2),
):
    """Accumulate w * (k_x, k_v) = w * (vs, kv) and form the next stage state (x, v) + c h k."""
    s, i = wp.tid()
    kx = vs[s, i]
    k = kv[s, i]
    if first == 1:
        acc_x[s, i] = w * kx
        acc_v[s, i] = w * k
    else:
        acc_x[s, i] = acc_x[s, i] + w * kx
        acc_v[s, i] = acc_v[s, i] + w * k
    xs_out[s, i] = x[s, i] + (c * h) * kx
    vs_out[s, i] = v[s, i] + (c * h) * k


@wp.kernel(enable_backward=False)
def rk4_finish(
    vs: wp.array2d(dtype=wp.vec2),
    kv: wp.array2d(dtype=wp.vec2),
    acc_x: wp.array2d(dtype=wp.vec2),
    acc_v: wp.array2d(dtype=wp.vec2),
    h: float,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
):
    """x += h/6 (k1 + 2 k2 + 2 k3 + k4), with k4 = (vs, kv) added here."""
    s, i = wp.tid()
    x[s, i] = x[s, i] + (h / 6.0) * (acc_x[s, i] + vs[s, i])
    v[s, i] = v[s, i] + (h / 6.0) * (acc_v[s, i] + kv[s, i])


class NaiveWarpRK4:
    """Thread per agent, one launch per RK4 stage (4 force + 4 update launches per step).

    On CUDA, ``graph_steps`` steps are captured into one CUDA graph and replayed.
    """

    name = "warp_naive"

    def __init__(self, x0, v0, alpha, lam, n_a, n_b, beta, C, l, *, dt: float, device: str = "cpu", graph_steps=10):
        p = _common(x0, v0, alpha, lam, n_a, n_b, beta, C, l)
        self.device = wp.get_device(device)
        self.S, self.M = p["x"].shape[:2]
        self.h = float(dt)
        with wp.ScopedDevice(self.device):
            a2 = lambda a: wp.array(a, dtype=wp.vec2)  # noqa: E731
            self.x, self.v = a2(p["x"]), a2(p["v"])
            self.params = [wp.array(p[k]) for k in ("alpha", "lam", "n", "beta", "Cl", "l")]
            z = lambda: wp.zeros((self.S, self.M), dtype=wp.vec2)  # noqa: E731
            self.xs, self.vs, self.kv, self.ax, self.av = z(), z(), z(), z(), z()
        self.graph = None
        self.graph_steps = int(graph_steps)
        if self.device.is_cuda and self.graph_steps > 0:
            self._one_step()  # load the module outside the capture ...
            wp.synchronize_device(self.device)
            self.x.assign(p["x"])  # ... and undo that step: the state is still the initial one
            self.v.assign(p["v"])
            with wp.ScopedDevice(self.device), wp.ScopedCapture() as capture:
                for _ in range(self.graph_steps):
                    self._one_step()
            self.graph = capture.graph

    def _one_step(self) -> None:
        dim = (self.S, self.M)
        d = self.device
        wp.launch(accel_naive, dim=dim, inputs=[self.x, self.v, *self.params], outputs=[self.kv], device=d)
        src_v = self.v
        for c, w, first in ((0.5, 1.0, 1), (0.5, 2.0, 0), (1.0, 2.0, 0)):
            wp.launch(
                rk4_stage,
                dim=dim,
                inputs=[self.x, self.v, src_v, self.kv, c, w, self.h, first],
                outputs=[self.ax, self.av, self.xs, self.vs],
                device=d,
            )
            src_v = self.vs
            wp.launch(accel_naive, dim=dim, inputs=[self.xs, self.vs, *self.params], outputs=[self.kv], device=d)
        wp.launch(
            rk4_finish, dim=dim, inputs=[self.vs, self.kv, self.ax, self.av, self.h], outputs=[self.x, self.v], device=d
        )

    def step(self, n_steps: int = 1) -> None:
        """Advance n_steps (whole graphs of graph_steps, then single steps); does not synchronise."""
        k = 0
        if self.graph is not None:
            while k + self.graph_steps <= n_steps:
                wp.capture_launch(self.graph)
                k += self.graph_steps
        for _ in range(n_steps - k):
            self._one_step()

    def synchronize(self) -> None:
        wp.synchronize_device(self.device)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x.numpy(), self.v.numpy()


def torch_available() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


class TorchRK4:
    """Batched PyTorch RK4 over the (S, M, M) pair tensor, eager or ``torch.compile``-d."""

    def __init__(self, x0, v0, alpha, lam, n_a, n_b, beta, C, l, *, dt: float, device="cpu", compile=False):
        import torch

        self.torch = torch
        p = _common(x0, v0, alpha, lam, n_a, n_b, beta, C, l)
        S, M = p["x"].shape[:2]
        dev = torch.device(device)
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), device=dev)  # noqa: E731
        mask = p["mask"]
        pair = (mask[:, :, None] & mask[:, None, :] & ~np.eye(M, dtype=bool)[None]).astype(np.float32)
        self.x, self.v = t(p["x"]), t(p["v"])
        consts = dict(
            pair=t(pair),
            alpha=t(p["alpha"] * mask),
            lam=t(p["lam"] * mask),
            beta=t(p["beta"][:, None]),
            Cl=t(p["Cl"][:, None, None]),
            inv_l=t(p["inv_l"][:, None, None]),
        )
        h = float(dt)

        def accel(x, v):
            d = x[:, None, :, :] - x[:, :, None, :]
            r = torch.sqrt((d * d).sum(-1) + 1e-30)
            w = (torch.exp(-r) - consts["Cl"] * torch.exp(-r * consts["inv_l"])) / r * consts["pair"]
            f = (w[..., None] * d).sum(2)
            prop = consts["alpha"] - consts["beta"] * (v * v).sum(-1)
            return prop[..., None] * v + consts["lam"][..., None] * f

        def rk4(x, v):
            k1v = accel(x, v)
            k2x = v + 0.5 * h * k1v
            k2v = accel(x + 0.5 * h * v, k2x)
            k3x = v + 0.5 * h * k2v
            k3v = accel(x + 0.5 * h * k2x, k3x)
            k4x = v + h * k3v
            k4v = accel(x + h * k3x, k4x)
            return x + (h / 6) * (v + 2 * k2x + 2 * k3x + k4x), v + (h / 6) * (k1v + 2 * k2v + 2 * k3v + k4v)

        self.name = "torch_compile" if compile else "torch_eager"
        self._rk4 = torch.compile(rk4, dynamic=False) if compile else rk4
        self.device = dev

    def step(self, n_steps: int = 1) -> None:
        with self.torch.no_grad():
            for _ in range(n_steps):
                self.x, self.v = self._rk4(self.x, self.v)

    def synchronize(self) -> None:
        if self.device.type == "cuda":
            self.torch.cuda.synchronize(self.device)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x.cpu().numpy(), self.v.cpu().numpy()
