"""The paper's diagrams from a campaign store and its analysis group (with plots_delay: the plotting modules,
the only matplotlib importers; plot_outcomes: how an outcome map colours its cells, and its legend key).

docs/physics.md §3-§5 (Hindes et al., Phys. Rev. E 103, 062602 (2021); Schwartz, Edwards, Hindes,
"Interacting Swarm Sensing and Stabilization"): polarization over (theta, lam); the outcome map at
small theta (scatter blue, mill red, flock green, fractions over replicas mixed as RGB); snapshots
of the approach to a mill; the two centres of mass with the theory's limit cycle (radius d*/2);
the largest excursion of a centre of mass at lam_min against C with the theory's d*/2; the
collapse N lam_min / v^2 against C/l - 1 with theory and fit; gamma(r) with its fitted slope.
Theory is drawn wherever it predicts; where it cannot be, a caption says why. A legend lists only what is
drawn, and a figure with nothing finished to show is skipped with a reason (``make_figures``). Lengths are
in units of the attraction length l_a, times in model time units; lam and theta (rad) as in the campaign.
Each figure is written as PNG and PDF. A search store's analysis (``search_pipeline``) feeds
``lam_min_curve`` and ``collapse`` through the same functions (``SEARCH_FIGURES``); the figures of a
dense lam grid are skipped for it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.patches import Circle, Patch  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

from sweepengine.analysis import plots_delay  # noqa: E402
from sweepengine.analysis.classify import Outcome  # noqa: E402
from sweepengine.analysis.mixing import fit_slope, gamma  # noqa: E402
from sweepengine.analysis.plot_outcomes import RGB, map_rows, outcome_image, outcome_key, small_theta_bound  # noqa: E402
from sweepengine.features import INDEX  # noqa: E402
from sweepengine.outcomes import COUNTED  # noqa: E402

COLOURS = {o: o.colour for o in Outcome}
LENGTH = "(units of $l_a$)"
#: why a theory curve is absent (pipeline.theory_from_radii: NaN without flock radii or a threshold)
NO_THEORY = "no prediction here (no simulated flock radius, or no threshold in the theory)"


def default_selection(an: xr.Dataset) -> dict:
    """One value of each parameter axis for the single-cell figures: the paper's C = 10/9 and
    l = 0.75 where present (else the first), the first alpha (and alpha_B, N_B, tau, noise: the
    first is the undelayed, noiseless value where the campaign has it), the largest N."""
    sel = {}
    for d in ("C", "l", "alpha", "N_B", "alpha_B", "tau", "noise"):
        if d in an.dims:
            vals = an[d].values
            target = {"C": 10 / 9, "l": 0.75}.get(d)
            sel[d] = vals[int(np.argmin(np.abs(vals - target)))] if target is not None else vals[0]
    if "N" in an.dims:
        sel["N"] = an["N"].values.max()
    return sel


_save = plots_delay.save_figure  # one writer of figure files for both plotting modules


def _title(sel: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sel.items())


def _legend(ax, **kw) -> None:
    """``ax.legend(**kw)`` only where something drawn carries a label (never matplotlib's empty-legend warning)."""
    if kw.get("handles") or ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _note(ax, text: str, line: int = 0) -> None:
    """A small caption line under the axes (below the x label): why something the figure would show is not drawn."""
    ax.annotate(text, (0, 0), xycoords="axes fraction", xytext=(0, -32 - 9 * line), textcoords="offset points",
                fontsize=7, color="0.3", ha="left", va="top")  # fmt: skip


def _need_values(an: xr.Dataset, sel: dict, values: np.ndarray, why: str) -> None:
    """Skip a figure (ValueError: make_figures' reason) whose ``values`` hold no finite number: for want of
    finished cells at ``sel`` (an unfinished store) where that is the cause, else ``why``."""
    if np.isfinite(values).any():
        return
    if "done" in an and not an["done"].sel(sel).values.any():
        k, n = int(an["done"].values.sum()), int(an["done"].size)
        raise ValueError(f"no finished cell at {_title(sel)}: {k} of {n} cells of the store done")
    raise ValueError(why)


def _key(fractions: np.ndarray, prefix: str = "", every: bool = False) -> list[Patch]:
    """The outcome maps' colour key as legend patches (``plot_outcomes.outcome_key``: mixed cells included)."""
    return [Patch(color=colour, label=label) for colour, label in outcome_key(fractions, prefix, every)]


def _theory_vline(ax, an: xr.Dataset, sel: dict, orientation: str = "v") -> None:
    if "lam_min_theory" not in an:
        return
    lt = float(an["lam_min_theory"].sel(sel).values)
    if np.isfinite(lt):
        ax.axvline(lt, color="k", ls="--", lw=1.2, label=rf"theory $\lambda_{{min}}$ = {lt:.3g}")


def _edges(v: np.ndarray, log: bool = False) -> np.ndarray:
    v = np.log(v) if log else np.asarray(v, dtype=float)
    if len(v) == 1:
        e = np.array([v[0] - 0.5, v[0] + 0.5]) if not log else np.array([v[0] - 0.1, v[0] + 0.1])
    else:
        mid = 0.5 * (v[1:] + v[:-1])
        e = np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])
    return np.exp(e) if log else e


