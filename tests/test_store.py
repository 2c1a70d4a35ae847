"""A small campaign end to end: the store's layout in xarray, and its values against the engine.

The store is opened with plain ``xarray.open_zarr`` (and ``open_campaign``); its dims, coords and
attrs follow the store contract, and the cells equal a direct ``engine.simulate`` of the same
cells (same parameters, the stored cell seeds) bit for bit on CPU.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sweepengine import store as st
from sweepengine.campaign import load_campaign, parse_campaign
from sweepengine.engine import simulate
from sweepengine.features import FEATURE_NAMES
from sweepengine.geometry import GEOMETRY_CONVENTION
from sweepengine.grid import batch_kwargs, cell_seeds
from sweepengine.runner import run_campaign
from sweepengine.specs import CollisionBatch

DATA = Path(__file__).parent / "data" / "campaigns"
TINY = DATA / "tiny.toml"
GRID = ("theta", "lam", "C", "l", "alpha", "N", "seed")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    spec = load_campaign(TINY)
    path = tmp_path_factory.mktemp("e2e") / "tiny.zarr"
    report = run_campaign(spec, path, progress=False, log=lambda s: None)
    assert report.cells_done == report.cells_total == 12
    return spec, path


def test_layout_in_plain_xarray(tiny):
    spec, path = tiny
    ds = xr.open_zarr(path)
    assert tuple(ds.final.dims) == GRID + ("feature",)
    assert tuple(ds.series.dims) == GRID + ("time", "feature")
    assert tuple(ds.diverged.dims) == GRID and ds.diverged.dtype == bool
    assert tuple(ds.relax_residual.dims) == GRID + ("swarm",)
    assert ds.cell_seed.dtype == np.uint64 and ds.unit_done.dims == ("unit",)
    assert ds.final.dtype == np.float32 and ds.series.dtype == np.float32
    np.testing.assert_array_equal(ds.theta, [0.0, 0.2])
    np.testing.assert_array_equal(ds.lam, [0.3, 2.0, 6.0])
    np.testing.assert_array_equal(ds.N, [5])
    assert ds.N.dtype == np.int64
    np.testing.assert_array_equal(ds.seed, [0, 1])
    np.testing.assert_allclose(ds.time, np.arange(21.0))
    assert tuple(ds.feature.values) == FEATURE_NAMES and list(ds.swarm.values) == ["A", "B"]
    assert bool(ds.unit_done.all()) and ds.unit_done.size == 6
    a = ds.attrs
    assert (
        a["campaign_hash"] == spec.campaign_hash and parse_campaign(a["campaign"]).campaign_hash == spec.campaign_hash
    )
    assert a["geometry"] == GEOMETRY_CONVENTION and a["fixed"]["beta"] == 5.0 and a["fixed"]["D"] == 12.0
    assert a["device"] == "cpu" and a["device_name"] and a["warp_version"].startswith("1.")
    assert a["code_version"] and a["created"] and a["feature_names"] == list(FEATURE_NAMES)
    from sweepengine.provenance import source_digest

    assert a["source_digest"] == source_digest() and len(a["source_digest"]) == 16
    # the final record is the series' last save point
    np.testing.assert_array_equal(ds.final.values, ds.series.values[..., -1, :])
    # open_campaign gives the same, lazily
    lazy = st.open_campaign(path)
    assert lazy.identical(ds) and lazy.final.chunks is not None


def test_values_equal_a_direct_engine_call(tiny):
    spec, path = tiny
    ds = xr.open_zarr(path)
    # three cells picked across the grid, run as one direct engine batch in another order
    picks = [(1, 2, 0, 0, 0, 0, 1), (0, 0, 0, 0, 0, 0, 0), (1, 1, 0, 0, 0, 0, 0)]
    flat = np.array([np.ravel_multi_index(p, spec.shape) for p in picks])
    seeds = ds.cell_seed.values.reshape(-1)[flat]
    np.testing.assert_array_equal(seeds, cell_seeds(spec).reshape(-1)[flat])
    kw = batch_kwargs(spec, flat, seeds)
    assert list(kw["theta"]) == [0.2, 0.0, 0.2] and list(kw["lam_a"]) == [6.0, 0.3, 2.0]
    direct = simulate(CollisionBatch(**kw))
    for k, p in enumerate(picks):
        np.testing.assert_array_equal(ds.series.values[p], direct.features[k])
        np.testing.assert_array_equal(ds.final.values[p], direct.final[k])
        assert ds.diverged.values[p] == direct.diverged[k]
        np.testing.assert_array_equal(ds.relax_residual.values[p], direct.relax_residual[k])
    # and the run did something physical: the low-coupling head-on swarms pass through each other
    sep = ds.final.sel(feature="separation").values
    assert sep[0, 0].min() > 5.0


def test_analysis_group_never_touches_raw_results(tiny, tmp_path):
    _, path = tiny
    raw = xr.open_zarr(path).load()
    result = xr.Dataset({"fraction": (("lam",), np.array([0.0, 0.5, 1.0]))}, coords={"lam": raw.lam.values})
    st.write_analysis(path, result)
    back = st.open_analysis(path)
    np.testing.assert_array_equal(back.fraction, [0.0, 0.5, 1.0])
    st.write_analysis(path, result * 2)  # replaces the group only
    np.testing.assert_array_equal(st.open_analysis(path).fraction, [0.0, 1.0, 2.0])
    assert st.open_campaign(path).load().identical(raw)
    with pytest.raises(ValueError, match="root"):
        st.write_analysis(path, result, group="")
    with pytest.raises(ValueError, match="variable of the raw results"):
        st.write_analysis(path, result, group="final")
    with pytest.raises(st.StoreError, match="no analysis group"):
        st.open_analysis(path, group="nothing")


def test_open_campaign_refuses_non_stores(tmp_path):
    with pytest.raises(st.StoreError, match="not a sweepengine campaign store"):
        st.open_campaign(tmp_path)
    with pytest.raises(st.StoreError):
        st.open_campaign(tmp_path / "missing.zarr")


def test_snapshots_and_asymmetric_axes(tmp_path):
    text = (
        TINY.read_text()
        .replace("N = 5", "N = 4\nN_B = [3, 6]")
        .replace("lam = [0.3, 2.0, 6.0]", "lam = [2.0]")
        .replace("theta = [0.0, 0.2]", "theta = [0.1]")
        .replace("relax_iterations = 500", "relax_iterations = 500\nsnapshot_interval = 5.0")
    )
    spec = parse_campaign(text)
    path = tmp_path / "snap.zarr"
    run_campaign(spec, path, progress=False, log=lambda s: None)
    ds = xr.open_zarr(path)
    assert tuple(ds.snapshot_x.dims) == GRID[:-1] + ("N_B", "seed", "snap_time", "agent", "xy")
    assert ds.agent.size == 10 and list(ds.snap_time.values) == [0.0, 5.0, 10.0, 15.0, 20.0]
    x = ds.snapshot_x.values[0, 0, 0, 0, 0, 0]  # [N_B, seed, snap, agent, xy]
    assert np.isfinite(x[0, :, :, :7]).all() and np.isnan(x[0, :, :, 7:]).all()  # 4 + 3 agents, rest padding
    assert np.isfinite(x[1]).all()  # 4 + 6 agents
    # the snapshot at T is the state whose features are the final record
    from sweepengine.features import feature_record, swarm_labels

    rec = feature_record(x[1, :, -1], ds.snapshot_v.values[0, 0, 0, 0, 0, 0, 1, :, -1], swarm_labels(4, 6))
    np.testing.assert_allclose(rec[:, :12], ds.final.values[0, 0, 0, 0, 0, 0, 1][:, :12], rtol=1e-4, atol=1e-4)


def test_source_digest_follows_the_code_not_git(tmp_path):
    """Two copies of the packages give one digest; a one-byte change or a renamed file changes it;
    files outside the simulation packages do not count."""
    import shutil

    from sweepengine.provenance import SOURCE_PACKAGES, source_digest

    repo = Path(__file__).resolve().parent.parent
    a, b = tmp_path / "a", tmp_path / "b"
    for root in (a, b):
        for package in SOURCE_PACKAGES:
            shutil.copytree(repo / package, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    assert source_digest(a) == source_digest(b) == source_digest()
    (b / "README.md").write_text("not code")
    assert source_digest(b) == source_digest(a)
    f = b / "kernels" / "collide.py"
    f.write_bytes(f.read_bytes() + b" ")
    assert source_digest(b) != source_digest(a)
    f.write_bytes(f.read_bytes()[:-1])
    assert source_digest(b) == source_digest(a)
    f.rename(b / "kernels" / "collide2.py")
    assert source_digest(b) != source_digest(a)


def run_installed(site: Path, code: str, cwd: Path) -> str:
    """stdout of ``code`` (with ``p`` = sweepengine.provenance) in a fresh Python that imports the
    package from ``site`` only (-P: not from the checkout); PATH passed, so git is found."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-P", "-c", "import sweepengine.provenance as p; " + code], cwd=cwd,
                       env={"PYTHONPATH": str(site), "PATH": os.environ["PATH"]},
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_source_digest_is_the_same_for_the_installed_layout(tmp_path):
    """Installed, kernels/ and analysis/ sit inside the sweepengine package (setup.py maps them): the
    running package's digest there equals the checkout's, and analysis/ still does not count."""
    import shutil

    from sweepengine.provenance import source_digest

    repo = Path(__file__).resolve().parent.parent
    site = tmp_path / "site"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(repo / "sweepengine", site / "sweepengine", ignore=ignore)
    shutil.copytree(repo / "kernels", site / "sweepengine" / "kernels", ignore=ignore)
    shutil.copytree(repo / "analysis", site / "sweepengine" / "analysis", ignore=ignore)

    def installed_digest() -> str:
        out = run_installed(site, "print(p.__file__); print(p.source_digest())", tmp_path)
        where, digest = out.split()
        assert Path(where).resolve().is_relative_to(site.resolve())  # the copy ran, not the checkout
        return digest

    assert installed_digest() == source_digest(repo) == source_digest()
    (site / "sweepengine" / "analysis" / "fits.py").write_text("# analysis is not simulation code\n")
    assert installed_digest() == source_digest(repo)
    f = site / "sweepengine" / "kernels" / "collide.py"
    f.write_bytes(f.read_bytes() + b" ")
    assert installed_digest() != source_digest(repo)


