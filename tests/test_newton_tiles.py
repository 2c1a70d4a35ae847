"""The warp-tile benchmark's harness (bench/newton_tiles.py): the kernels it times, the engine's
default loop, its pair_loop "tiles" function and the small-system candidate "slots" (each pair
once, reactions through one shared tile), give the float64 NumPy reference's forces.

On a CPU the tiles' lane exchanges go through shared memory (``emulate``); on CUDA the kernel under
test is the warp-shuffle one the benchmark times. (The tile schedule itself: tests/test_tiles.py.)
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from conftest import device_params

ROOT = Path(__file__).resolve().parents[1]


def load():
    spec = importlib.util.spec_from_file_location("newton_tiles", ROOT / "bench" / "newton_tiles.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("device", device_params())
@pytest.mark.parametrize("M", [20, 31, 200])
def test_harness_forces_match_the_reference(device, M):
    """20 agents (one warp), 31 (an odd count) and 200 (seven warps), each also with 7 agents
    fewer than its slot (an odd and an even count for "slots"); padded lanes add nothing."""
    nt = load()
    emulate = device == "cpu"
    rng = np.random.default_rng(M)
    tol = 1e-6 if emulate else 2e-5  # CUDA: fast math (rsqrt, exp2 approximations)
    for k in nt.kinds_for(M):
        case = nt.Case(k, M, 3, device, rng, emulate=emulate)
        case.n_host[1] = M - 7  # a system with more padded lanes than its slot's
        case.n.assign(case.n_host)
        assert case.error(3) < tol, (k, M)