def _is_log(lam: np.ndarray) -> bool:
    return bool(np.all(lam > 0) and len(lam) > 2 and lam[-1] / lam[0] > 8)


def _log_lam_axis(ax, lam: np.ndarray) -> None:
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(lam if len(lam) <= 8 else lam[:: int(np.ceil(len(lam) / 8))])
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))


def polarization(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Late-window polarization P (mean over replicas) over (theta, lam)."""
    sel = default_selection(an)
    p = an["polarization_late"].sel(sel).mean("seed").transpose("theta", "lam").values
    _need_values(an, sel, p, f"no replica's polarization at {_title(sel)}")
    lam, theta = an["lam"].values, an["theta"].values
    log = _is_log(lam)
    fig, ax = plt.subplots(figsize=(6, 4))
    mesh = ax.pcolormesh(_edges(lam, log), _edges(theta), p, vmin=0, vmax=1, cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label="polarization P (late window, mean over replicas)")
    if np.isnan(p).any():  # a cell not run (unfinished store) or with no replica's P: grey
        ax.set_facecolor("0.8")
    if log:
        _log_lam_axis(ax, lam)
    _theory_vline(ax, an, sel)
    ax.set_xlabel(r"coupling $\lambda$ (dimensionless)")
    ax.set_ylabel(r"collision angle $\theta$ (rad)")
    ax.set_title(f"Polarization after the collision\n{_title(sel)}", fontsize=9)
    grey = [Patch(color="0.8", label="not run (no value)")] if np.isnan(p).any() else []
    _legend(ax, handles=ax.get_legend_handles_labels()[0] + grey, loc="upper right", fontsize=8)
    return _save(fig, out_dir, "polarization")


def outcome_map(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Outcome fractions at the analysis' small theta (``plot_outcomes.map_rows``: theta <= small_theta_max,
    else the smallest theta) as RGB (scatter blue, mill red, flock green, bound purple, diverged grey),
    measured and theory lam_min. A cell whose replicas differ is the blend of its outcomes' colours
    weighted by their fractions (half mill, half flock: brown); the legend shows one such cell of the map
    as an example and only the outcomes that occur. A cell not run (or with no classified replica) is
    light grey; none at all: skipped."""
    sel = default_selection(an)
    rows, angles = map_rows(an["theta"].values, small_theta_bound(an.attrs))
    fr = an["outcome_fraction"].sel(sel).isel(theta=rows).transpose("theta", "lam", "kind").values
    _need_values(an, sel, fr[..., [int(o) for o in COUNTED]], f"no classified replica at {_title(sel)}")
    img = outcome_image(fr)
    lam, theta = an["lam"].values, an["theta"].values[rows]
    log = _is_log(lam)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.pcolormesh(_edges(lam, log), _edges(theta), img, shading="flat")
    if log:
        _log_lam_axis(ax, lam)
    if "lam_min" in an:
        lm = an["lam_min"].sel(sel).isel(theta=rows).values
        if np.isfinite(lm).any():
            ax.plot(lm, theta, "wo", mec="k", ms=7, label=r"measured $\lambda_{min}$ (mill fraction 1/2)")
    _theory_vline(ax, an, sel)
    h, _ = ax.get_legend_handles_labels()  # the outcome key explains mixed (blended) and grey cells
    ax.legend(handles=_key(fr) + h, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1), borderaxespad=0)
    ax.set_xlabel(r"coupling $\lambda$ (dimensionless)")
    ax.set_ylabel(r"collision angle $\theta$ (rad)")
    ax.set_title(f"Outcome at {angles} (fractions over replicas)\n{_title(sel)}", fontsize=9)
    return _save(fig, out_dir, "outcome_map")


