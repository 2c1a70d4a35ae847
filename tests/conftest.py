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
