"""Malformed logs and sidecars are rejected with one line naming the line or field, exit status 2.

Each case edits a copy of a real fixture (tests/data/replay) in one way and runs the replay verb
(``sweepengine.cli.main``, the ``sweepengine replay`` verb); one case goes through a real subprocess.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sweepengine.cli import EXIT_BROKEN_PIPE, main

DATA = Path(__file__).parent / "data" / "replay"
ROOT = Path(__file__).resolve().parents[1]


def _lines(name: str) -> list[str]:
    return (DATA / name).read_text().splitlines()


def _row(lines: list[str], agent: str, k: int = 0) -> int:
    """Index of the k-th data row of ``agent`` in a long CSV."""
    return [i for i, s in enumerate(lines) if f",{agent}," in s][k]


def long_csv(edit):
    def make(tmp: Path) -> tuple[Path, Path]:
        lines = _lines("mill_long.csv")
        edit(lines)
        (tmp / "log.csv").write_text("\n".join(lines) + "\n")
        shutil.copy(DATA / "mill.toml", tmp / "meta.toml")
        return tmp / "log.csv", tmp / "meta.toml"

    return make


def vicon(edit):
    def make(tmp: Path) -> tuple[Path, Path]:
        lines = _lines("mill_vicon.csv")
        edit(lines)
        (tmp / "log.csv").write_text("\n".join(lines) + "\n")
        shutil.copy(DATA / "mill_virtual.csv", tmp / "mill_virtual.csv")
        shutil.copy(DATA / "mill_vicon.toml", tmp / "meta.toml")
        return tmp / "log.csv", tmp / "meta.toml"

    return make


def sidecar(old: str, new: str, base: str = "mill.toml", log: str = "mill_long.csv"):
    def make(tmp: Path) -> tuple[Path, Path]:
        text = (DATA / base).read_text()
        assert old in text
        (tmp / "meta.toml").write_text(text.replace(old, new, 1))
        src = DATA / log
        if src.is_dir():
            shutil.copytree(src, tmp / src.name)
        else:
            shutil.copy(src, tmp / src.name)
        return tmp / src.name, tmp / "meta.toml"

    return make


def _set(i: int, text: str):
    return lambda lines: lines.__setitem__(i, text)


def _replace_in_row(agent: str, k: int, old: str, new: str):
    def edit(lines):
        i = _row(lines, agent, k)
        lines[i] = lines[i].replace(old, new, 1)

    return edit


def _swap_rows(agent: str, k: int):
    def edit(lines):
        i, j = _row(lines, agent, k), _row(lines, agent, k + 1)
        ti, tj = lines[i].split(",", 1)[0], lines[j].split(",", 1)[0]
        lines[i], lines[j] = tj + "," + lines[i].split(",", 1)[1], ti + "," + lines[j].split(",", 1)[1]

    return edit


def _scale_positions(lines):
    for i, s in enumerate(lines):
        parts = s.split(",")
        if len(parts) == 7 and parts[4] and parts[0][0].isdigit():
            lines[i] = ",".join(parts[:4] + [f"{1000 * float(p):.1f}" for p in parts[4:]])


CASES = [
    ("long: bad header", long_csv(_set(1, "0.0,cf1,A,real,1,2,3")), r"mill_long|log\.csv line 2: bad header"),
    ("long: unknown column", long_csv(_set(1, "time,agent,swarm,kind,x,y,height")), r"line 2: bad header: unknown"),
    ("long: duplicate column", long_csv(_set(1, "time,agent,swarm,kind,x,z,z")), r"line 2: bad header: duplicate"),
    ("long: missing y", long_csv(lambda ls: ls.__setitem__(1, "time,agent,swarm,kind,x,z")), r"line 2: missing col"),
    ("long: unknown agent", long_csv(_replace_in_row("cf2", 7, ",cf2,", ",cf9,")), r"line \d+: unknown agent 'cf9'"),
    ("long: time backwards", long_csv(_swap_rows("cf1", 40)), r"agent 'cf1', line \d+: time .* is not after"),
    ("long: not a number", long_csv(_replace_in_row("vb3", 5, ",virtual,", ",virtual,abc")), r"line \d+, column"),
    ("long: bad swarm", long_csv(_replace_in_row("vb1", 3, ",B,", ",C,")), r"line \d+, column 'swarm': expected"),
    ("long: mm data read as m", long_csv(_scale_positions), r"wrong units\? positions span"),
    ("long: extra field", long_csv(_replace_in_row("vb2", 9, ",virtual,", ",virtual,,")), r"line \d+: expected 7"),
    ("vicon: bad header", vicon(_set(0, "Joints")), r"line 1: bad header: expected Objects"),
    (
        "vicon: wrong units",
        vicon(lambda ls: ls.__setitem__(4, ls[4].replace("mm", "in", 1))),
        r"line 5, column 'cf1 TX': unknown length unit 'in' \(expected m, cm, mm\)",
    ),
    (
        "vicon: missing columns",
        vicon(lambda ls: ls.__setitem__(3, ls[3].replace("TZ", "QZ", 1))),
        r"line 4: missing col",
    ),
    ("vicon: frame order", vicon(lambda ls: ls.__setitem__(50, "1010" + ls[50][4:])), r"line 51: non-monotonic time"),
    ("vicon: unknown object", vicon(lambda ls: ls.__setitem__(2, ls[2].replace("cf4:cf4", "cf8:cf8"))), r"line 3: unk"),
    ("vicon: bad frame rate", vicon(_set(1, "fast")), r"line 2, column 'frame rate': not a number"),
    ("sidecar: unit", sidecar('format = "long_csv"', 'format = "long_csv"\nlength_unit = "ft"'), r"log\.length_unit"),
    ("sidecar: missing l_a", sidecar("l_a = 0.5\n", ""), r"params\.l_a is missing"),
    ("sidecar: bad beta", sidecar("beta = 10.0", "beta = -10.0"), r"params\.beta must be > 0"),
    ("sidecar: bad swarm", sidecar('[agents.vb1]\nswarm = "B"', '[agents.vb1]\nswarm = "Z"'), r"agents\.vb1\.swarm"),
    ("sidecar: alpha 0, no tau", sidecar("alpha = 2.0", "alpha = 0.0"), r"params\.alpha = 0 needs replay\.tau"),
    ("sidecar: bad toml", sidecar("[params]", "[params"), r"meta\.toml: not valid TOML"),
    (
        "bag: unknown agent",
        sidecar('[agents.vb5]\nswarm = "B"\nreal = false\n', "", "mill_bag.toml", "mill_bag"),
        r"topic '/tf' message 1: unknown agent 'vb5'",
    ),
    (
        "bag: not a bag",
        sidecar('format = "ros2_bag"', 'format = "ros2_bag"', "mill_bag.toml", "mill_long.csv"),
        r"not a readable ROS 2 bag",
    ),
]


def _run(log: Path, meta: Path, *extra: str) -> int:
    return main(["replay", str(log), "--meta", str(meta), *extra])


@pytest.mark.parametrize("name, make, pattern", CASES, ids=[c[0] for c in CASES])
def test_malformed_log_is_rejected(name, make, pattern, tmp_path, capsys):
    log, meta = make(tmp_path)
    out = tmp_path / "out"
    assert _run(log, meta, "--out", str(out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("sweepengine: error: ")
    assert re.search(pattern, err), err
    assert not out.exists()  # nothing written for a rejected log


def test_valid_copy_is_accepted(tmp_path, capsys):
    """The edits above are what breaks the logs: an unedited copy replays fine."""
    log, meta = long_csv(lambda lines: None)(tmp_path)
    assert _run(log, meta) == 0
    assert "observed outcome: mill" in capsys.readouterr().out


def test_subprocess_exit_status(tmp_path):
    log, meta = long_csv(_swap_rows("cf4", 10))(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "sweepengine", "replay", str(log), "--meta", str(meta)],
        cwd=ROOT, capture_output=True, text=True, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert proc.returncode == 2
    assert re.fullmatch(r"sweepengine: error: log\.csv: agent 'cf4', line \d+: time .*\n", proc.stderr)


def test_alpha_zero_with_a_time_scale_is_accepted(tmp_path, capsys):
    """alpha = 0 is refused only for want of a time scale: with replay.tau it replays."""
    edit = sidecar("sample_interval = 0.1", "sample_interval = 0.1\ntau = 0.5")
    log, meta = edit(tmp_path)
    meta.write_text(meta.read_text().replace("alpha = 2.0", "alpha = 0.0", 1))
    assert _run(log, meta) == 0, capsys.readouterr().err
    assert "observed outcome:" in capsys.readouterr().out


def test_a_table_path_that_is_a_folder_names_the_flag(tmp_path, capsys):
    log, meta = long_csv(lambda lines: None)(tmp_path)
    (tmp_path / "rb").mkdir()
    assert _run(log, meta, "--table", str(tmp_path / "rb")) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"sweepengine: error: --table {tmp_path / 'rb'}: is a folder (give the path of the CSV file to write)"


def test_replay_into_a_closed_pipe_ends_quietly(tmp_path):
    """Unbuffered, replay's report is written inside the command (not at the final flush): EPIPE
    there is the reader leaving, not a file error (exit 141, nothing on stderr)."""
    log, meta = long_csv(lambda lines: None)(tmp_path)
    read, write = os.pipe()
    os.close(read)
    try:
        env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "PYTHONUNBUFFERED": "1"}
        cmd = [sys.executable, "-m", "sweepengine", "replay", str(log), "--meta", str(meta)]
        done = subprocess.run(cmd, cwd=ROOT, stdout=write, stderr=subprocess.PIPE, text=True, env=env, timeout=120)
    finally:
        os.close(write)
    assert done.returncode == EXIT_BROKEN_PIPE, done.stderr
    assert done.stderr == ""