def _mill_cell(an: xr.Dataset) -> dict | None:
    """Index of a mill cell at the default parameters: the smallest lam that mills, smallest theta."""
    sel = default_selection(an)
    oc = an["outcome"].sel(sel)
    dims = list(oc.dims)
    values = oc.transpose("lam", "theta", "seed", ...).values.reshape(oc.sizes["lam"], oc.sizes["theta"], -1)
    hits = np.argwhere(values == int(Outcome.MILL))
    if len(hits) == 0:
        return None
    k_lam, k_theta, k_seed = hits[0]
    del dims
    return sel | {"lam": an["lam"].values[k_lam], "theta": an["theta"].values[k_theta], "seed": int(k_seed)}


def _swarm_of(n_agents: int, N: int, N_B: int) -> np.ndarray:
    labels = np.full(n_agents, -1)
    labels[:N] = 0
    labels[N : N + N_B] = 1
    return labels


def snapshots(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Positions of both swarms at successive snapshot times of a collision that ends in a mill."""
    if "snapshot_x" not in ds:
        raise ValueError("the store has no snapshots (set [fixed].snapshot_interval in the campaign)")
    cell = _mill_cell(an)
    if cell is None:
        raise ValueError("no mill cell at the default parameters to show")
    x = np.asarray(ds["snapshot_x"].sel({k: v for k, v in cell.items() if k != "seed"}).isel(seed=cell["seed"]))
    t = ds["snap_time"].values
    labels = _swarm_of(x.shape[1], int(cell["N"]), int(cell.get("N_B", cell["N"])))
    sep = ds["series"].sel({k: v for k, v in cell.items() if k != "seed"}).isel(seed=cell["seed"])
    sep = np.asarray(sep.isel(feature=INDEX["separation"]).values)
    contact = ds["time"].values[int(np.argmin(sep > 0.5 * sep[0]))]
    picks = np.unique(
        np.searchsorted(t, np.r_[0.0, 0.8 * contact, 1.5 * contact, 3.0 * contact, t[-1]]).clip(0, len(t) - 1)
    )
    fig, axes = plt.subplots(1, len(picks), figsize=(2.6 * len(picks), 2.8))
    axes = np.atleast_1d(axes)
    for ax, k in zip(axes, picks, strict=True):
        for s, colour, name in ((0, "tab:purple", "A"), (1, "tab:orange", "B")):
            pts = x[k][labels == s]
            ax.plot(pts[:, 0], pts[:, 1], "o", ms=3, color=colour, label=f"swarm {name}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"t = {t[k]:.0f}", fontsize=9)
        ax.set_xlabel(f"x {LENGTH}", fontsize=8)
    axes[0].set_ylabel(f"y {LENGTH}", fontsize=8)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Approach to a mill: {_title(cell)}", fontsize=9, y=1.04)
    return _save(fig, out_dir, "snapshots")


def trajectories(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Centre-of-mass paths of the two swarms in a mill (from contact on, relative to the combined centre
    of mass), with the theory's limit cycle (radius d*/2)."""
    cell = _mill_cell(an)
    if cell is None:
        raise ValueError("no mill cell at the default parameters to show")
    rec = ds["series"].sel({k: v for k, v in cell.items() if k != "seed"}).isel(seed=cell["seed"]).values
    n_a, n_b = int(cell["N"]), int(cell.get("N_B", cell["N"]))
    ca = rec[:, [INDEX["com_a_x"], INDEX["com_a_y"]]].astype(float)
    cb = rec[:, [INDEX["com_b_x"], INDEX["com_b_y"]]].astype(float)
    com = (n_a * ca + n_b * cb) / (n_a + n_b)
    sep = rec[:, INDEX["separation"]]
    after = sep < 0.5 * sep[0]
    start = int(np.argmax(after)) if after.any() else 0
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(*(ca - com)[start:].T, color="tab:purple", lw=1, label="swarm A centre of mass")
    ax.plot(*(cb - com)[start:].T, color="tab:orange", lw=1, label="swarm B centre of mass")
    radius = float(an["orbit_radius_theory"].sel({k: cell[k] for k in default_selection(an)}).values)
    if np.isfinite(radius):
        ax.add_patch(
            Circle((0, 0), radius, fill=False, ls="--", color="k", lw=1.5, label=f"theory cycle, d*/2 = {radius:.2f}")
        )
    lim = 1.5 * max(radius if np.isfinite(radius) else 1.0, float(np.nanmax(np.abs((ca - com)[start:]))))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_title(
        f"Centres of mass in a mill (frame of the combined centre of mass), "
        f"t >= {ds['time'].values[start]:.0f}\n{_title(cell)}",
        fontsize=8,
    )
    ax.set_aspect("equal")
    ax.set_xlabel(f"x {LENGTH}")
    ax.set_ylabel(f"y {LENGTH}")
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, out_dir, "trajectories")


