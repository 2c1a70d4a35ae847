"""The campaign analysis end to end on a small real CPU store: Dask pipeline, CLI verbs, figures.

One store (N = 5 and 10 per swarm, lam 0.3..2.5, two small angles, two C, 2 replicas, snapshots)
is made through the real runner once for this module (about 20 s on one core).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analysis_fixtures import make_store

from sweepengine.analysis import pipeline
from sweepengine.analysis.classify import Outcome, classify
from sweepengine.analysis.plots import DELAY_FIGURES, FIGURES
from sweepengine.store import open_analysis, open_campaign

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    return make_store(tmp_path_factory.mktemp("analysis") / "small.zarr")


def _raw_digest(path: Path) -> str:
    """Every file of the raw results; of the root's zarr.json, all but the consolidated metadata
    of the analysis groups (refreshed when a group is written, so that xarray finds it)."""
    h = hashlib.sha256()
    for f in sorted(
        p for p in path.rglob("*") if p.is_file() and not p.relative_to(path).parts[0].startswith("analysis")
    ):
        h.update(str(f.relative_to(path)).encode())
        if f == path / "zarr.json":
            meta = json.loads(f.read_bytes())
            listed = meta.get("consolidated_metadata", {}).get("metadata", {})
            for key in [k for k in listed if k.startswith("analysis")]:
                del listed[key]
            h.update(json.dumps(meta, sort_keys=True).encode())
        else:
            h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def analysed(store: Path):
    """Run the analysis on a real Dask LocalCluster (two worker processes) and write it to the store."""
    from dask.distributed import Client, LocalCluster

    before = _raw_digest(store)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster):
            result = pipeline.analyze(open_campaign(store))
            assert result["outcome"].chunks is not None  # lazy, chunked: nothing loaded yet
            pipeline.write(store, result)
    return store, before


def test_small_campaign_finds_scatter_to_mill_transition_with_theory_below(analysed):
    store, _ = analysed
    an = open_analysis(store)
    cell = dict(N=10, C=an["C"].values[0], l=0.75, alpha=1.0)
    mill = an["outcome_fraction"].sel(cell | {"kind": "mill"}).values  # [theta, lam]
    scatter = an["outcome_fraction"].sel(cell | {"kind": "scatter"}).values
    lam = an["lam"].values
    assert np.all(scatter[:, lam <= 0.5] == 1.0)  # low lam: every replica scatters
    assert np.all(mill[:, lam == 1.0] >= 0.5)  # ... and a mill band above
    lam_min = float(an["lam_min_best"].sel(cell).values)
    theory = float(an["lam_min_theory"].sel(cell).values)
    assert 0.5 < lam_min < 1.5 and np.isfinite(float(an["lam_min_best_err"].sel(cell).values))
    assert theory < lam_min  # the constant-density theory is a lower bound at small theta
    # the collapse was formed from those lam_min
    assert float(an["collapse_y"].sel(cell).values) == pytest.approx(10 * lam_min * 5.0 / 1.0)
    for C in an["C"].values:
        for N in an["N"].values:
            x = float(an["collapse_x"].sel(cell | {"C": C, "N": N}).values)
            assert x == pytest.approx(C / 0.75 - 1)


def test_pipeline_outcomes_equal_the_numpy_classifier_and_raw_data_is_untouched(analysed):
    store, before = analysed
    ds = open_campaign(store)
    an = open_analysis(store)
    series = ds["series"].values  # small store: load it here to check the lazy path against NumPy
    kw = dict(flock_radius=ds["flock_radius"].values, relax_residual=ds["relax_residual"].values)
    expected = classify(series, ds["time"].values, **kw)
    got = an["outcome"].transpose(*ds["diverged"].dims).values
    np.testing.assert_array_equal(got, expected)
    frac = an["outcome_fraction"].transpose(*ds["diverged"].dims[:-1], "kind").values
    for k in Outcome:
        if k != Outcome.UNRELAXED:  # none here: FIRE relaxed every flock
            np.testing.assert_allclose(frac[..., int(k)], (expected == k).mean(-1))
    assert not np.any(expected == Outcome.UNRELAXED)
    assert _raw_digest(store) == before
    assert "outcome" not in ds  # the analysis lives in its own group


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sweepengine", *args], capture_output=True, text=True, cwd=REPO,
        env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "HOME": str(Path.home())}, timeout=300,
    )  # fmt: skip


def test_cli_plot_writes_every_figure(analysed, tmp_path):
    store, _ = analysed
    res = _cli("plot", str(store), "--out", str(tmp_path / "figs"))
    assert res.returncode == 0, res.stderr
    import matplotlib.image as mpimg

    for name in (n for n in FIGURES if n not in DELAY_FIGURES):  # no tau / noise axis: those are skipped
        png, pdf = tmp_path / "figs" / f"{name}.png", tmp_path / "figs" / f"{name}.pdf"
        assert pdf.read_bytes()[:4] == b"%PDF"
        img = mpimg.imread(png)
        assert img.shape[0] > 200 and img.shape[1] > 200 and img[..., :3].std() > 0.05  # not blank


def test_cli_analyze_summary_and_bad_input(analysed, tmp_path):
    store, before = analysed
    res = _cli("analyze", str(store), "--group", "analysis_cli")
    assert res.returncode == 0, res.stderr
    assert "lam_min" in res.stdout and "theory" in res.stdout
    assert _raw_digest(store) == before
    bad = _cli("analyze", str(tmp_path / "missing.zarr"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "missing.zarr" in bad.stderr
    thr = _cli("analyze", str(store), "--late-fraction", "1.5")
    assert thr.returncode == 2 and "--late-fraction must be <= 1" in thr.stderr and thr.stderr.count("\n") == 1
    fig = _cli("plot", str(store), "--out", str(tmp_path), "--figure", "nonsense")
    assert fig.returncode == 2


def test_asymmetric_store_gets_the_two_body_theory(tmp_path):
    from analysis_fixtures import ASYMMETRIC_CAMPAIGN

    from sweepengine.analysis.theory import symmetric_threshold

    store = make_store(tmp_path / "asym.zarr", ASYMMETRIC_CAMPAIGN)
    an = pipeline.analyze(open_campaign(store))
    th = an["lam_min_theory"].squeeze()
    assert set(th.dims) == {"N_B", "alpha_B"} and np.all(np.isfinite(th.values))
    R = float(an["theory_radius"].sel(N_B=5, alpha_B=1.0).mean("swarm").squeeze())
    closed = symmetric_threshold(5, 1.0, 5.0, 10 / 9, 0.75, R=R).lam_min
    assert float(th.sel(N_B=5, alpha_B=1.0)) == pytest.approx(closed)
    # a faster swarm B needs a stronger coupling to be captured; more agents in B a weaker one
    assert float(th.sel(N_B=5, alpha_B=2.0)) > closed > float(th.sel(N_B=8, alpha_B=1.0))
    # measured lam_min (mill fraction 1/2 on the lam grid) lies above the theory wherever found
    best = an["lam_min_best"].squeeze()
    found = np.isfinite(best.values)
    assert found.any() and np.all(best.values[found] >= th.transpose(*best.dims).values[found])
