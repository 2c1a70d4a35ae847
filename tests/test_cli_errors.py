"""The command line as a newcomer meets it: every refusal is one line naming the flag, key or path
(exit 2, no traceback), a closed pipe ends quietly, and ``status`` / ``--dry-run`` know search
campaigns too. Real stores on disk; ``main`` in-process except where a real pipe is needed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sweepengine.campaign import load_campaign
from sweepengine.cli import EXIT_BROKEN_PIPE, main
from sweepengine.runner import run_campaign
from tests.test_search import SEARCH, stored  # noqa: F401 (a fixture)

ROOT = Path(__file__).resolve().parent.parent
TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"


@pytest.fixture(scope="module")
def grid_store(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "tiny.zarr"
    run_campaign(load_campaign(TINY), path, progress=False, log=lambda s: None)
    return path


@pytest.fixture(scope="module")
def search_store(stored) -> tuple[Path, Path]:  # noqa: F811 (the imported fixture)
    """(campaign file, store) of tests/test_search.py's finished tiny search (T = 2)."""
    folder, store = stored
    return folder / "good.toml", store


def one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("sweepengine: error: ") and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["run", "--store", "x.zarr", "--workers", "0"], "--workers"),
        (["run", "--store", "x.zarr", "--max-units", "-1"], "--max-units"),
        (["analyze", "x.zarr", "--late-fraction", "abc"], "--late-fraction"),
        (["run"], "--store"),
        (["nosuchverb"], "nosuchverb"),
    ],
)
def test_argparse_errors_are_one_line_with_a_pointer_to_help(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    one_line_error(capsys, needle, "--help)")
    assert not list(tmp_path.iterdir())


def test_a_bad_threshold_names_the_flag(grid_store, capsys):
    assert main(["analyze", str(grid_store), "--late-fraction", "-1"]) == 2
    one_line_error(capsys, "--late-fraction must be a positive finite number")


def test_plot_and_replay_refuse_an_out_that_is_a_file(grid_store, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    assert main(["plot", str(grid_store), "--out", str(afile)]) == 2
    one_line_error(capsys, f"--out {afile}: exists and is not a folder")
    logs = Path(__file__).parent / "data" / "replay"
    log = next(iter(sorted(logs.glob("*.csv"))))
    assert main(["replay", str(log), "--meta", str(next(iter(sorted(logs.glob("*.toml"))))), "--out", str(afile)]) == 2
    one_line_error(capsys, "--out", "not a folder")
    assert main(["plot", str(grid_store), "--out", str(afile / "below")]) == 2
    one_line_error(capsys, "cannot be made", "is not a folder")
    assert afile.read_text() == "not a folder"


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_plot_into_a_folder_that_cannot_be_made_is_one_line(grid_store, capsys):
    assert main(["plot", str(grid_store), "--out", "/proc/sweepengine-nope"]) == 2
    one_line_error(capsys, "/proc/sweepengine-nope")


def test_a_store_in_a_missing_folder_is_refused_before_anything_runs(tmp_path, capsys):
    target = tmp_path / "no" / "such" / "x.zarr"
    assert main(["run", str(TINY), "--store", str(target), "--no-progress"]) == 2
    err = one_line_error(capsys, f"{target}: cannot be created: the folder {target.parent} does not exist")
    assert ".creating" not in err and not (tmp_path / "no").exists()


def test_a_misspelt_table_lists_search_among_the_known_keys(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.read_text().replace("[run]", "[serch]\nreplicas = 4\n\n[run]"))
    assert main(["run", str(bad), "--store", str(tmp_path / "x.zarr")]) == 2
    one_line_error(capsys, "serch: unknown key", "search")


def test_a_closed_pipe_ends_quietly(grid_store):
    """``sweepengine status S | head -0``: the reader is gone before the first write (its end
    of the pipe closed before the process starts), so every write fails with EPIPE."""
    read, write = os.pipe()
    os.close(read)
    try:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"} | {"PYTHONPATH": str(ROOT)}
        cmd = [sys.executable, "-m", "sweepengine", "status", str(grid_store)]  # stdout block-buffered
        done = subprocess.run(cmd, stdout=write, stderr=subprocess.PIPE, text=True, env=env, timeout=120)
    finally:
        os.close(write)
    assert done.returncode == EXIT_BROKEN_PIPE, done.stderr
    assert done.stderr == ""


def test_status_of_a_search_store(search_store, capsys):
    _, store = search_store
    capsys.readouterr()
    assert main(["status", str(store)]) == 0
    out = capsys.readouterr().out
    assert "search campaign search-test" in out and "rounds: " in out and "collisions stored" in out
    assert "finished" in out and "not finished" not in out
    from sweepengine.engine import device_name

    assert f"device cpu ({device_name('cpu')})," in out  # the store records the device's name


def test_a_round_in_the_making_is_outside_the_store(tmp_path):
    """A search stages each round beside its store and renames it in; readers and analyze's
    metadata consolidation never see it, and a round added after analyze is listed too."""
    import xarray as xr

    from sweepengine.analysis.classify import classify
    from sweepengine.search import load_search, run_search

    campaign = tmp_path / "search.toml"
    campaign.write_text(SEARCH.replace("replicas = 4", "replicas = 2\nmax_rounds = 3"))  # T = 100: rounds
    spec = load_search(campaign)
    store = tmp_path / "s.zarr"
    run_search(spec, store, classify, max_new_rounds=1, log=lambda s: None)
    assert main(["analyze", str(store)]) == 0  # consolidates the root's metadata
    report = run_search(spec, store, classify, log=lambda s: None)
    assert report.rounds == 3
    assert not [p for p in (store / "rounds").iterdir() if not p.name.isdigit() and p.name != "zarr.json"]
    tree = xr.open_datatree(store, engine="zarr")  # default arguments: the consolidated listing
    assert sorted(tree["rounds"].children) == [f"{r:04d}" for r in range(report.rounds)]


def test_dry_run_of_a_search_estimates_and_creates_nothing(search_store, tmp_path, capsys):
    campaign, _ = search_store
    target = tmp_path / "dry.zarr"
    capsys.readouterr()
    assert main(["run", str(campaign), "--store", str(target), "--dry-run"]) == 0
    out = capsys.readouterr().out
    # one cell, bisection on the CPU from the whole range [0.1, 3] to rel_tol 0.1: every round
    # halves the log-width, ln 30 = 3.40 to <= ln 1.1 = 0.095 in ceil(log2(35.7)) = 6 rounds;
    # 4 replicas x 1 point per round = 24 collisions (round 0 does not run the range's ends)
    assert "cells: 1" in out and "about 6 rounds" in out and "about 24 collisions" in out, out
    assert not target.exists()


def test_threshold_flags_are_refused_for_a_search_store(search_store, capsys):
    _, store = search_store
    assert main(["analyze", str(store), "--late-fraction", "0.3"]) == 2
    one_line_error(capsys, "--late-fraction: not available for a search store")


def test_analyze_says_why_the_collapse_has_no_spread_or_fit(grid_store, capsys):
    """The tiny campaign has one N, one C and one l: one collapse point, so neither a spread nor a
    power law; the summary says so instead of a bare nan / null."""
    capsys.readouterr()
    assert main(["analyze", str(grid_store)]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("collapse spread"))
    assert "nan" in line and "null" in line
    assert "no spread: it needs two finite lam_min at one C/l" in line and "no power-law fit" in line


def test_plot_from_a_group_the_store_lacks_warns(grid_store, tmp_path, capsys):
    capsys.readouterr()
    assert main(["plot", str(grid_store), "--out", str(tmp_path / "f"), "--group", "nosuch"]) == 0
    assert "--group nosuch: not in the store" in capsys.readouterr().err


def test_ctrl_c_during_a_search_keeps_its_rounds_and_says_how_to_resume(tmp_path):
    """A real SIGINT to a real search process after its first round: exit 130, one warning line
    with the resume command, the whole rounds kept; the same command then finishes the search.
    The process starts with SIGINT ignored, as a background job of a shell script does (it once
    then ran to the end: Python installs no KeyboardInterrupt handler over an inherited SIG_IGN)."""
    import functools
    import signal
    import time

    campaign = tmp_path / "search.toml"
    campaign.write_text(SEARCH)  # T = 100: rounds of a few seconds each on a CPU
    store = tmp_path / "s.zarr"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sweepengine", "run", str(campaign), "--store", str(store)]
    ignored = functools.partial(signal.signal, signal.SIGINT, signal.SIG_IGN)
    proc = subprocess.Popen(
        cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ignored
    )
    deadline = time.time() + 300
    while proc.poll() is None and not (store / "rounds" / "0000").exists() and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the search ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and f"to resume, run: sweepengine run {campaign} --store {store}" in err
    kept = sorted(p.name for p in (store / "rounds").iterdir() if p.name.isdigit())
    assert kept and kept[0] == "0000"
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"resuming after {len(kept)} stored round(s)" in again.stdout
    assert "collisions in" in again.stdout


def test_running_a_finished_search_again_says_it_is_complete(search_store, capsys):
    campaign, store = search_store
    capsys.readouterr()
    assert main(["run", str(campaign), "--store", str(store)]) == 0
    out = capsys.readouterr().out
    assert "search already complete" in out and "resuming" not in out


def test_replay_of_a_missing_log_names_the_log_not_its_sidecar(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nonexist.csv")]) == 2
    one_line_error(capsys, "nonexist.csv: no such log file or folder")


def test_a_start_with_overlapping_flocks_is_warned_about(tmp_path, capsys):
    """D below the two flocks' radii: every swarm pair is mixed from the first step. The run warns
    with the count, which the stored t = 0 separation and flock radii confirm; the default D
    (12, radii ~1) gives no warning."""
    import xarray as xr

    from sweepengine.features import INDEX

    close = tmp_path / "close.toml"
    close.write_text(TINY.read_text().replace("D = 12.0", "D = 1.0"))
    for campaign, store in ((TINY, tmp_path / "far.zarr"), (close, tmp_path / "close.zarr")):
        capsys.readouterr()
        assert main(["run", str(campaign), "--store", str(store), "--no-progress"]) == 0
        err = capsys.readouterr().err
        ds = xr.open_zarr(store)
        sep0 = ds["series"].isel(time=0, feature=INDEX["separation"]).values
        radii = ds["flock_radius"].values
        n = int(np.sum(sep0 < radii[..., 0] + radii[..., 1]))
        if campaign == TINY:
            assert n == 0 and "flocks overlapping" not in err
        else:
            assert n == sep0.size and f"{n} of the {n} cells written started with the two flocks overlapping" in err


def test_a_search_with_overlapping_flocks_is_warned_about(tmp_path, caplog):
    """The search warns like a grid run: D = 1 puts the two N = 10 flocks (radii ~1) on top of
    each other, and the warning counts every collision of the round, as the stored t = 0
    separations and flock radii say."""
    import xarray as xr

    from sweepengine.analysis.classify import classify
    from sweepengine.features import INDEX
    from sweepengine.search import load_search, run_search

    for D, expect in ((25.0, False), (1.0, True)):
        campaign = tmp_path / f"search-{D}.toml"
        campaign.write_text(SEARCH.replace("D = 25.0", f"D = {D}").replace("T = 100.0", "T = 2.0"))
        store = tmp_path / f"s-{D}.zarr"
        caplog.clear()
        run_search(load_search(campaign), store, classify, max_new_rounds=1, log=lambda s: None)
        r0 = xr.open_zarr(store, group="rounds/0000", consolidated=False)
        sep0 = r0["series"].isel(time=0, feature=INDEX["separation"]).values
        radii = r0["flock_radius"].values
        n = int(np.sum(sep0 < radii[..., 0] + radii[..., 1]))
        warned = [r.getMessage() for r in caplog.records if "flocks overlapping" in r.getMessage()]
        if expect:
            assert n == sep0.size and warned == [f"{store}: {n} of the {n} collisions run started with the two "
                                                 "flocks overlapping (centre distance below the sum of their radii): "
                                                 "no collision from apart there; raise [fixed].D"]  # fmt: skip
        else:
            assert n == 0 and not warned


@pytest.mark.parametrize("kind", ["grid", "search"])
def test_a_cuda_device_on_a_machine_without_one_is_one_line(kind, tmp_path, capsys):
    """--device cuda:0 without a GPU: exit 2 before a store exists, one line naming the flag and
    why (Warp's own driver warning held back); from the campaign file it names [run] device."""
    from sweepengine.engine import cuda_device_count

    if cuda_device_count() > 0:
        pytest.skip("Warp sees a CUDA device here")
    campaign = tmp_path / "c.toml"
    campaign.write_text(TINY.read_text() if kind == "grid" else SEARCH)
    store = tmp_path / "s.zarr"
    capsys.readouterr()
    assert main(["run", str(campaign), "--store", str(store), "--device", "cuda:0"]) == 2
    err = one_line_error(capsys, "--device: device='cuda:0' is not available here (Warp sees: cpu")
    assert "CUDA warning" not in err and not store.exists()
    text = campaign.read_text()
    cuda = 'device = "cuda:0"'
    campaign.write_text(text.replace('device = "cpu"', cuda) if "device =" in text else f"{text}{cuda}\n")
    assert main(["run", str(campaign), "--store", str(store)]) == 2
    one_line_error(capsys, "[run] device: device='cuda:0' is not available here")
    assert not store.exists()
