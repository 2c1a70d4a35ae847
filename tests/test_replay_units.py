"""Unit and scale sanity (issue 14, item 2): wrong declared units are named, --strict makes them fatal.

The fixture log (SI) is replayed with its sidecar claiming mm (a metre log declared as mm) and,
separately, ms (a seconds log declared as ms). The measured free-flight speed and nearest-neighbour
spacing, in model units, are compared with sqrt(alpha/beta) and the model's equilibrium spacing;
the model's spacing itself is checked against the engine's relaxed flocks.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import warp_devices

from sweepengine.analysis.replay import replay
from sweepengine.analysis.replay.sanity import FACTOR, equilibrium_spacing, pair_equilibrium
from sweepengine.cli import main

DATA = Path(__file__).parent / "data" / "replay"


def _sidecar(tmp: Path, edit) -> tuple[Path, Path]:
    text = edit((DATA / "mill.toml").read_text())
    (tmp / "meta.toml").write_text(text)
    shutil.copy(DATA / "mill_long.csv", tmp / "log.csv")
    return tmp / "log.csv", tmp / "meta.toml"


def _declare(key: str, unit: str, drop_interval: bool = False):
    def edit(text: str) -> str:
        text = text.replace('format = "long_csv"', f'format = "long_csv"\n{key} = "{unit}"')
        if drop_interval:  # its 0.1 s would be longer than the whole (misread) log
            text = text.replace("sample_interval = 0.1  # s: the loggers' nominal frame interval\n", "")
        return text

    return edit


def test_correct_units_pass(tmp_path):
    r = replay(*_sidecar(tmp_path, lambda t: t))
    u = r.report["unit_check"]
    assert u["ok"] and 1 / FACTOR < u["speed_ratio"] < FACTOR and 1 / FACTOR < u["spacing_ratio"] < FACTOR
    assert u["speed_ratio"] == pytest.approx(1.0, abs=0.05)  # the flocks fly at sqrt(alpha/beta)
    assert u["spacing_ratio"] == pytest.approx(1.0, abs=0.1)


def test_metre_log_declared_as_mm(tmp_path, capsys):
    log, meta = _sidecar(tmp_path, _declare("length_unit", "mm"))
    r = replay(log, meta)
    u = r.report["unit_check"]
    assert u["spacing_ratio"] == pytest.approx(1e-3, rel=0.1) and u["speed_ratio"] == pytest.approx(1e-3, rel=0.1)
    warning = [w for w in r.report["warnings"] if w.startswith("lengths look")]
    assert warning and warning[0].startswith("lengths look 1000× too small")
    assert "is log.length_unit 'mm' right (the data look like 'm')?" in warning[0]
    assert main(["replay", str(log), "--meta", str(meta)]) == 0  # a warning by default ...
    assert "warning: lengths look" in capsys.readouterr().out
    assert main(["replay", str(log), "--meta", str(meta), "--strict"]) == 2  # ... fatal with --strict
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("sweepengine: error: log.csv: lengths look")
    assert "log.length_unit 'mm'" in err


def test_seconds_log_declared_as_ms(tmp_path, capsys):
    log, meta = _sidecar(tmp_path, _declare("time_unit", "ms", drop_interval=True))
    r = replay(log, meta)
    u = r.report["unit_check"]
    assert u["speed_ratio"] == pytest.approx(1e3, rel=0.1)
    assert u["spacing_ratio"] == pytest.approx(1.0, abs=0.1)  # lengths are right
    warning = [w for w in r.report["warnings"] if w.startswith("speeds look")]
    assert warning and warning[0].startswith("speeds look 1000× too large with the spacing right")
    assert "is log.time_unit 'ms' right (the data look like 's')?" in warning[0]
    assert not any(w.startswith("lengths look") for w in r.report["warnings"])
    assert main(["replay", str(log), "--meta", str(meta), "--strict"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "speeds look" in err and "log.time_unit 'ms'" in err


@pytest.mark.parametrize("n", [5, 10])
def test_equilibrium_spacing_matches_the_engines_relaxed_flock(n):
    """The one place the model's spacing is computed agrees with the engine's own relaxed flocks."""
    from sweepengine.engine import simulate
    from sweepengine.specs import CollisionBatch

    batch = CollisionBatch(
        n_a=n, n_b=n, alpha_a=1.0, alpha_b=1.0, lam_a=3.0, lam_b=3.0, beta=5.0, C=10 / 9, l=0.75, theta=0.1,
        D=40.0, seed=np.arange(3), T=1.0, dt=0.02, save_interval=1.0, snapshot_systems=(0, 1, 2),
        device=warp_devices()[0],
    )  # fmt: skip
    x0 = simulate(batch).snapshot_x[:, 0]  # [S, M, 2] at t = 0
    spacing = []
    for s in range(3):
        for part in (x0[s, :n], x0[s, n : 2 * n]):
            d = np.linalg.norm(part[:, None] - part[None], axis=-1)
            np.fill_diagonal(d, np.inf)
            spacing.append(np.median(d.min(axis=1)))
    assert equilibrium_spacing(10 / 9, 0.75, n) == pytest.approx(np.mean(spacing), rel=0.06)
    assert equilibrium_spacing(10 / 9, 0.75, n) < pair_equilibrium(10 / 9, 0.75)  # many-body attraction
