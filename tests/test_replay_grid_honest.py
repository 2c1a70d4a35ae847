"""An honest grid comparison (issue 14, item 3): weights, replicas, confidence, 'undecided', coverage.

The grid is a real Zarr v3 store in the store contract's layout whose two cells hold the engine's
own feature records of the fixtures (tests/data/replay): lam = 3 a mill (``mill_expected.npz``)
and lam = 8 a flock (``flock_expected.npz``), theta = 0.1, N = 5, one replica each. The
experiment is the mill fixture log with its sidecar's lam (or C, or the grid's N) moved.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sweepengine.analysis.classify import Outcome, classify
from sweepengine.analysis.replay import replay
from sweepengine.cli import main
from sweepengine.features import FEATURE_NAMES
from sweepengine.store import open_campaign

DATA = Path(__file__).parent / "data" / "replay"
LAMS = [3.0, 8.0]


def make_grid(path: Path, N: int = 5) -> Path:
    """Store with cells lam = 3 (the mill record) and lam = 8 (the flock record), labelled N."""
    recs = [np.load(DATA / n) for n in ("mill_expected.npz", "flock_expected.npz")]
    times = recs[0]["times"]
    series = np.stack([r["features"] for r in recs]).reshape(1, 2, 1, 1, 1, 1, 1, len(times), len(FEATURE_NAMES))
    dims = ("theta", "lam", "C", "l", "alpha", "N", "seed")
    ds = xr.Dataset(
        {
            "series": (dims + ("time", "feature"), series),
            "final": (dims + ("feature",), series[..., -1, :]),
            "diverged": (dims, np.zeros(series.shape[:7], dtype=bool)),
        },
        coords={"theta": [0.1], "lam": LAMS, "C": [10 / 9], "l": [0.75], "alpha": [1.0], "N": [N], "seed": [0],
                "time": times, "feature": list(FEATURE_NAMES), "swarm": ["A", "B"]},
        attrs={"campaign_hash": "test", "fixed": {"beta": 5.0, "D": 20.0, "T": 100.0, "dt": 0.02}},
    )  # fmt: skip
    ds.to_zarr(path, zarr_format=3, consolidated=True)
    return path


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    path = make_grid(tmp_path_factory.mktemp("honest") / "grid.zarr")
    ds = open_campaign(path)
    # the two cells really are a mill and a flock under the classifier
    out = classify(ds["series"].values, ds["time"].values).ravel()
    assert out.tolist() == [Outcome.MILL, Outcome.FLOCK]
    return path


def experiment(tmp: Path, old: str, new: str) -> tuple[Path, Path]:
    text = (DATA / "mill.toml").read_text()
    assert old in text
    (tmp / "meta.toml").write_text(text.replace(old, new, 1))
    shutil.copy(DATA / "mill_long.csv", tmp / "log.csv")
    return tmp / "log.csv", tmp / "meta.toml"


def test_experiment_just_off_a_grid_lam_follows_that_cell(grid, tmp_path, capsys):
    """0.3 % off lam = 3 between a mill and a flock cell: weighted, not a 50/50 tie broken by enum order."""
    log, meta = experiment(tmp_path, "lam = 3.0", "lam = 3.009")
    g = replay(log, meta, open_campaign(grid)).report["grid"]
    w = {c["coords"]["lam"]: c["weight"] for c in g["cells"]}
    assert w[3.0] == pytest.approx(1 - np.log(1.003) / np.log(8 / 3)) and w[3.0] + w[8.0] == pytest.approx(1)
    assert g["fractions"]["mill"] == pytest.approx(w[3.0]) and g["fractions"]["flock"] == pytest.approx(w[8.0])
    assert g["predicted"] == "mill" and g["agreement"] == "agrees"
    assert g["replicas"] == 2 and 0.5 < g["confidence"] < 1.0  # one replica per cell: confident, not certain
    assert g["coverage"]["lam"]["relative"] == pytest.approx(0.003, rel=1e-3)
    assert main(["replay", str(log), "--meta", str(meta), "--grid", str(grid)]) == 0
    out = capsys.readouterr().out
    assert "2 replicas" in out and "grid predicts mill (confidence" in out and "lam +0.3 %" in out


def test_experiment_between_a_mill_and_a_flock_cell_is_undecided(grid, tmp_path, capsys):
    lam = float(np.sqrt(3.0 * 8.0))  # midway on the log scale
    log, meta = experiment(tmp_path, "lam = 3.0", f"lam = {lam!r}")
    g = replay(log, meta, open_campaign(grid)).report["grid"]
    assert [c["weight"] for c in g["cells"]] == pytest.approx([0.5, 0.5])
    assert g["fractions"]["mill"] == pytest.approx(0.5) and g["fractions"]["flock"] == pytest.approx(0.5)
    assert g["margin"] <= g["margin_error"]
    assert g["predicted"] == "undecided" and sorted(g["leading"]) == ["flock", "mill"]
    assert g["agreement"] == "undecided" and not g["agrees"]  # not "agrees" by enum order
    assert main(["replay", str(log), "--meta", str(meta), "--grid", str(grid)]) == 0
    assert "grid predicts undecided between mill and flock" in capsys.readouterr().out


def test_off_grid_experiment_states_the_distance_in_every_dimension(grid, tmp_path, capsys):
    log, meta = experiment(tmp_path, "lam = 3.0", "lam = 20.0")
    text = meta.read_text().replace("c_r = 1.1111111111111112", "c_r = 1.3")
    meta.write_text(text)
    r = replay(log, meta, open_campaign(grid)).report
    cov = r["grid"]["coverage"]
    assert set(cov) == {"theta", "lam", "C", "l", "alpha", "N"}
    assert cov["C"]["distance"] == pytest.approx(1.3 - 10 / 9) and not cov["C"]["inside"]
    assert cov["lam"]["distance"] == pytest.approx(12.0) and not cov["lam"]["inside"]
    assert cov["l"]["inside"] and cov["N"]["distance"] == 0 and cov["alpha"]["distance"] == 0
    warned = " ".join(r["warnings"])
    assert "experiment C = 1.3 is outside the grid's C = 1.111" in warned and "the model differs" in warned
    assert "experiment lam = 20 is outside the grid's lam = [3, 8]" in warned and "extrapolated" in warned
    assert main(["replay", str(log), "--meta", str(meta), "--grid", str(grid)]) == 0
    out = capsys.readouterr().out
    assert "grid distance: theta" in out and "C +17 % (OUTSIDE)" in out and "lam +150 % (OUTSIDE)" in out
    assert main(["replay", str(log), "--meta", str(meta), "--grid", str(grid), "--strict"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "outside the grid's" in err


def test_n_mismatch_is_a_warning(tmp_path, capsys):
    """N = 5 per swarm against a grid of N = 10 cells: said, with the distance; exit 2 with --strict."""
    path = make_grid(tmp_path / "n10.zarr", N=10)
    log, meta = experiment(tmp_path, "lam = 3.0", "lam = 3.0")
    r = replay(log, meta, open_campaign(path)).report
    assert r["grid"]["coverage"]["N"]["distance"] == -5 and not r["grid"]["coverage"]["N"]["inside"]
    assert any(w.startswith("experiment N = 5 is outside the grid's N = 10") for w in r["warnings"])
    assert main(["replay", str(log), "--meta", str(meta), "--grid", str(path), "--strict"]) == 2
    assert "N = 5 is outside the grid's N = 10" in capsys.readouterr().err
