"""Warp start-up: ``init_warp`` initialises Warp once, without a CUDA-driver warning on CPU hosts.

Warp's native loader prints ``Warp CUDA warning: Could not find or load the NVIDIA CUDA driver``
on stderr whenever it initialises on a machine without a GPU, even for a CPU-only run. The
engine calls ``init_warp(cuda=...)`` before it touches a device: the line is kept only when a
CUDA device was asked for (where it explains the failure that follows); every other line the
loader prints is passed on unchanged.
"""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp

CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


_initialised = False


def init_warp(*, cuda: bool) -> None:
    """Initialise Warp (idempotent). ``cuda``: a CUDA device was asked for, so keep its warning."""
    global _initialised
    if _initialised:
        return
    _initialised = True
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        lines = captured.read().decode(errors="replace").splitlines(keepends=True)
    for line in lines:
        if cuda or CUDA_DRIVER_WARNING not in line:
            sys.stderr.write(line)
    sys.stderr.flush()
