"""What the figures draw and what their legends say (analysis/plots.py), on real stores made by the package.

- A store with no finished cell: no figure is drawn empty (the maps are skipped with a reason) and
  no matplotlib warning reaches the user (``legend()`` is never called with nothing to label).
- A partly run store: the maps show the finished cells; the unfinished ones are grey, and the
  legend says so.
- Every legend entry is an artist that is drawn: the collapse's dashed theory line only where it
  has two finite points (else the open theory markers carry the label and a caption says why).
- The outcome map's legend explains a mixed cell (colours blended by outcome fraction) and lists only the
  outcomes that occur on the map.
- The outcome map shows the analysis' small angles (theta <= small_theta_max, as lam_min_best) and says
  the bound in its title; with no theta that small, the smallest theta, said so.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer
from matplotlib.lines import Line2D

from sweepengine.analysis import pipeline, plots
from sweepengine.campaign import load_campaign
from sweepengine.runner import open_or_create, run_campaign
from sweepengine.store import open_campaign

ROOT = Path(__file__).resolve().parent.parent
TINY = Path(__file__).parent / "data" / "campaigns" / "tiny.toml"  # 2 theta x 3 lam x 2 seeds, one C
MAPS = ("polarization", "outcome_map", "excursion")
NONE = (None, "", " ", "None", "none")


def _store(folder: Path, name: str, max_units: int | None = None, text: str | None = None) -> Path:
    toml = TINY
    if text is not None:
        toml = folder / f"{name}.toml"
        toml.write_text(text)
    path = folder / f"{name}.zarr"
    if max_units == 0:
        open_or_create(load_campaign(toml), path, "cpu", "CPU")  # created, nothing run
    else:
        run_campaign(load_campaign(toml), path, progress=False, max_units=max_units, log=lambda s: None)
    return path


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("plots")
    two_c = TINY.read_text().replace("C = 1.1111111111111112", "C = [1.0, 1.1111111111111112]")
    wide = TINY.read_text().replace("theta = [0.0, 0.2]", "theta = [0.2, 0.3]")  # no theta <= SMALL_THETA
    return {
        "empty": _store(folder, "empty", max_units=0),
        "partial": _store(folder, "partial", max_units=1),
        "full": _store(folder, "full"),
        "two_c": _store(folder, "two_c", text=two_c),
        "wide": _store(folder, "wide", text=wide),
    }


def _analysed(path: Path):
    ds = open_campaign(path)
    return ds, pipeline.analyze(ds)


@pytest.fixture
def drawn(monkeypatch) -> dict:
    """name -> the Figure each plotting function saved (files are still written)."""
    figs, save = {}, plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, d, n: figs.setdefault(n, fig) and save(fig, d, n))
    return figs


def _plot(ds, an, out: Path, names) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning (matplotlib's empty legend included) fails the test
        return plots.make_figures(ds, an, out, list(names))


def _is_drawn(artist) -> bool:
    """Whether a labelled artist shows anything: a line needs two finite points, a marker one."""
    if isinstance(artist, ErrorbarContainer):
        artist = artist.lines[0]
    if not isinstance(artist, Line2D):
        return artist.get_visible()
    xy = np.column_stack([np.asarray(artist.get_xdata(), float), np.asarray(artist.get_ydata(), float)])
    n = int(np.all(np.isfinite(xy), axis=1).sum())
    line, marker = artist.get_linestyle() not in NONE, artist.get_marker() not in NONE
    return artist.get_visible() and ((marker and n >= 1) or (line and n >= 2))


def _legend_entries(fig) -> list[tuple[str, object]]:
    """(label, original artist or None for a proxy handle) of every legend entry of the figure."""
    out = []
    for ax in fig.axes:
        if ax.get_legend() is None:
            continue
        originals = dict(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
        out += [(t.get_text(), originals.get(t.get_text())) for t in ax.get_legend().get_texts()]
    return out


def _notes(fig) -> str:
    return " | ".join(t.get_text() for ax in fig.axes for t in ax.texts)


def test_a_store_with_no_finished_cell_skips_its_maps_without_warnings(stores, tmp_path, drawn):
    ds, an = _analysed(stores["empty"])
    assert not an["done"].values.any()
    done = _plot(ds, an, tmp_path, plots.FIGURES)
    for name in MAPS:
        assert isinstance(done[name], str) and done[name].startswith("no finished cell at"), done[name]
        assert "0 of 12 cells of the store done" in done[name]
        assert not (tmp_path / f"{name}.png").exists()
    assert not drawn  # nothing at all is drawn from a store with no result


def test_cli_plot_of_a_store_with_no_finished_cell_prints_no_python_warning(stores, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "default"}
    cmd = [sys.executable, "-m", "sweepengine", "plot", str(stores["empty"]), "--out", str(tmp_path)]
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "Warning:" not in res.stderr and "legend" not in res.stderr, res.stderr
    for name in MAPS:
        assert f"sweepengine: warning: {name}: skipped (no finished cell at" in res.stderr
    assert not list(tmp_path.glob("*.png"))


def test_a_partly_run_store_maps_its_finished_cells_and_greys_the_rest(stores, tmp_path, drawn):
    ds, an = _analysed(stores["partial"])
    assert 0 < an["done"].values.sum() < an["done"].size
    done = _plot(ds, an, tmp_path, ("polarization", "outcome_map"))
    assert all(isinstance(v, list) for v in done.values()), done
    for name in ("polarization", "outcome_map"):
        labels = [label for label, _ in _legend_entries(drawn[name])]
        assert any(label.startswith("not run") for label in labels), labels
        assert not any(label.startswith("mixed") for label in labels)  # the finished cells all scattered
    outcomes = {label for label, _ in _legend_entries(drawn["outcome_map"])} & set(pipeline.OUTCOME_NAMES)
    assert outcomes == {"scatter"}  # no bound, mill or flock cell: none listed


def test_every_legend_entry_is_drawn(stores, tmp_path, drawn):
    ds, an = _analysed(stores["full"])
    names = ("polarization", "outcome_map", "trajectories", "excursion", "collapse", "lam_min_curve")
    done = _plot(ds, an, tmp_path, names)
    assert all(isinstance(done[n], list) for n in names), done
    for name in names:
        entries = _legend_entries(drawn[name])
        assert entries, name
        for label, artist in entries:
            assert artist is None or _is_drawn(artist), (name, label)
    proxies = {label for label, artist in _legend_entries(drawn["outcome_map"]) if artist is None}
    assert proxies & set(pipeline.OUTCOME_NAMES) == _map_outcomes(an)  # the colour key: the outcomes shown
    assert "flock" not in proxies  # tiny.toml at theta 0: no cell flocks
    assert all(artist is not None for _, artist in _legend_entries(drawn["collapse"]))


def test_collapse_of_one_point_labels_the_theory_marker_not_an_undrawn_line(stores, tmp_path, drawn):
    ds, an = _analysed(stores["full"])
    assert np.isfinite(an["collapse_y_theory"].values).sum() == 1  # one C, one N: a line cannot be drawn
    assert isinstance(_plot(ds, an, tmp_path, ["collapse"])["collapse"], list)
    fig = drawn["collapse"]
    entries = dict(_legend_entries(fig))
    assert set(entries) == {"simulated, N = 5", "constant-density theory (open)"}
    theory = entries["constant-density theory (open)"]
    assert theory.get_linestyle() in NONE and theory.get_marker() not in NONE and _is_drawn(theory)
    assert not [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--"]  # no dashed line at all
    assert "theory line not drawn: one theory point only" in _notes(fig)


def test_collapse_without_theory_has_no_theory_entry_and_says_why(stores, tmp_path, drawn):
    ds, an = _analysed(stores["full"])
    an = an.assign(collapse_y_theory=an["collapse_y_theory"] * np.nan)
    assert isinstance(_plot(ds, an, tmp_path, ["collapse"])["collapse"], list)
    fig = drawn["collapse"]
    assert [label for label, _ in _legend_entries(fig)] == ["simulated, N = 5"]
    assert "constant-density theory not drawn: no prediction here" in _notes(fig)


def test_collapse_over_two_c_draws_and_labels_the_dashed_theory_line(stores, tmp_path, drawn):
    ds, an = _analysed(stores["two_c"])
    assert np.isfinite(an["collapse_y_theory"].values).sum() == 2
    assert isinstance(_plot(ds, an, tmp_path, ["collapse"])["collapse"], list)
    fig = drawn["collapse"]
    entries = dict(_legend_entries(fig))
    theory = entries["constant-density theory (open)"]
    assert theory.get_linestyle() == "--" and _is_drawn(theory)
    assert all(_is_drawn(a) for a in entries.values())
    assert "not drawn" not in _notes(fig)


def _map_outcomes(an) -> set[str]:
    """The outcomes some cell of the outcome map has (theta <= the analysis' small_theta_max)."""
    fr = an["outcome_fraction"].sel(plots.default_selection(an))
    fr = fr.sel(theta=an["theta"].values <= an.attrs["small_theta_max"])
    return {str(k) for k in fr["kind"].values if np.nan_to_num(fr.sel(kind=k).values).any()} - {"unrelaxed"}


def test_outcome_map_shows_the_small_angles_of_the_analysis_and_says_so(stores, tmp_path, drawn):
    ds, an = _analysed(stores["full"])
    assert an.attrs["small_theta_max"] == pipeline.SMALL_THETA == 0.1
    assert isinstance(_plot(ds, an, tmp_path, ["outcome_map"])["outcome_map"], list)
    ax = drawn["outcome_map"].axes[0]
    assert ax.get_title().startswith(r"Outcome at small angles $\theta \leq 0.1$ (fractions over replicas)")
    (mesh,) = ax.collections
    assert len(mesh.get_facecolors()) == an.sizes["lam"]  # one row: theta 0 (tiny.toml's 0.2 is not small)
    # no theta within the bound: the smallest one, and the title says so
    drawn.clear()
    ds, an = _analysed(stores["wide"])
    assert isinstance(_plot(ds, an, tmp_path, ["outcome_map"])["outcome_map"], list)
    ax = drawn["outcome_map"].axes[0]
    assert ax.get_title().startswith(r"Outcome at the smallest angle $\theta = 0.2$ (none $\leq 0.1$)")
    (mesh,) = ax.collections
    assert len(mesh.get_facecolors()) == an.sizes["lam"]


def test_outcome_map_legend_explains_a_mixed_cell(stores, tmp_path, drawn):
    ds, an = _analysed(stores["full"])
    fr = an["outcome_fraction"].sel(plots.default_selection(an)).transpose("theta", "lam", "kind")
    fr = fr.sel(theta=fr["theta"].values <= an.attrs["small_theta_max"])  # the rows the map shows
    mixed = (fr.isel(kind=[0, 1, 2, 3, 4]) > 0).sum("kind") > 1  # two outcomes among a cell's replicas
    assert mixed.values.any()  # tiny.toml: theta 0, lam 6 mills in one replica and stays bound in the other
    assert isinstance(_plot(ds, an, tmp_path, ["outcome_map"])["outcome_map"], list)
    ax = drawn["outcome_map"].axes[0]
    (mesh,) = ax.collections
    texts, handles = ax.get_legend().get_texts(), ax.get_legend().legend_handles
    k = next(i for i, t in enumerate(texts) if t.get_text().startswith("mixed cell: colours blended by"))
    assert texts[k].get_text().endswith("outcome fraction, e.g. 50 % mill + 50 % bound")
    i, j = np.argwhere(mixed.values)[0]
    colours = np.asarray(mesh.get_facecolors())[:, :3].reshape(fr.sizes["theta"], fr.sizes["lam"], 3)
    np.testing.assert_allclose(handles[k].get_facecolor()[:3], colours[i, j], atol=1e-6)  # that cell's blend
