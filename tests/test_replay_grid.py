"""Comparison of a replayed experiment with a campaign grid (a real Zarr store made by the engine).

The grid is a small campaign in the store contract's layout (theta x lam x 2 seeds, N = 5, the
fixture's C, l, alpha, beta), written with xarray to Zarr v3 and opened with
``sweepengine.store.open_campaign``. The nearest cells and their outcome fractions are checked
against the engine's own features classified directly (not through the store).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import warp_devices

from sweepengine.analysis.classify import Outcome, classify
from sweepengine.analysis.replay import replay
from sweepengine.analysis.replay.compare import align_tracks, nearest_cells
from sweepengine.cli import main
from sweepengine.features import FEATURE_NAMES

DATA = Path(__file__).parent / "data" / "replay"
THETAS, LAMS, SEEDS = [0.0, 0.25], [1.0, 3.0], [0, 1]


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    th, lam, seed = (a.ravel() for a in np.meshgrid(THETAS, LAMS, SEEDS, indexing="ij"))
    batch = CollisionBatch(
        n_a=5, n_b=5, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75,
        theta=th, D=20.0, seed=seed + 11, T=100.0, dt=0.02, save_interval=1.0,
        device=warp_devices()[0],  # cpu where Warp has it (the GPU machine's kit has no CPU compiler)
    )  # fmt: skip
    r = simulate(batch)
    shape = (len(THETAS), len(LAMS), 1, 1, 1, 1, len(SEEDS))
    K, F = r.features.shape[1:]
    ds = xr.Dataset(
        {
            "series": (("theta", "lam", "C", "l", "alpha", "N", "seed", "time", "feature"),
                       r.features.reshape(shape + (K, F))),
            "final": (("theta", "lam", "C", "l", "alpha", "N", "seed", "feature"), r.final.reshape(shape + (F,))),
            "diverged": (("theta", "lam", "C", "l", "alpha", "N", "seed"), r.diverged.reshape(shape)),
        },
        coords={"theta": THETAS, "lam": LAMS, "C": [10 / 9], "l": [0.75], "alpha": [1.0], "N": [5],
                "seed": SEEDS, "time": r.times, "feature": list(FEATURE_NAMES), "swarm": ["A", "B"]},
        attrs={"campaign_hash": "test", "fixed": {"beta": 5.0, "D": 20.0, "T": 100.0, "dt": 0.02}},
    )  # fmt: skip
    path = tmp_path_factory.mktemp("grid") / "OUT.zarr"
    ds.to_zarr(path, zarr_format=3, consolidated=True)
    truth = classify(r.features, r.times).reshape(len(THETAS), len(LAMS), len(SEEDS))
    return path, truth


def test_nearest_cells_and_predicted_distribution(grid):
    from sweepengine.store import open_campaign

    path, truth = grid
    ds = open_campaign(path)
    r = replay(DATA / "mill_long.csv", DATA / "mill.toml", ds)
    g = r.report["grid"]
    # theta = 0.1 lies between 0 and 0.25 (both kept); lam = 3 is on the grid (one value)
    assert sorted(c["coords"]["theta"] for c in g["cells"]) == THETAS
    assert all(c["coords"]["lam"] == 3.0 and c["seeds"] == 2 for c in g["cells"])
    for c in g["cells"]:
        want = np.bincount(truth[c["index"]["theta"], 1], minlength=len(Outcome)) / 2
        assert [c["fractions"][o.name.lower()] for o in Outcome] == pytest.approx(want.tolist())
    # linear weights along theta: the experiment's estimated theta between 0 and 0.25
    theta = r.report["theta"]
    weight = {c["coords"]["theta"]: c["weight"] for c in g["cells"]}
    assert weight[0.25] == pytest.approx(theta / 0.25) and weight[0.0] == pytest.approx(1 - theta / 0.25)
    want = sum(weight[t] * np.bincount(truth[k, 1], minlength=len(Outcome)) / 2 for k, t in enumerate(THETAS))
    assert [g["fractions"][o.name.lower()] for o in Outcome] == pytest.approx(want.tolist())
    assert g["replicas"] == 4 and 2.0 <= g["effective_replicas"] <= 4.0
    assert g["observed"] == "mill"
    assert g["agreement"] in ("agrees", "disagrees", "undecided")
    assert g["agrees"] == (g["predicted"] == "mill")
    assert all(c["inside"] for c in g["coverage"].values())
    assert r.report["warnings"] == []  # beta and N match the grid, the units are right


def test_nearest_lam_on_log_scale():
    ds = xr.Dataset(coords={a: v for a, v in {"theta": [0.0], "lam": [0.1, 1.0, 10.0], "C": [1.0], "l": [0.5],
                                              "alpha": [1.0], "N": [10, 20]}.items()})  # fmt: skip
    cells = nearest_cells(ds, {"theta": 0.3, "lam": 0.5, "C": 1.4, "l": 0.6, "alpha": 1.0, "N": 14, "seed": 0})
    assert [c["lam"] for c in cells] == [0, 1]  # bracketed along lam
    assert {c["N"] for c in cells} == {0}  # 14 is nearer to 10
    cells = nearest_cells(ds, {"theta": 0.0, "lam": 40.0, "C": 1.0, "l": 0.5, "alpha": 1.0, "N": 20})
    assert [(c["lam"], c["N"]) for c in cells] == [(2, 1)]


def test_alignment_puts_experiment_in_grid_frame(grid):
    """A simulated run aligned onto itself, rotated and shifted, comes back onto its own track."""
    from sweepengine.store import open_campaign

    ds = open_campaign(grid[0])
    sim = ds["series"].isel(theta=0, lam=1, C=0, l=0, alpha=0, N=0).transpose("seed", "time", "feature").values
    times = ds["time"].values
    exp = sim[0].astype(np.float64).copy()
    phi = 0.7
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    for cols in ((0, 1), (2, 3), (4, 5), (6, 7)):
        exp[:, cols] = exp[:, cols] @ R.T + (np.array([3.0, -1.0]) if cols[0] < 4 else 0.0)
    out = align_tracks(times, exp, times, sim[:1])
    np.testing.assert_allclose(out["com_a"], sim[0][:, 0:2], atol=1e-3)
    np.testing.assert_allclose(out["times"], times)


def test_cli_with_grid_writes_report(grid, tmp_path, capsys):
    out = tmp_path / "rep"
    args = ["replay", str(DATA / "mill_vicon.csv"), "--meta", str(DATA / "mill_vicon.toml"),
            "--grid", str(grid[0]), "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["outcome"] == "mill" and report["format"] == "vicon_csv"
    assert len(report["grid"]["cells"]) == 2
    assert sorted(Path(f).name for f in report["figures"]) == ["replay_com_tracks.pdf", "replay_com_tracks.png"]
    assert (out / "replay_com_tracks.png").stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "grid: 2 cell(s) (weights" in text and "replicas" in text and "grid distance: theta" in text
    bad = ["replay", str(DATA / "mill_vicon.csv"), "--meta", str(DATA / "mill_vicon.toml"),
           "--grid", str(tmp_path / "missing.zarr")]  # fmt: skip
    assert main(bad) == 2