def excursion(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """Largest x reached by swarm A's centre of mass (relative to the midpoint of the two centres of
    mass) in the mills at the first lam at or above lam_min, against C, with the theory's d*/2."""
    sel = {k: v for k, v in default_selection(an).items() if k != "C"}
    fig, ax = plt.subplots(figsize=(5.5, 4))
    C = an["C"].values
    meas, err = np.full(len(C), np.nan), np.full(len(C), np.nan)
    for i, c in enumerate(C):
        s = sel | {"C": c}
        lm = float(an["lam_min_best"].sel(s).values) if "lam_min_best" in an else np.nan
        if not np.isfinite(lm):
            continue
        k = int(np.searchsorted(an["lam"].values, lm - 1e-12))
        if k >= an.sizes["lam"]:
            continue
        cells = an.sel(s).isel(lam=k)
        small = cells["theta"].values <= small_theta_bound(an.attrs)
        mills = (cells["outcome"].values == int(Outcome.MILL)) & small[:, None]
        vals = cells["excursion"].values[mills]
        if len(vals):
            meas[i], err[i] = vals.mean(), vals.std()
    theory = an["orbit_radius_theory"].sel(sel).values
    if not (np.isfinite(meas).any() or np.isfinite(theory).any()):
        plt.close(fig)
        _need_values(an, sel, meas, f"no mill at lam_min and no theory orbit at {_title(sel)}")
    if np.isfinite(meas).any():
        ax.errorbar(C, meas, yerr=err, fmt="o", color=COLOURS[Outcome.MILL],
                    label=r"simulated, mills at $\lambda \geq \lambda_{min}$")  # fmt: skip
    if np.isfinite(theory).any():  # the tick marks show a lone C's value, which a dashed line alone would not
        ax.plot(C, theory, "k--", marker="_", ms=14, label=r"theory $d^*/2$")
    else:
        _note(ax, f"theory $d^*/2$ not drawn: {NO_THEORY}")
    if not np.isfinite(meas).any():
        _note(ax, r"no mills at the first $\lambda \geq \lambda_{min}$ to measure", line=1)
    ax.set_xlabel("repulsion strength C (units of the attraction strength)")
    ax.set_ylabel(f"max x of swarm A's centre of mass {LENGTH}")
    ax.set_title(f"Orbit size at the mill threshold\n{_title(sel)}", fontsize=9)
    _legend(ax, fontsize=8)
    return _save(fig, out_dir, "excursion")


def collapse(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """N lam_min / v^2 against C/l - 1 for every N and alpha, with theory points and the power-law fit."""
    if "collapse_x" not in an or not np.isfinite(an["collapse_y"].values).any():
        raise ValueError("no lam_min at small theta in this store: nothing to collapse")
    x = an["collapse_x"].values
    y = an["collapse_y"].values
    e = an["collapse_y_err"].values
    yt = an["collapse_y_theory"].values
    dims = an["collapse_x"].dims
    N = np.broadcast_to(an["N"].values.reshape([-1 if d == "N" else 1 for d in dims]), x.shape)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    markers = "osD^v<>p"
    theory_label, opens = "constant-density theory (open)", []
    for j, n in enumerate(np.unique(N)):
        m = N == n
        if np.isfinite(y[m]).any():
            ax.errorbar(x[m], y[m], yerr=e[m], fmt=markers[j % len(markers)], ms=5, capsize=2,
                        label=f"simulated, N = {n}")  # fmt: skip
        opens += ax.plot(x[m], yt[m], markers[j % len(markers)], mfc="none", mec="k", ms=8)
    ok = np.isfinite(x) & np.isfinite(yt)
    order = np.argsort(x[ok])
    if ok.sum() > 1:  # a line needs two points; the open markers carry the label otherwise
        ax.plot(x[ok][order], yt[ok][order], "k--", lw=1, label=theory_label)
    elif ok.any():
        next(a for a in opens if np.isfinite(a.get_ydata()).any()).set_label(theory_label)
        _note(ax, "theory line not drawn: one theory point only (open marker)")
    else:
        _note(ax, f"constant-density theory not drawn: {NO_THEORY}")
    fit = json.loads(an.attrs.get("collapse_fit", "null"))
    if fit:
        xs = np.linspace(np.nanmin(x), np.nanmax(x), 50)
        ax.plot(xs, fit["a"] * xs ** fit["b"], color="0.4", lw=1, label=f"fit {fit['a']:.3g} x^{fit['b']:.2f}")
    spread = float(an.attrs.get("collapse_spread", float("nan")))
    ax.set_xlabel(r"repulsion at contact $C/l - 1$")
    ax.set_ylabel(r"$N \lambda_{min} / v^2$")
    spread_text = f"mean relative spread {spread:.2g}" if np.isfinite(spread) else "spread: no x with two points"
    ax.set_title(f"Scaling collapse ({spread_text})", fontsize=9)
    _legend(ax, fontsize=7)
    return _save(fig, out_dir, "collapse")


def gamma_figure(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """gamma(r) on log-log axes for a mill's last snapshot, with the automatic inertial range and slope."""
    if "snapshot_x" not in ds:
        raise ValueError("the store has no snapshots (set [fixed].snapshot_interval in the campaign)")
    cell = _mill_cell(an)
    if cell is None:
        raise ValueError("no mill cell at the default parameters to show")
    x = np.asarray(ds["snapshot_x"].sel({k: v for k, v in cell.items() if k != "seed"}).isel(seed=cell["seed"]))[-1]
    labels = _swarm_of(x.shape[0], int(cell["N"]), int(cell.get("N_B", cell["N"])))
    fit = fit_slope(x, labels)
    r = np.geomspace(0.01, 20, 200)
    g = gamma(r, x, labels)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(r, np.where(g > 0, g, np.nan), color=COLOURS[Outcome.MILL], label=r"$\gamma(r)$")
    mu = float(an["gamma_slope"].sel(cell).values) if "gamma_slope" in an else fit.mu
    mu_err = float(an["gamma_slope_err"].sel(cell).values) if "gamma_slope_err" in an else np.nan
    if np.isfinite(fit.mu):
        rr = np.geomspace(fit.r_lo, fit.r_hi, 10)
        g0 = np.interp(np.log(fit.r_lo), np.log(r), g)
        ax.loglog(rr, g0 * (rr / fit.r_lo) ** fit.mu, "k--", lw=2, label=f"slope {fit.mu:.2f} (inertial range)")
    ax.axhline(labels.tolist().count(0) * labels.tolist().count(1), color="0.6", lw=0.8, label=r"$N_A N_B$")
    ax.set_xlabel(f"r {LENGTH}")
    ax.set_ylabel(r"$\gamma(r)$ (cross-swarm pairs closer than r)")
    ax.set_title(f"Mixing metric: late slope {mu:.2f} ± {mu_err:.2f} over snapshots\n{_title(cell)}", fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, out_dir, "gamma")


def lam_min_curve(ds: xr.Dataset, an: xr.Dataset, out_dir: Path) -> list[Path]:
    """lam_min(theta) with its 68 % bootstrap interval (replicas and grid spacing) for every N (and
    N_B, alpha_B) at the default C, l, alpha, with each cell's constant-density theory as a line.

    From a search store's analysis (``search_pipeline``) the bars are the search's final bracket
    and the shaded band its replica confidence interval (``lam_min_ci_lo``, ``lam_min_ci_hi``);
    cells without a crossing (NaN) are left out, not drawn at the range's end."""
    if "lam_min" not in an:
        raise ValueError("no lam_min in the analysis")
    sel = {k: v for k, v in default_selection(an).items() if k in ("C", "l", "alpha")}
    band = [k for k in ("lam_min_ci_lo", "lam_min_ci_hi") if k in an]  # a search's replica interval
    lm = an[["lam_min", "lam_min_lo", "lam_min_hi", "lam_min_theory", *band]].sel(sel)
    rest = [d for d in lm["lam_min"].dims if d != "theta"]
    theta = lm["theta"].values
    fig, ax = plt.subplots(figsize=(6, 4))
    markers = "osD^v<>p"
    drawn = 0
    for j, idx in enumerate(np.ndindex(*[lm.sizes[d] for d in rest])):
        cell = {d: lm[d].values[i] for d, i in zip(rest, idx, strict=True)}
        c = lm.sel(cell)
        y, lo, hi = c["lam_min"].values, c["lam_min_lo"].values, c["lam_min_hi"].values
        ok = np.isfinite(y)
        label = _title(cell)
        if ok.any():
            hi_f = np.where(np.isfinite(hi), hi, np.nanmax(np.where(np.isfinite(hi), hi, y)) * 1.5)
            yerr = np.stack([y - lo, hi_f - y])[:, ok]
            line = ax.errorbar(theta[ok], y[ok], yerr=yerr, fmt=markers[j % len(markers)] + "-", ms=4, capsize=2,
                               label=f"simulated, {label}")  # fmt: skip
            drawn += 1
            if band:
                ax.fill_between(theta, c["lam_min_ci_lo"].values, c["lam_min_ci_hi"].values, color=line[0].get_color(),
                                alpha=0.2, lw=0)  # fmt: skip
            th = float(c["lam_min_theory"].values)
            if np.isfinite(th):
                ax.axhline(th, color=line[0].get_color(), ls="--", lw=1, label=f"theory, {label}")
    if not drawn:
        plt.close(fig)
        raise ValueError("no lam_min found at the default parameters")
    ax.axvspan(theta.min() - 0.01, small_theta_bound(an.attrs), color="0.92", zorder=0,
               label="small angles (theory applies)")  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel(r"collision angle $\theta$ (rad)")
    label = an.attrs.get("lam_min_label", "mill fraction 1/2; 68 % bootstrap interval")
    ax.set_ylabel(rf"$\lambda_{{min}}$ ({label})")
    bars = f" ({an.attrs['lam_min_bars']})" if "lam_min_bars" in an.attrs else ""
    ax.set_title(f"Mill threshold against collision angle{bars}\n{_title(sel)}", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    return _save(fig, out_dir, "lam_min_curve")


FIGURES: dict[str, Callable[[xr.Dataset, xr.Dataset, Path], list[Path]]] = {
    "polarization": polarization,
    "outcome_map": outcome_map,
    "snapshots": snapshots,
    "trajectories": trajectories,
    "excursion": excursion,
    "collapse": collapse,
    "gamma": gamma_figure,
    "lam_min_curve": lam_min_curve,
    # delay and noise (docs/delay-noise.md §6): skipped unless the store has a tau / noise axis
    "tau_map": plots_delay.tau_map,
    "noise_map": plots_delay.noise_map,
    "escape": plots_delay.escape,
}


#: the figures of a store with a tau or noise axis (plots_delay); skipped for the others
DELAY_FIGURES = ("tau_map", "noise_map", "escape")

#: the figures drawn from a search store's analysis (``search_pipeline``: lam_min per cell, no lam grid)
SEARCH_FIGURES = ("lam_min_curve", "collapse")


def make_figures(ds: xr.Dataset, an: xr.Dataset, out_dir: str | Path, names: list[str] | None = None) -> dict:
    """Write the figures ``names`` (default: all) to ``out_dir``; returns name -> paths or the reason it was skipped.

    For a search store's analysis (``an.attrs["store_kind"] == "search"``; ``ds`` may then be
    empty) only ``SEARCH_FIGURES`` are drawn; the others need a dense lam grid and are skipped."""
    out_dir = Path(out_dir)
    names = list(FIGURES) if not names else names
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure {unknown[0]!r}; known: {', '.join(FIGURES)}")
    searched = an.attrs.get("store_kind") == "search"
    done: dict[str, list[Path] | str] = {}
    for name in names:
        if searched and name not in SEARCH_FIGURES:
            done[name] = "needs a dense lam grid; a search store has lam_min per cell only"
            continue
        try:
            done[name] = FIGURES[name](ds, an, out_dir)
        except ValueError as exc:
            plt.close("all")
            done[name] = str(exc)
    return done


# ----------------------------------------------------------------------------------------------
# Replay figures (the experiment's centre-of-mass tracks, over the nearest grid cell's)
# ----------------------------------------------------------------------------------------------


def replay_com_figure(
    times: np.ndarray,
    series: np.ndarray,
    out_dir: str | Path,
    *,
    aligned: dict | None = None,
    title: str = "",
    name: str = "replay_com_tracks",
) -> list[Path]:
    """A recorded experiment's centre-of-mass tracks, over the nearest grid cell's simulated ones.

    The axes' limits follow the experiment (``replay_limits``), not the simulated seeds.

    times [K] model time; series [K, F] the experiment's feature record. ``aligned`` (from
    ``sweepengine.analysis.replay.compare.align_tracks``) holds the experiment's tracks in the grid's frame
    (``times``, ``com_a``, ``com_b`` [K, 2]) and the simulated ones (``sim_times`` [K_sim],
    ``sim_com_a``, ``sim_com_b`` [S, K_sim, 2], one per seed). Left: tracks in the plane; right:
    separation of the two centres of mass against time. Lengths in units of l_a.
    """
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.6))
    if aligned is None:
        t = np.asarray(times)
        com_a, com_b = series[:, [INDEX["com_a_x"], INDEX["com_a_y"]]], series[:, [INDEX["com_b_x"], INDEX["com_b_y"]]]
    else:
        t, com_a, com_b = aligned["times"], aligned["com_a"], aligned["com_b"]
        for s in range(aligned["sim_com_a"].shape[0]):
            sa, sb = aligned["sim_com_a"][s], aligned["sim_com_b"][s]
            label = "simulated (nearest cell, each seed)" if s == 0 else None
            ax.plot(sa[:, 0], sa[:, 1], color="tab:blue", lw=0.8, alpha=0.45, label=label)
            ax.plot(sb[:, 0], sb[:, 1], color="tab:orange", lw=0.8, alpha=0.45)
            bx.plot(aligned["sim_times"], np.linalg.norm(sa - sb, axis=-1), color="0.5", lw=0.8, alpha=0.6, label=label)
    ax.plot(com_a[:, 0], com_a[:, 1], color="tab:blue", lw=2.2, label="experiment, swarm A")
    ax.plot(com_b[:, 0], com_b[:, 1], color="tab:orange", lw=2.2, label="experiment, swarm B")
    ax.plot(*com_a[0], "o", color="tab:blue")
    ax.plot(*com_b[0], "o", color="tab:orange")
    (x0, x1), (y0, y1) = replay_limits(com_a, com_b)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)  # the experiment's extent: a simulated seed that ran off is clipped, not followed
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x {LENGTH}")
    ax.set_ylabel(f"y {LENGTH}")
    ax.legend(fontsize=8, loc="best")
    sep = np.linalg.norm(com_a - com_b, axis=-1)
    bx.plot(t, sep, color="k", lw=2.0, label="experiment")
    bx.set_yscale("log")
    ok = sep[np.isfinite(sep) & (sep > 0)]
    if ok.size:
        bx.set_ylim(ok.min() / 3, ok.max() * 3)
        bx.set_xlim(float(np.nanmin(t)), float(np.nanmax(t)))
    bx.set_xlabel("time (model units)")
    bx.set_ylabel(f"separation of the centres of mass {LENGTH}")
    bx.legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, Path(out_dir), name)


