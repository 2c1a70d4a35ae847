"""``analyze`` on an unfinished store (issue 11, item 2), through the real CLI process.

Refused with exit 2 and ``k of n cells done`` (nothing written); with ``--partial`` the finished
cells are analysed exactly as in the complete store and every other cell is ``NOT_RUN`` (``done``
False, NaN statistics, out of the fractions), never diverged or any classifier outcome.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sweepengine.analysis import pipeline
from sweepengine.analysis.classify import Outcome
from sweepengine.campaign import load_campaign
from sweepengine.runner import run_campaign
from sweepengine.store import StoreError, open_analysis

ROOT = Path(__file__).resolve().parent.parent
TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"


def _sweepengine(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sweepengine", *args]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


def test_analyze_refuses_an_unfinished_store_unless_partial(tmp_path):
    spec = load_campaign(TINY)
    full, part = tmp_path / "full.zarr", tmp_path / "part.zarr"
    run_campaign(spec, full, progress=False, log=lambda s: None)
    run_campaign(spec, part, progress=False, max_units=2, log=lambda s: None)

    refused = _sweepengine("analyze", str(part))
    assert refused.returncode == 2
    assert "4 of 12 cells done" in refused.stderr and "--partial" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    with pytest.raises(StoreError):
        open_analysis(part)  # nothing written

    ok = _sweepengine("analyze", str(part), "--partial")
    assert ok.returncode == 0, ok.stderr
    assert "not run 8 (of 12 cells)" in ok.stdout and "diverged 0" in ok.stdout
    pipeline.run(full)
    a, ref = open_analysis(part).load(), open_analysis(full).load()
    done = a["done"].values
    assert done.sum() == 4 and ref["done"].values.all()
    oc = a["outcome"].values
    assert (oc[~done] == pipeline.NOT_RUN).all() and not np.isin(oc[~done], [int(o) for o in Outcome]).any()
    np.testing.assert_array_equal(oc[done], ref["outcome"].values[done])
    for name in ("polarization_late", "angular_momentum_late", "excursion"):
        assert np.isnan(a[name].values[~done]).all()
        np.testing.assert_array_equal(a[name].values[done], ref[name].values[done])
    assert (a["flags"].values[~done] == 0).all()
    frac = a["outcome_fraction"].values  # [..., kind]; parameter cells with no seed done: NaN
    any_done = done.any(axis=a["done"].dims.index("seed"))
    assert np.isnan(frac[~any_done]).all() and np.allclose(frac[any_done].sum(-1), 1.0)

    # finished, the store analyses without --partial
    run_campaign(spec, part, progress=False, log=lambda s: None)
    assert _sweepengine("analyze", str(part)).returncode == 0
    np.testing.assert_array_equal(open_analysis(part)["outcome"].values, ref["outcome"].values)