def test_code_version_of_an_install_inside_another_repository(tmp_path):
    """A plain install in a venv inside the user's own git repository reports the commit it was
    built from (BUILD_COMMIT, setup.py), never the user's repository's HEAD; without that file,
    'unknown'. The checkout itself reports its own HEAD."""
    import shutil
    import subprocess

    from sweepengine.provenance import code_version

    repo = Path(__file__).resolve().parent.parent
    user = tmp_path / "user-project"
    git = ["git", "-C", str(user), "-c", "user.name=test", "-c", "user.email=test@example.org"]
    user.mkdir()
    (user / "notes.txt").write_text("the user's own work\n")
    for args in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "user"]):
        subprocess.run(git + args, check=True, capture_output=True)
    user_sha = subprocess.run(git + ["rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    site = user / ".venv" / "lib" / "site-packages"
    shutil.copytree(repo / "sweepengine", site / "sweepengine", ignore=shutil.ignore_patterns("__pycache__"))

    def installed_version() -> str:
        return run_installed(site, "print(p.code_version())", tmp_path).strip()

    (site / "sweepengine" / "BUILD_COMMIT").unlink(missing_ok=True)
    assert installed_version() == "unknown"
    (site / "sweepengine" / "BUILD_COMMIT").write_text("0123abcd\n")
    assert installed_version() == "0123abcd" != user_sha
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # this checkout (CI's clone) reports its own HEAD
        assert code_version().split("+")[0] == head.stdout.strip()


def test_a_search_round_is_the_group_xarray_to_zarr_writes(tmp_path):
    """``write_search_round`` encodes the round with zarr in memory and writes its files; the
    reference is xarray's own ``Dataset.to_zarr`` of the same arrays, with the store's chunks and
    record codec: the same metadata file for file (dimension names, fill values, codecs, chunks),
    and ``xr.open_zarr`` reads both as identical datasets, dtypes, attributes and NaN included."""
    import json

    rng = np.random.default_rng(5)
    S, K, F = 300, 41, len(FEATURE_NAMES)  # 300: chunks of ROUND_RUN_CHUNK with a partial last one
    series = rng.standard_normal((S, K, F)).astype(np.float32)
    series[7, 3:] = np.nan  # a diverged record
    data = {
        "cell": (("run",), rng.integers(0, 64, S)),
        "lam": (("run",), rng.random(S)),
        "seed": (("run",), rng.integers(0, 2**63, S, dtype=np.uint64)),
        "outcome": (("run",), rng.integers(0, 5, S).astype(np.int8)),
        "diverged": (("run",), rng.random(S) < 0.1),
        "exit_time": (("run",), np.where(rng.random(S) < 0.5, np.nan, 80.0).astype(np.float32)),
        "flock_radius": (("run", "swarm"), rng.random((S, 2)).astype(np.float32)),
        "series": (("run", "time", "feature"), series),
        "time": (("time",), np.arange(K) * 1.0),
    }
    attrs = {"round": 3, "started": 1.5, "integrate_seconds": 0.25}
    path = tmp_path / "s.zarr"
    st.create_search_store(path, {"campaign": "x"})
    st.write_search_round(path, 0, data, attrs)
    ours = path / "rounds" / "0000"
    reference = tmp_path / "reference.zarr"
    ds = xr.Dataset({k: (dims, v) for k, (dims, v) in data.items()}, attrs=attrs)
    chunk = min(st.ROUND_RUN_CHUNK, S)
    encoding = {k: {"chunks": (chunk, *v.shape[1:])} for k, v in ds.data_vars.items() if v.ndim >= 2}
    encoding["series"]["compressors"] = st.RECORD_CODECS
    ds.to_zarr(reference, zarr_format=3, consolidated=False, encoding=encoding)
    files = sorted(p.relative_to(reference) for p in reference.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(ours) for p in ours.rglob("*") if p.is_file())
    for f in files:
        if f.name == "zarr.json":
            assert json.loads((ours / f).read_text()) == json.loads((reference / f).read_text()), f
    a, b = xr.open_zarr(ours, consolidated=False).load(), xr.open_zarr(reference, consolidated=False).load()
    xr.testing.assert_identical(a, b)
    assert all(a[k].dtype == b[k].dtype == np.asarray(data[k][1]).dtype for k in data)
    assert np.isnan(a["series"].values[7, 3:]).all() and a.attrs == attrs