def replay_limits(com_a: np.ndarray, com_b: np.ndarray, margin: float = 0.15) -> tuple[tuple, tuple]:
    """(x0, x1), (y0, y1): the experiment's tracks' extent, padded by ``margin`` of the span (at least 1 l_a)."""
    pts = np.concatenate([np.asarray(com_a), np.asarray(com_b)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = np.maximum(margin * (hi - lo), 1.0)
    return (float(lo[0] - pad[0]), float(hi[0] + pad[0])), (float(lo[1] - pad[1]), float(hi[1] + pad[1]))


def replay_grid_map(
    theta: np.ndarray,
    lam: np.ndarray,
    fractions: np.ndarray,
    experiments: list[dict],
    out_dir: str | Path,
    *,
    name: str = "replay_grid_map",
    title: str = "",
) -> list[Path]:
    """Recorded experiments placed on a grid's outcome map over (lam, theta).

    fractions [T, L, 4]: outcome fractions over seeds of the grid slice (``Outcome`` order; mixed
    as RGB like ``outcome_map``: scatter blue, mill red, flock green, diverged grey). Each
    experiment (dict: label, lam, theta, observed, agreement, on_slice) is a marker at its
    (lam, theta), filled with its observed outcome's colour; the marker says the agreement with
    the grid (o agrees, X disagrees, s undecided); hollow when its nearest cell lies on another
    slice of the grid's other axes (named in the title).
    """
    fr = np.asarray(fractions, dtype=float)
    img = outcome_image(fr)
    lam, theta = np.asarray(lam, dtype=float), np.asarray(theta, dtype=float)
    log = bool(np.all(lam > 0) and len(lam) > 1 and lam[-1] / lam[0] > 3)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.pcolormesh(_edges(lam, log), _edges(theta), img, shading="flat")
    if log:
        _log_lam_axis(ax, lam)
    markers = {"agrees": "o", "disagrees": "X", "undecided": "s"}
    colour = {o.name.lower(): RGB.get(o, (0.5, 0.5, 0.5)) for o in Outcome}
    stacked: dict[tuple, int] = {}
    for e in experiments:
        c = colour.get(e["observed"], (0.5, 0.5, 0.5))
        at = (round(float(e["lam"]), 6), round(float(e["theta"]), 3))
        row = stacked[at] = stacked.get(at, -1) + 1  # labels of experiments at one point are stacked
        face = c if e.get("on_slice", True) else "none"
        ax.scatter([e["lam"]], [e["theta"]], s=70, marker=markers.get(e["agreement"], "o"), facecolors=[face],
                   edgecolors="k" if face != "none" else [c], linewidths=1.3, zorder=3)  # fmt: skip
        ax.annotate(e["label"], (e["lam"], e["theta"]), textcoords="offset points", xytext=(6, 4 + 7 * row), fontsize=6)
    handles = _key(fr, prefix="grid: ", every=True)  # every colour: experiments' markers use them too
    handles += [
        plt.Line2D([], [], ls="", marker=m, color="k", mfc="w", label=f"experiment {a}") for a, m in markers.items()
    ]
    ax.legend(handles=handles, fontsize=6, loc="best", framealpha=0.9)
    ax.set_xlabel(r"coupling $\lambda$ (dimensionless)")
    ax.set_ylabel(r"collision angle $\theta$ (rad)")
    ax.set_title(f"Experiments on the grid's outcome map (marker fill: observed outcome)\n{title}", fontsize=8)
    return _save(fig, Path(out_dir), name)
