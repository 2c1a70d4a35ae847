"""The delay and noise figures (docs/delay-noise.md §6): a plotting module beside plots.py.

``tau_map`` and ``noise_map``: mill fraction and mean late polarization on the (tau, lam) and
(D_xi, lam) planes of ``delay_noise.parameter_maps`` (one row per N); ``escape``: escape fraction
within the run and mean escape time against D_xi of ``delay_noise.escape_statistics``, with their
95 % intervals. Each has the figure signature of ``plots.FIGURES`` (ds, an, out_dir) and raises
ValueError, the registry's "skipped", when the store has no such axis with more than one value.
``plot_parameter_map`` and ``plot_escape`` draw one already computed result to a file.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

from sweepengine.analysis.delay_noise import escape_statistics, parameter_maps  # noqa: E402

AXIS_LABELS = {"tau": r"delay $\tau$", "noise": r"noise $D_\xi$"}


def save_figure(fig, out_dir: Path, name: str) -> list[Path]:
    """Write ``fig`` as out_dir/name.png (130 dpi) and .pdf and close it (every figure of both plotting modules)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.pdf"]
    fig.savefig(paths[0], dpi=130, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    plt.close(fig)
    return paths


def _need_axis(data: xr.Dataset, axis: str) -> None:
    if axis not in data.dims or data.sizes[axis] < 2:
        raise ValueError(f"the store has no {axis} axis with more than one value")


def _fixed_text(fixed: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" for k, v in fixed.items())


def _draw_map_row(fig, axes, maps: xr.Dataset, axis_label: str, note: str = "") -> None:
    axis = maps["polarization"].dims[0]
    lam = maps["lam"].values
    rows = np.arange(maps.sizes[axis])
    for ax, data, title in (
        (axes[0], maps["outcome_fraction"].sel(kind="mill"), "mill fraction"),
        (axes[1], maps["polarization"], "late polarization (mean over replicas)"),
    ):
        im = ax.pcolormesh(lam, rows, data.values, vmin=0, vmax=1, shading="nearest")
        if np.all(lam > 0) and lam.size > 1:
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(lam if lam.size <= 8 else lam[:: int(np.ceil(lam.size / 8))])
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
        ax.set_yticks(rows, [f"{v:g}" for v in maps[axis].values])
        ax.set_xlabel(r"coupling $\lambda$")
        ax.set_ylabel(axis_label)
        ax.set_title(f"{title}\n{note}" if note else title, fontsize=9)
        fig.colorbar(im, ax=ax)


def plot_parameter_map(maps: xr.Dataset, path: str | Path, axis_label: str = r"$\tau$") -> None:
    """Mill fraction and mean late polarization on the (axis, lam) plane of ``parameter_maps``."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    _draw_map_row(fig, axes, maps, axis_label, _fixed_text(maps.attrs.get("fixed", {})))
    fig.savefig(path, dpi=150)
    plt.close(fig)


def _plane_figure(an: xr.Dataset, axis: str, out_dir: Path) -> list[Path]:
    _need_axis(an, axis)
    if "outcome_fraction" not in an or "polarization_late" not in an:
        raise ValueError("the analysis has no outcome fractions (run sweepengine analyze)")
    at = {"theta": float(an["theta"].values.min())} if "theta" in an.dims else {}
    Ns = an["N"].values if "N" in an.dims else [None]
    fig, axes = plt.subplots(len(Ns), 2, figsize=(9, 3.4 * len(Ns)), constrained_layout=True, squeeze=False)
    for row, n in zip(axes, Ns, strict=True):
        maps = parameter_maps(an, axis, at | ({} if n is None else {"N": n}))
        _draw_map_row(fig, row, maps, AXIS_LABELS[axis], _fixed_text(maps.attrs["fixed"]))
    return save_figure(fig, out_dir, f"{axis}_map")


def tau_map(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Mill fraction and late polarization on the (tau, lam) plane, smallest theta, one row per N."""
    return _plane_figure(an, "tau", out_dir)


def noise_map(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Mill fraction and late polarization on the (D_xi, lam) plane, smallest theta, one row per N."""
    return _plane_figure(an, "noise", out_dir)


def _draw_escape(fig, a, b, stats: xr.Dataset) -> None:
    D = stats["noise"].values
    for lam in stats["lam"].values:
        s = stats.sel(lam=lam)
        f = s["escape_fraction"].values
        n = s["milling"].values
        a.errorbar(D, f, yerr=[f - s["escape_fraction_lo"].values, s["escape_fraction_hi"].values - f], marker="o",
                   capsize=3, label=rf"$\lambda$ = {lam:g} (milling: {', '.join(str(int(k)) for k in n)})")  # fmt: skip
        m = s["mean_escape_time"].values
        ok = np.isfinite(m) & (D > 0)  # log axis: D_xi = 0 (deterministic escapes) is a dotted line
        colour = a.get_lines()[-1].get_color() if a.get_lines() else None
        if ok.any():
            lo, hi = s["mean_escape_time_lo"].values[ok], s["mean_escape_time_hi"].values[ok]
            hi = np.where(np.isfinite(hi), hi, np.nan)
            b.errorbar(D[ok], m[ok], yerr=[m[ok] - lo, hi - m[ok]], marker="o", capsize=3, color=colour,
                       label=rf"$\lambda$ = {lam:g}")  # fmt: skip
        zero = (D == 0) & np.isfinite(m)
        if zero.any():
            b.axhline(m[zero][0], ls=":", color=colour, label=rf"$\lambda$ = {lam:g}, $D_\xi$ = 0")
    linthresh = max(D[D > 0].min() if (D > 0).any() else 1e-4, 1e-12)
    a.set_xscale("symlog", linthresh=linthresh)
    a.set_xlim(-0.5 * linthresh if D.min() == 0 else None, 1.5 * D.max())
    a.set_xticks(D, [f"{v:g}" for v in D])
    if (D > 0).any():
        b.set_xlim(0.5 * D[D > 0].min(), 1.5 * D.max())
    b.set_xscale("log")
    b.set_yscale("log")
    a.set_xlabel(r"noise $D_\xi$")
    b.set_xlabel(r"noise $D_\xi$")
    a.set_ylabel(f"fraction escaping (flock or apart), t = {stats.attrs['start']:g} to {stats.attrs['run_time']:g}")
    b.set_ylabel("mean escape time (exponential, censored)")
    a.legend(fontsize=7)
    if b.get_legend_handles_labels()[0]:
        b.legend(fontsize=7)


def plot_escape(stats: xr.Dataset, path: str | Path) -> None:
    """Escape fraction within the run and mean escape time (95 % intervals) against D_xi, per lam."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    _draw_escape(fig, a, b, stats)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def escape(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Escape from the mill against D_xi (``escape_statistics`` on the store's series), per lam."""
    if "series" not in ds:
        raise ValueError("the store has no feature series")
    _need_axis(ds, "noise")
    stats = escape_statistics(ds, "noise")
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    _draw_escape(fig, a, b, stats)
    fig.suptitle("Escape from the mill: replicas in a mill at the start followed to the end of the run; 95 % intervals",
                 fontsize=9)  # fmt: skip
    return save_figure(fig, out_dir, "escape")
