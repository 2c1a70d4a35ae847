"""The numbers of docs/reproduction.md from analysed figure-campaign stores.

Reads each store written by ``sweepengine run`` + ``sweepengine analyze`` (campaign names
fig_collapse, fig_asymmetric, fig_limitcycle, fig_outcome; CPU-sized ``*_cpu`` variants too) and
prints one line per claim of the paper: the claim, the paper's number, ours, and how ours was
made. All lam_min are the small-angle ones (theta <= 0.1, ``lam_min_best``); "mills at lam_min"
are the MILL replicas at small angles at the first grid lam at or above each cell's lam_min.

    python bench/paper_numbers.py STORE.zarr [STORE.zarr ...]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import xarray as xr

from sweepengine.analysis.classify import Outcome
from sweepengine.features import INDEX
from sweepengine.store import StoreError, open_analysis, open_campaign, read_attrs


def _fmt(values, digits: int = 3) -> str:
    a = np.asarray(values, dtype=float).ravel()
    a = a[np.isfinite(a)]
    if not len(a):
        return "n/a"
    if len(a) == 1:
        return f"{a[0]:.{digits}g}"
    return f"{a.mean():.{digits}g} ± {a.std(ddof=1):.2g} (n = {len(a)})"


def collapse(an: xr.Dataset) -> list[str]:
    y, yt = an["collapse_y"], an["collapse_y_theory"]
    out = []
    for n in an["N"].values:
        out.append(f"N={n}: N lam_min/v^2 = {_fmt(y.sel(N=n).values)} (theory {_fmt(yt.sel(N=n).values)})")
    ratio = (y / yt).values
    return [
        "collapse of N lam_min / v^2 over N | paper: one curve of C/l - 1 | ours: relative spread over N and alpha "
        f"at equal C/l - 1 = {an.attrs.get('collapse_spread', float('nan')):.3g}; sim/theory = {_fmt(ratio)}; "
        + "; ".join(out)
    ]


def alpha_doubling(an: xr.Dataset) -> list[str]:
    if "alpha" not in an.dims or an.sizes["alpha"] < 2:
        return []
    a = an["alpha"].values
    lm = an["lam_min_best"]
    r = (lm.sel(alpha=a[-1]) / lm.sel(alpha=a[0])).values
    rt = (an["lam_min_theory"].sel(alpha=a[-1]) / an["lam_min_theory"].sel(alpha=a[0])).values
    return [f"alpha {a[0]:g} -> {a[-1]:g}: lam_min ratio | closure: {a[-1] / a[0]:g} | ours: {_fmt(r)} "
            f"(theory with the simulated flocks {_fmt(rt)})"]  # fmt: skip


def rising_with_C(an: xr.Dataset) -> list[str]:
    lm = an["lam_min_best"]
    lines = []
    for n in an["N"].values:
        sub = lm.sel(N=n)
        if "alpha" in sub.dims:
            sub = sub.isel(alpha=0)
        sub = sub.squeeze()
        th = an["lam_min_theory"].sel(N=n)
        th = (th.isel(alpha=0) if "alpha" in th.dims else th).squeeze()
        vals = ", ".join(f"C={c:.3g}: {float(sub.sel(C=c)):.3g} (th {float(th.sel(C=c)):.3g})" for c in an["C"].values)
        lines.append(f"N={n}: {vals}")
    return ["lam_min rising with C | paper: rises | ours (alpha = first): " + "; ".join(lines)]


def asymmetry(an: xr.Dataset) -> list[str]:
    if "N_B" not in an.dims or an.sizes["N_B"] < 2:
        return []
    nb = an["N_B"].values
    sel = (
        {"alpha_B": an["alpha_B"].values[np.argmin(np.abs(an["alpha_B"].values - 1.0))]} if "alpha_B" in an.dims else {}
    )
    lm = an["lam_min_best"].sel(sel).squeeze()
    th = an["lam_min_theory"].sel(sel).squeeze()
    m = [float(lm.sel(N_B=b)) for b in nb]
    t = [float(th.sel(N_B=b)) for b in nb]
    na = int(an["N"].values[0])
    lines = [f"N_B={b}: {mm:.3g} (theory {tt:.3g})" for b, mm, tt in zip(nb, m, t, strict=True)]
    head = f"number asymmetry N_A={na} vs N_B={nb[-1]} ({100 * (nb[-1] / na - 1):.0f} %) | paper: 40 vs 60 | "
    ratio = f"ours lam_min(asym)/lam_min(sym) = {m[-1] / m[0]:.3g} (theory {t[-1] / t[0]:.3g}); "
    return [head + ratio + "; ".join(lines)]


def _mills_at_threshold(an: xr.Dataset):
    """Per parameter cell with a small-theta lam_min: indices of the MILL replicas at small theta at the
    first grid lam >= lam_min. Yields (cell selection, lam index, boolean [theta, seed])."""
    lm = an["lam_min_best"]
    small = an["theta"].values <= float(an.attrs.get("small_theta_max", 0.1))
    lam = an["lam"].values
    for idx in np.ndindex(*lm.shape):
        cell = {d: lm[d].values[i] for d, i in zip(lm.dims, idx, strict=True)}
        v = float(lm.values[idx])
        if not np.isfinite(v):
            continue
        k = int(np.searchsorted(lam, v - 1e-12))
        if k >= len(lam):
            continue
        oc = an["outcome"].sel(cell).isel(lam=k).transpose("theta", "seed").values
        yield cell, k, (oc == int(Outcome.MILL)) & small[:, None]


def limit_cycle(ds: xr.Dataset, an: xr.Dataset) -> list[str]:
    late = ds["time"].values >= 0.75 * ds["time"].values[-1]
    meas, theo, exc = [], [], []
    for cell, k, mills in _mills_at_threshold(an):
        if not mills.any():
            continue
        sep = ds["series"].sel(cell).isel(lam=k, feature=INDEX["separation"]).transpose("theta", "seed", "time").values
        meas.append(0.5 * sep[..., late].mean(-1)[mills].mean())
        exc.append(an["excursion"].sel(cell).isel(lam=k).transpose("theta", "seed").values[mills].mean())
        theo.append(float(an["orbit_radius_theory"].sel(cell)))
    meas, theo, exc = map(np.array, (meas, theo, exc))
    return [
        f"limit-cycle radius d*/2 vs simulated orbit (half the late COM separation of mills at lam_min) | paper: "
        f"agree | ours: sim/theory = {_fmt(meas / theo)}; sim {_fmt(meas)}, theory {_fmt(theo)}",
        f"excursion Fig. 5b (max x of swarm A's COM rel. to the midpoint, mills at lam_min) vs d*/2 | paper: "
        f"tracks d*/2 | ours: excursion/theory = {_fmt(exc / theo)}; excursion {_fmt(exc)}",
    ]


def gamma_slope(an: xr.Dataset) -> list[str]:
    if "gamma_slope" not in an:
        return []
    mills = an["outcome"].values == int(Outcome.MILL)
    mu = an["gamma_slope"].values[mills]
    return [f"gamma(r) slope in mills | paper: mu = 1.59 ± 0.19 (mixed reality) | ours: {_fmt(mu)}"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("stores", nargs="+")
    args = p.parse_args()
    for path in args.stores:
        try:
            attrs = read_attrs(path)
        except StoreError as exc:  # e.g. an unexpanded glob: the stores are elsewhere (WORK)
            sys.exit(f"paper_numbers: error: {exc}")
        name = attrs.get("campaign_name", "")
        ds, an = open_campaign(path), open_analysis(path)
        an = an.load() if an.nbytes < 2e9 else an
        print(f"## {name} ({path}; device {attrs.get('device_name')})")
        lines: list[str] = []
        try:
            if "lam_min_best" in an:
                if name.startswith("fig_collapse"):
                    lines += collapse(an) + alpha_doubling(an) + rising_with_C(an)
                if name.startswith("fig_asymmetric"):
                    lines += asymmetry(an)
                if name.startswith(("fig_limitcycle", "fig_outcome", "fig_collapse")):
                    lines += limit_cycle(ds, an)
            if name.startswith("fig_outcome"):
                lines += gamma_slope(an)
        except (KeyError, ValueError) as exc:
            lines.append(f"(could not compute: {type(exc).__name__}: {exc})")
        print("\n".join(f"- {line}" for line in lines) if lines else "- (no claim uses this campaign)")
        print(json.dumps({"theory_radius": an.attrs.get("theory_radius")}))


if __name__ == "__main__":
    main()
