"""Many logs against one grid (issue 14, item 5): ``sweepengine replay LOG... --grid STORE --table OUT.csv``.

Real files (the fixtures: long CSV, Vicon + virtual CSV, ROS 2 bag, the flock log, a broken log,
a log without a sidecar) in one folder, each beside its ``LOG.toml``, against a small real grid
store run by the engine (theta x lam x 2 seeds, N = 5, the fixtures' C, l, alpha, beta).
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from conftest import warp_devices

from sweepengine.analysis.replay import replay
from sweepengine.analysis.replay.batch import TABLE_COLUMNS
from sweepengine.cli import main
from sweepengine.features import FEATURE_NAMES
from sweepengine.store import open_campaign

DATA = Path(__file__).parent / "data" / "replay"
THETAS, LAMS, SEEDS = [0.0, 0.25], [3.0, 8.0], [0, 1]


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    th, lam, seed = (a.ravel() for a in np.meshgrid(THETAS, LAMS, SEEDS, indexing="ij"))
    r = simulate(CollisionBatch(
        n_a=5, n_b=5, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75,
        theta=th, D=20.0, seed=seed + 3, T=100.0, dt=0.02, save_interval=1.0, device=warp_devices()[0],
    ))  # fmt: skip
    shape = (len(THETAS), len(LAMS), 1, 1, 1, 1, len(SEEDS))
    K, F = r.features.shape[1:]
    dims = ("theta", "lam", "C", "l", "alpha", "N", "seed")
    ds = xr.Dataset(
        {"series": (dims + ("time", "feature"), r.features.reshape(shape + (K, F))),
         "final": (dims + ("feature",), r.final.reshape(shape + (F,))),
         "diverged": (dims, r.diverged.reshape(shape))},
        coords={"theta": THETAS, "lam": LAMS, "C": [10 / 9], "l": [0.75], "alpha": [1.0], "N": [5], "seed": SEEDS,
                "time": r.times, "feature": list(FEATURE_NAMES), "swarm": ["A", "B"]},
        attrs={"campaign_hash": "test", "fixed": {"beta": 5.0, "D": 20.0, "T": 100.0, "dt": 0.02}},
    )  # fmt: skip
    path = tmp_path_factory.mktemp("batch") / "GRID.zarr"
    ds.to_zarr(path, zarr_format=3, consolidated=True)
    return path


@pytest.fixture
def season(tmp_path) -> Path:
    """A folder of logs, each with LOG.toml beside it, plus a broken log and one without a sidecar."""
    d = tmp_path / "season"
    d.mkdir()
    shutil.copy(DATA / "mill_long.csv", d / "run1.csv")
    shutil.copy(DATA / "mill.toml", d / "run1.toml")
    for name in ("mill_vicon.csv", "mill_vicon.toml", "mill_virtual.csv", "mill_bag.toml"):
        shutil.copy(DATA / name, d / name)
    shutil.copytree(DATA / "mill_bag", d / "mill_bag")
    shutil.copy(DATA / "flock_long.csv", d / "run2.csv")
    (d / "run2.toml").write_text((DATA / "flock.toml").read_text().replace("lam = 3.0", "lam = 8.0"))  # its run
    lines = (DATA / "mill_long.csv").read_text().splitlines()
    (d / "broken.csv").write_text("\n".join(lines[:1] + ["time,agent,swarm,kind,x,y,height"] + lines[2:]) + "\n")
    shutil.copy(DATA / "mill.toml", d / "broken.toml")
    shutil.copy(DATA / "mill_long.csv", d / "orphan.csv")  # no orphan.toml
    return d


def _rows(path: Path) -> dict[str, dict]:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == TABLE_COLUMNS
        return {Path(r["log"]).name: r for r in reader}


def test_folder_of_logs_against_one_grid(grid, season, tmp_path, capsys, monkeypatch):
    from sweepengine.analysis import plots

    seen = {}
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, d, n: seen.setdefault(n, fig.axes[0]) and save(fig, d, n))
    table = tmp_path / "out" / "season.csv"
    code = main(["replay", str(season), "--grid", str(grid), "--table", str(table)])
    captured = capsys.readouterr()
    assert code == 2  # the broken log fails; the others are replayed
    errors = captured.err.strip().splitlines()
    assert len(errors) == 1 and errors[0].startswith("sweepengine: error: broken.csv line 2: bad header")
    assert "orphan.csv: skipped, no sidecar orphan.toml" in captured.out
    rows = _rows(table)
    assert sorted(rows) == ["broken.csv", "mill_bag", "mill_vicon.csv", "run1.csv", "run2.csv"]  # not the virtual log
    assert rows["broken.csv"]["error"].startswith("broken.csv line 2") and rows["broken.csv"]["outcome"] == ""
    ds = open_campaign(grid)
    for name, sidecar in (("run1.csv", "run1.toml"), ("run2.csv", "run2.toml"), ("mill_bag", "mill_bag.toml")):
        row, want = rows[name], replay(season / name, season / sidecar, ds).report
        assert row["outcome"] == want["outcome"] and row["meta"].endswith(sidecar)
        assert float(row["theta"]) == pytest.approx(want["theta"], rel=1e-5)
        assert float(row["polarization"]) == pytest.approx(want["window"]["polarization"], rel=1e-5)
        assert row["predicted"] == want["grid"]["predicted"] and row["agreement"] == want["grid"]["agreement"]
        assert int(row["replicas"]) == want["grid"]["replicas"]
        assert row["cells"].count("w=") == len(want["grid"]["cells"])
        assert row["warnings"] == " | ".join(want["warnings"])
    assert rows["run1.csv"]["outcome"] == "mill" and rows["run2.csv"]["outcome"] == "flock"
    assert rows["run2.csv"]["gamma_slope"] not in ("", "not defined")
    # the figure places each replayed experiment at its (lam, theta) on the grid's outcome map
    png = table.parent / "season_map.png"
    assert png.stat().st_size > 10_000 and (table.parent / "season_map.pdf").exists()
    ax = seen["season_map"]
    from matplotlib.collections import PathCollection

    placed = np.concatenate([c.get_offsets() for c in ax.collections if isinstance(c, PathCollection)])
    want = sorted((float(rows[n]["lam"]), float(rows[n]["theta"])) for n in rows if n != "broken.csv")
    np.testing.assert_allclose(sorted(map(tuple, placed.tolist())), want, rtol=1e-5)


def test_meta_given_once_applies_to_every_log(grid, tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    shutil.copy(DATA / "mill_long.csv", a)
    shutil.copy(DATA / "mill_long.csv", b)
    table, out = tmp_path / "t.csv", tmp_path / "reports"
    args = ["replay", str(a), str(b), "--meta", str(DATA / "mill.toml"), "--grid", str(grid), "--table", str(table)]
    assert main(args + ["--out", str(out)]) == 0
    rows = _rows(table)
    assert sorted(rows) == ["a.csv", "b.csv"] and {r["meta"] for r in rows.values()} == {str(DATA / "mill.toml")}
    assert rows["a.csv"]["outcome"] == rows["b.csv"]["outcome"] == "mill"
    assert (out / "a.csv" / "report.json").exists() and (out / "b.csv" / "replay_com_tracks.png").exists()
    assert "table: " in capsys.readouterr().out


def test_log_without_its_sidecar_is_an_error(tmp_path, capsys):
    shutil.copy(DATA / "mill_long.csv", tmp_path / "lonely.csv")
    assert main(["replay", str(tmp_path / "lonely.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "sweepengine: error: lonely.csv: no sidecar: give --meta, or put lonely.toml beside it"
    assert main(["replay", str(tmp_path / "lonely.csv"), str(tmp_path / "lonely.csv"), "--table", "x.csv"]) == 2
    assert "lonely.csv: no sidecar" in capsys.readouterr().err
