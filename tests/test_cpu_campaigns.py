"""The CPU-sized variants of the paper's figure campaigns (campaigns/cpu/) end to end: run through the
real runner, analysed by the pipeline, summarised, and every figure the campaign is for drawn.

These are small stand-ins for campaigns/fig_*.toml (the GPU runs, bench/gpu_paper.sh). Measured on
a contended 2-core CPU machine (run + analyze, in process): polarization ~11 s, collapse ~23 s,
the others 18-35 s each. The default run keeps the two fastest (~45 s with the first compile);
``SWEEPENGINE_ALL_CPU_CAMPAIGNS=1`` adds the other three (all five: ~130 s).
Besides running, each asserts what its campaign is for, against independent facts: the theory is
set (radius from the flocks simulated) and lam_min brackets are ordered.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from sweepengine.analysis import pipeline
from sweepengine.analysis.classify import Outcome
from sweepengine.campaign import load_campaign
from sweepengine.runner import run_campaign
from sweepengine.store import open_campaign

CPU = Path(__file__).resolve().parents[1] / "campaigns" / "cpu"
FAST = ("fig_polarization", "fig_collapse")
SLOW = ("fig_asymmetric", "fig_limitcycle", "fig_outcome")
FIGURES = {
    "fig_polarization": ["polarization", "outcome_map", "lam_min_curve"],
    "fig_collapse": ["collapse", "lam_min_curve"],
    "fig_asymmetric": ["outcome_map", "lam_min_curve"],
    "fig_limitcycle": ["excursion", "outcome_map", "lam_min_curve"],
    "fig_outcome": ["outcome_map", "polarization", "lam_min_curve"],
}


def test_every_paper_campaign_has_a_cpu_variant_on_the_same_axes():
    paper = sorted(p.stem for p in CPU.parent.glob("fig_*.toml"))
    assert paper == sorted(p.stem for p in CPU.glob("fig_*.toml")) == sorted(FAST + SLOW)
    for name in paper:
        big, small = load_campaign(CPU.parent / f"{name}.toml"), load_campaign(CPU / f"{name}.toml")
        assert set(big.axes) == set(small.axes) and small.device == "cpu"
        assert small.n_cells <= 300 and small.T <= big.T


def test_every_committed_campaign_file_parses():
    """campaigns/, campaigns/cpu/ and the probes under bench/: grid and search campaigns alike."""
    from sweepengine.search import load_search

    files = sorted([*CPU.parent.glob("*.toml"), *CPU.glob("*.toml"), *(CPU.parents[1] / "bench").glob("*.toml")])
    assert {"paper_ratios_search.toml", "fig4_window.toml", "quickstart.toml"} <= {p.name for p in files}
    for path in files:
        spec = load_search(path) if "[search]" in path.read_text() else load_campaign(path)
        assert spec is not None, path


def test_delay_noise_demo_campaigns_are_cpu_variants_on_the_same_axes():
    """campaigns/cpu/delay_lam_min.toml and noise_escape.toml make the committed demo figures
    (docs/figures/cpu-delay-noise/, ~1-1.5 min each on one core): not run here, only checked."""
    for name in ("delay_lam_min", "noise_escape"):
        big, small = load_campaign(CPU.parent / f"{name}.toml"), load_campaign(CPU / f"{name}.toml")
        assert set(big.axes) == set(small.axes) and small.device == "cpu"
        assert small.n_cells <= 400 and small.T <= big.T
        assert small.delay_scope == big.delay_scope


def _run(name: str, tmp_path: Path):
    store = tmp_path / f"{name}.zarr"
    report = run_campaign(load_campaign(CPU / f"{name}.toml"), store, progress=False, log=lambda _: None)
    assert report.cells_done == report.cells_total
    ds = open_campaign(store)
    an = pipeline.analyze(ds).compute()
    text = pipeline.summary(an)
    assert "lam_min" in text and "theory" in text
    # per (C, l, alpha, N): the small-angle lam_min and the minimum over theta, each with its theta
    cells = [line for line in text.splitlines() if line.startswith("  C=")]
    assert len(cells) == an["lam_min_all"].size
    assert all("theta<=0.1:" in line and "min over theta:" in line for line in cells)
    # each a value "@ theta", or (a full store) why there is none: the crossing lies off the lam grid
    for line in cells:
        parts = line.split(": ", 1)[1].split(" (theory ")[0].split("; ")
        off_grid = ("below the grid", "above the grid")
        assert len(parts) == 2 and all(" @ " in q or q.split(": ", 1)[1].startswith(off_grid) for q in parts), line
    # every analysis variable says what it is and in which units
    for var_name, var in an.data_vars.items():
        assert var.attrs.get("units") and var.attrs.get("long_name"), var_name
    # every cell classified; the flocks were relaxed (none left out); theory from the simulated flocks
    oc = an["outcome"].values
    assert np.isin(oc, [int(o) for o in Outcome]).all() and not np.any(oc == Outcome.UNRELAXED)
    assert np.all(np.isfinite(an["theory_radius"].values)) and np.isfinite(an["lam_min_theory"].values).any()
    np.testing.assert_allclose(an["theory_radius"].values, ds["flock_radius"].mean(["theta", "lam", "seed"])
                               .transpose(*an["theory_radius"].dims).values, rtol=1e-6)  # fmt: skip
    found = np.isfinite(an["lam_min"].values)
    lo, hi, v = an["lam_min_lo"].values[found], an["lam_min_hi"].values[found], an["lam_min"].values[found]
    assert np.all(lo <= v) and np.all(v <= hi)
    from sweepengine.analysis.plots import make_figures

    done = make_figures(ds, an, tmp_path / "figs", FIGURES[name])
    missing = {k: v for k, v in done.items() if not isinstance(v, list)}
    return an, missing


@pytest.mark.parametrize("name", FAST)
def test_cpu_variant_runs_end_to_end(name, tmp_path):
    an, missing = _run(name, tmp_path)
    assert not missing, missing
    if name == "fig_collapse":  # lam_min rises with C in the theory for the flocks simulated
        th = an["lam_min_theory"].isel(alpha=0, l=0)
        assert np.all(th.sel(C=1.3).values > th.sel(C=1.0).values)


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("SWEEPENGINE_ALL_CPU_CAMPAIGNS"), reason="set SWEEPENGINE_ALL_CPU_CAMPAIGNS=1")
@pytest.mark.parametrize("name", SLOW)
def test_cpu_variant_runs_end_to_end_slow(name, tmp_path):
    _, missing = _run(name, tmp_path)
    assert not missing, missing
