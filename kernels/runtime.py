"""Warp start-up: ``init_warp`` initialises Warp once, without its CUDA-driver warning.

Warp's native loader prints ``Warp CUDA warning: Could not find or load the NVIDIA CUDA driver``
on stderr whenever it initialises on a machine without a GPU, even for a CPU-only run. The
engine calls ``init_warp()`` before it touches a device. That line is held back and remembered
(``cuda_driver_missing``), so that a refusal of a CUDA device can say why in its own one line;
every other line the loader prints is passed on unchanged.
"""

from __future__ import annotations

import os
import sys
import tempfile

import warp as wp

CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


_initialised = False
_driver_missing = False


def init_warp() -> None:
    """Initialise Warp (idempotent), holding back its missing-CUDA-driver line."""
    global _initialised, _driver_missing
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
        if CUDA_DRIVER_WARNING in line:
            _driver_missing = True
        else:
            sys.stderr.write(line)
    sys.stderr.flush()


def cuda_driver_missing() -> bool:
    """Whether Warp's start-up found no NVIDIA CUDA driver (after ``init_warp``)."""
    return _driver_missing
