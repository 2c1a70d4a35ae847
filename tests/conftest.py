"""Shared test fixtures: the Warp devices to test on (Warp's get_test_devices pattern).

``cpu`` whenever Warp has its CPU backend, ``cuda:0`` whenever Warp sees a GPU. A GPU machine whose
Warp has no CPU compiler runs only the CUDA parametrisations.
"""

from __future__ import annotations

import functools

import pytest


@functools.cache
def warp_devices() -> tuple[str, ...]:
    import warp as wp

    wp.config.quiet = True
    wp.init()
    devices = []
    if wp.is_cpu_available():
        devices.append("cpu")
    if wp.is_cuda_available():
        devices.append("cuda:0")
    return tuple(devices)


def device_params() -> list:
    """pytest params for every device, the missing ones skipped with the reason."""
    available = warp_devices()
    return [
        pytest.param(d, id=d, marks=() if d in available else pytest.mark.skip(reason=f"Warp sees no {d} device"))
        for d in ("cpu", "cuda:0")
    ]


def device_loop_params() -> list:
    """pytest params (device, pair_loop): every pair loop on every device it runs on ("serial",
    the thread-per-system path, on the CPU only), the missing devices skipped as in device_params."""
    from sweepengine.kernels.options import PAIR_LOOPS

    return [
        pytest.param(d.values[0], pl, id=f"{d.id}-{pl}", marks=d.marks)
        for d in device_params()
        for pl in PAIR_LOOPS
        if pl != "serial" or d.id == "cpu"
    ]


def pytest_runtest_setup(item: pytest.Item) -> None:
    """``@pytest.mark.warp_cpu``: the test runs on Warp's CPU device by design (a campaign file
    with ``device = "cpu"``, a CPU-only launch shape); skipped where Warp has no CPU backend (the
    GPU kit), as the CPU parametrisations of ``device_params`` are. Checked lazily: tests that
    never touch Warp do not initialise it."""
    if item.get_closest_marker("warp_cpu") is not None and "cpu" not in warp_devices():
        pytest.skip("Warp sees no cpu device (this test runs on the CPU by design)")


#: a two-cell CPU campaign that runs in seconds (tests of the command line)
TINY_CAMPAIGN = """\
name = "packaging"
[grid]
theta = [0.1]
lam = [0.5, 3.0]
C = 1.1111111111111112
l = 0.75
alpha = 1.0
N = 5
seeds = 1
[fixed]
beta = 5.0
D = 12.0
T = 10.0
dt = 0.05
save_interval = 1.0
relax_iterations = 200
[run]
device = "cpu"
systems_per_batch = 2
cells_per_unit = 2
"""
