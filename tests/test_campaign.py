"""Campaign files: parsing, expansion, canonical text, and the malformed-campaign contract.

Every file in tests/data/campaigns/bad/ is rejected by ``sweepengine run`` with exit status 2 and
one stderr line holding the fragment its first line expects, and an existing store is left
byte-identical (every file hashed before and after); no store is created where none was.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sweepengine.campaign import QUICKSTART, CampaignError, default_campaign, load_campaign, parse_campaign
from sweepengine.cli import main
from sweepengine.grid import cell_seeds, make_grid
from sweepengine.runner import pack_units

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data" / "campaigns"
BAD = sorted((DATA / "bad").glob("*.toml"))
TINY = DATA / "tiny.toml"


def tree_hash(path: Path) -> dict[str, str]:
    """sha256 of every file under ``path``, by relative name."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def existing_store(tmp_path_factory) -> Path:
    """A finished store of the tiny campaign (the one the malformed files try to write over)."""
    path = tmp_path_factory.mktemp("existing") / "out.zarr"
    assert main(["run", str(TINY), "--store", str(path), "--no-progress"]) == 0
    return path


def test_at_least_twenty_malformed_files():
    assert len(BAD) >= 20


@pytest.mark.parametrize("bad", BAD, ids=[p.stem for p in BAD])
def test_malformed_campaign_is_refused(bad: Path, existing_store: Path, tmp_path: Path, capsys):
    expected = bad.read_text().splitlines()[0].removeprefix("# expect: ")
    before = tree_hash(existing_store)
    fresh = tmp_path / "never.zarr"
    for store in (existing_store, fresh):
        capsys.readouterr()
        assert main(["run", str(bad), "--store", str(store), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert expected in err and str(bad) in err, err
    assert tree_hash(existing_store) == before
    assert not fresh.exists()


def test_malformed_campaign_exit_status_from_a_real_process(tmp_path: Path):
    bad = DATA / "bad" / "00_empty_axis.toml"
    proc = subprocess.run(
        [sys.executable, "-m", "sweepengine", "run", str(bad), "--store", str(tmp_path / "x.zarr")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"sweepengine: error: {bad}: [grid].lam: empty axis"
    assert not (tmp_path / "x.zarr").exists()


def test_other_bad_input_exits_2_and_leaves_store(existing_store: Path, tmp_path: Path, capsys):
    before = tree_hash(existing_store)
    # a different (valid) campaign must not be mixed into the store
    other = tmp_path / "other.toml"
    other.write_text(TINY.read_text().replace("lam = [0.3, 2.0, 6.0]", "lam = [0.3, 2.0, 6.5]"))
    assert main(["run", str(other), "--store", str(existing_store), "--no-progress"]) == 2
    assert "made from a different campaign" in capsys.readouterr().err
    # a device that is not there
    assert main(["run", str(TINY), "--store", str(existing_store), "--device", "cuda:7"]) == 2
    assert "--device" in capsys.readouterr().err
    assert main(["run", str(TINY), "--store", str(existing_store), "--device", "tpu"]) == 2
    # a folder that is not a campaign store
    junk = tmp_path / "junk.zarr"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    assert main(["run", str(TINY), "--store", str(junk)]) == 2
    assert "not a sweepengine campaign store" in capsys.readouterr().err
    assert (junk / "notes.txt").read_text() == "mine" and len(list(junk.iterdir())) == 1
    # a missing campaign file
    assert main(["run", str(tmp_path / "nope.toml"), "--store", str(tmp_path / "n.zarr")]) == 2
    assert "cannot read campaign file" in capsys.readouterr().err
    assert tree_hash(existing_store) == before


def test_axis_forms_expand():
    spec = parse_campaign(
        TINY.read_text()
        .replace("lam = [0.3, 2.0, 6.0]", "lam = {start = 0.1, stop = 10.0, num = 3, log = true}")
        .replace("theta = [0.0, 0.2]", "theta = {start = 0.0, stop = 0.4, num = 5}")
        .replace("N = 5", "N = {start = 10, stop = 40, num = 3, log = true}")
    )
    c = spec.coords()
    np.testing.assert_allclose(c["lam"], [0.1, 1.0, 10.0])
    np.testing.assert_allclose(c["theta"], [0.0, 0.1, 0.2, 0.3, 0.4])
    assert c["N"].tolist() == [10, 20, 40] and c["N"].dtype == np.int64
    assert c["C"].tolist() == [10 / 9] and c["seed"].tolist() == [0, 1]
    assert spec.grid_axes == ("theta", "lam", "C", "l", "alpha", "N", "seed")
    assert spec.shape == (5, 3, 1, 1, 1, 3, 2) and spec.n_cells == 90


def test_asymmetric_axes_go_after_N():
    spec = parse_campaign(TINY.read_text().replace("N = 5", "N = 5\nalpha_B = [1.0, 2.0]\nN_B = [5, 7]"))
    assert spec.grid_axes == ("theta", "lam", "C", "l", "alpha", "N", "N_B", "alpha_B", "seed")


def test_canonical_text_identifies_the_physics():
    spec = load_campaign(TINY)
    again = parse_campaign(spec.canonical)
    assert again.canonical == spec.canonical and again.campaign_hash == spec.campaign_hash
    # cosmetic and how-to-run changes keep the identity; save_every is save_interval in steps
    same = parse_campaign(
        TINY.read_text()
        .replace('name = "tiny"', 'name = "renamed"')
        .replace("systems_per_batch = 4", "systems_per_batch = 1")
        .replace("save_interval = 1.0", "save_every = 20")
        .replace("lam = [0.3, 2.0, 6.0]", "lam = [0.3, 2, 6]")
    )
    assert same.campaign_hash == spec.campaign_hash
    changed = parse_campaign(TINY.read_text().replace("D = 12.0", "D = 13.0"))
    assert changed.campaign_hash != spec.campaign_hash


def test_seeds_depend_on_campaign_and_cell_only():
    spec = load_campaign(TINY)
    seeds = cell_seeds(spec)
    assert seeds.shape == spec.shape and seeds.dtype == np.uint64
    assert len(np.unique(seeds)) == seeds.size
    relaid = parse_campaign(TINY.read_text().replace("cells_per_unit = 2", "cells_per_unit = 1"))
    assert make_grid(relaid).n_units != make_grid(spec).n_units
    assert np.array_equal(cell_seeds(relaid), seeds)
    # a cell's seed is not its position in some list: adding a lam value changes the campaign (all seeds)
    grown = parse_campaign(TINY.read_text().replace("lam = [0.3, 2.0, 6.0]", "lam = [0.3, 2.0, 6.0, 9.0]"))
    assert not np.isin(cell_seeds(grown), seeds).any()


def test_units_tile_the_grid_exactly_once():
    spec = parse_campaign(
        TINY.read_text().replace("cells_per_unit = 2", "cells_per_unit = 5").replace("seeds = 2", "seeds = 3")
    )
    grid = make_grid(spec)
    cells = np.concatenate([grid.unit_cells(u) for u in range(grid.n_units)])
    assert np.array_equal(np.sort(cells), np.arange(grid.n_cells))
    assert grid.chunks[grid.axes.index("seed")] == 3 and grid.chunks[grid.axes.index("lam")] == 1


def test_quickstart_file_is_the_embedded_default():
    assert (ROOT / "campaigns" / "quickstart.toml").read_text() == QUICKSTART
    spec = default_campaign()
    assert spec.axes["N"] == (10,) and spec.seeds == 2 and len(spec.axes["theta"]) == 2
    lam = np.asarray(spec.axes["lam"])
    assert lam.min() < 0.5 < 2.0 < lam.max()  # across lam_min ~ 0.5 (N = 10) into the mill/flock band
    assert math.isclose(spec.axes["C"][0], 10 / 9)


def test_campaign_error_is_one_line():
    with pytest.raises(CampaignError, match=r"^x.toml: \[grid\].lam: empty axis$"):
        parse_campaign(TINY.read_text().replace("lam = [0.3, 2.0, 6.0]", "lam = []"), source="x.toml")


def test_dry_run_prints_size_and_estimate_and_creates_nothing(tmp_path: Path, capsys):
    store = tmp_path / "dry.zarr"
    assert main(["run", "--store", str(store), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "48 cells in 6 units" in out and "store size" in out and "pair-force evaluations" in out and "/s" in out
    assert not store.exists()
    # the quickstart's 48 cells fit one engine batch of 64: a second worker has nothing to run, so
    # the time on 2 processes is the time on 1 (runner.pack_units; the run's own batching)
    one = out.split("at most about ")[1].split(" on ")[0]
    assert main(["run", "--store", str(store), "--dry-run", "--workers", "2"]) == 0
    two = capsys.readouterr().out
    assert "1 engine batch(es)" in two and "of which only 1 can have a batch to run" in two
    assert two.split("at most about ")[1].split(" on ")[0] == one
    spec = load_campaign(TINY)  # 12 cells, 4 per batch: 3 batches, each of the 2 workers busy
    assert len(pack_units(spec, make_grid(spec), list(range(make_grid(spec).n_units)))) == 3


def test_delay_and_noise_axes_go_last_and_default_to_zero():
    text = TINY.read_text().replace("N = 5", "N = 5\nnoise = [0.0, 0.01]\ntau = [0.0, 1.0]")
    spec = parse_campaign(text.replace("relax_iterations = 500", 'relax_iterations = 500\ndelay_scope = "inter"'))
    assert spec.grid_axes == ("theta", "lam", "C", "l", "alpha", "N", "tau", "noise", "seed")
    assert spec.coords()["tau"].tolist() == [0.0, 1.0] and spec.delay_scope == "inter"
    assert parse_campaign(spec.canonical).campaign_hash == spec.campaign_hash
    assert parse_campaign(text).campaign_hash != spec.campaign_hash  # the scope is physics
    # a campaign without them keeps its canonical text (no tau, noise or delay_scope lines)
    plain = load_campaign(TINY)
    assert "tau" not in plain.canonical and "delay_scope" not in plain.canonical
    explicit = parse_campaign(
        TINY.read_text().replace("relax_iterations = 500", 'relax_iterations = 500\ndelay_scope = "all"')
    )
    assert explicit.campaign_hash == plain.campaign_hash


def test_the_block_kernels_agent_limit_is_the_launch_limit_and_serial_takes_more():
    """Campaign validation refuses what the block kernels' launch would refuse mid-run (bad file 43),
    with the launch's own limit; pair_loop = "serial" (a thread per system) takes the same campaign."""
    from sweepengine.campaign import BLOCK_AGENTS, MAX_AGENTS
    from sweepengine.kernels.launch import MAX_BLOCK

    assert BLOCK_AGENTS == MAX_BLOCK < MAX_AGENTS
    text = (DATA / "bad" / "43_block_kernel_too_many_agents.toml").read_text()
    with pytest.raises(CampaignError, match='pair_loop = "all" holds'):
        parse_campaign(text.replace("[run]", '[run]\npair_loop = "all"'))
    spec = parse_campaign(text.replace("[run]", '[run]\npair_loop = "serial"'))
    assert spec.pair_loop == "serial" and max(spec.axes["N"]) == 300
