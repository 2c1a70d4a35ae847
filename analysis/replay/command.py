"""``sweepengine replay LOG --meta META.toml [--grid OUT.zarr] [--out DIR]``: replay one recording.

Pipeline (docs/physics.md §3, §5, §6): sidecar -> reader -> ``kinematics.build_trajectory`` (model
units via ``sweepengine.units``) -> ``sweepengine.features.feature_record`` (the same observables
as simulations) -> ``sweepengine.analysis.classify.classify`` (the same classifier) and the mixing metric
gamma(r) with its log-log slope -> optionally ``compare.compare_with_grid``. ``run_replay`` returns
the short text report and, given ``out``, also writes ``report.json``, ``report.txt`` and the
figures. A malformed log or sidecar raises ``ReplayError`` with one line naming the file, line or key.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sweepengine.analysis.classify import FLAG_NAMES, Outcome, classify, flags, window_statistics
from sweepengine.analysis.replay.kinematics import Trajectory, build_trajectory, estimate_theta
from sweepengine.analysis.replay.readers import read_log
from sweepengine.analysis.replay.sidecar import ReplayError, Sidecar, load_sidecar
from sweepengine.features import INDEX, feature_record
from sweepengine.units import invariants, to_dimensionless


@dataclass(frozen=True)
class Replay:
    """A replayed recording: trajectory, feature series [K, F] (float64), outcome and report."""

    trajectory: Trajectory
    series: np.ndarray
    outcome: int
    report: dict


def gamma_slope(traj: Trajectory, late_fraction: float = 0.25, n_frames: int = 25, n_r: int = 40) -> dict:
    """Mixing metric gamma(r) and its log-log slope mu (docs/physics.md §5) over the late window.

    Uses ``sweepengine.analysis.mixing`` (the same definition as for simulations): mu is the mean of
    ``fit_slope`` over up to ``n_frames`` late frames (their spread is the uncertainty); gamma is
    averaged over the same frames on a common log-spaced r grid.
    """
    from sweepengine.analysis.mixing import cross_distances, fit_slope, gamma

    k0 = int((1 - late_fraction) * len(traj.times))
    frames = np.unique(np.linspace(k0, len(traj.times) - 1, n_frames).astype(int))
    fits = [fit_slope(traj.x[k], traj.swarm[k]) for k in frames]
    mus = np.array([f.mu for f in fits])
    mus = mus[np.isfinite(mus)]
    d = np.concatenate([cross_distances(traj.x[k], traj.swarm[k]) for k in frames])
    d = d[d > 0]
    if d.size == 0:
        return {"slope": None, "slope_error": None, "frames": 0, "r": [], "gamma": []}
    r = np.geomspace(d.min(), d.max(), n_r)
    g = np.mean([gamma(r, traj.x[k], traj.swarm[k]) for k in frames], axis=0)
    return {
        "slope": float(mus.mean()) if mus.size else None,
        "slope_error": float(mus.std(ddof=1)) if mus.size > 1 else None,
        "frames": int(mus.size),
        "r": r.tolist(),
        "gamma": g.tolist(),
    }


def _tau(sidecar: Sidecar, ds) -> float | None:
    """The time scale: the sidecar's replay.tau, else alpha matched to a grid with one alpha."""
    if sidecar.tau is not None:
        return sidecar.tau
    if ds is not None and ds.sizes.get("alpha") == 1 and sidecar.params.alpha > 0:
        return float(ds["alpha"].values[0]) / sidecar.params.alpha
    return None


def replay(log: str | Path, meta: str | Path, grid=None) -> Replay:
    """Replay LOG with its sidecar META; ``grid`` an open campaign Dataset (or None)."""
    sidecar = load_sidecar(meta)
    raw = read_log(log, sidecar)
    q, scales = to_dimensionless(sidecar.params, _tau(sidecar, grid))
    traj = build_trajectory(
        raw,
        scales,
        sample_interval=sidecar.sample_interval,
        max_gap=sidecar.max_gap,
        smoothing_window=sidecar.smoothing_window,
    )
    series = feature_record(traj.x, traj.v, traj.swarm)
    outcome = int(classify(series, traj.times))
    flag = int(flags(series, traj.times))
    stats = {k: float(v) for k, v in window_statistics(series, traj.times).items()}
    theta = sidecar.theta if sidecar.theta is not None else estimate_theta(traj, series)
    n_a, n_b = traj.n_per_swarm
    report = {
        "log": str(log),
        "format": raw.format,
        "agents": {"A": n_a, "B": n_b, "real": int(traj.real.sum()), "virtual": int((~traj.real).sum())},
        "scales": asdict(scales),
        "dimensional": asdict(sidecar.params),
        "dimensionless": asdict(q),
        "invariants": invariants(q),
        "theta": theta,
        "theta_source": "sidecar" if sidecar.theta is not None else "estimated from the initial headings",
        "initial_separation": float(series[0, INDEX["separation"]]),
        "outcome": Outcome(outcome).name.lower(),
        "flags": [name for bit, name in FLAG_NAMES.items() if flag & bit],
        "window": stats,
        "gamma": gamma_slope(traj),
        "kinematics": traj.report,
        "warnings": [],
    }
    if q.lam_b != q.lam or q.alpha_b != q.alpha:
        report["warnings"].append("swarms differ in lam or alpha; the grid is matched on swarm A's values")
    if grid is not None:
        from sweepengine.analysis.replay.compare import compare_with_grid

        point = {"theta": theta, "lam": q.lam, "C": q.C, "l": q.l, "alpha": q.alpha, "N": n_a, "N_B": n_b}
        point["alpha_B"] = q.alpha_b
        report["grid"] = compare_with_grid(grid, point, outcome)
        beta = report["grid"]["grid_fixed"].get("beta")
        if beta is not None and abs(float(beta) - q.beta) > 0.05 * float(beta):
            report["warnings"].append(f"experiment beta = {q.beta:.4g} but the grid's beta = {float(beta):.4g}")
        if "N_B" not in grid.dims and n_a != n_b:
            report["warnings"].append(f"swarms have {n_a} and {n_b} agents; the grid has N_A = N_B")
    return Replay(traj, series, outcome, report)


def text_report(r: dict) -> str:
    """A short human-readable summary of a replay report."""
    q = r["dimensionless"]
    lines = [
        f"replay of {r['log']} ({r['format']}): {r['agents']['A']} + {r['agents']['B']} agents "
        f"({r['agents']['real']} real, {r['agents']['virtual']} virtual), {r['kinematics']['grid_points']} frames",
        f"model parameters: C={q['C']:.4g} l={q['l']:.4g} alpha={q['alpha']:.4g} beta={q['beta']:.4g} "
        f"lam={q['lam']:.4g}; theta={r['theta']:.3g} rad ({r['theta_source']})",
        f"observed outcome: {r['outcome']}" + (f" (flags: {', '.join(r['flags'])})" if r["flags"] else ""),
        "late window: P={polarization:.3f} |L|={angular_momentum:.3f} separation={separation:.3g} "
        "trend={separation_trend:.3g}".format(**r["window"]),
    ]
    g = r["gamma"]
    if g["slope"] is not None:
        err = f" +- {g['slope_error']:.2f}" if g["slope_error"] is not None else ""
        lines.append(f"gamma(r) log-log slope: {g['slope']:.2f}{err}")
    gaps = r["kinematics"]["agents"]
    lost = {a: v for a, v in gaps.items() if v["lost_samples"] or v["masked_points"] or v["interpolated_points"]}
    for a, v in lost.items():
        lines.append(
            f"  {a}: {v['lost_samples']} lost samples, {v['interpolated_points']} interpolated, "
            f"{v['masked_points']} masked grid points (longest gap {v['longest_gap_s']:.2f} s)"
        )
    if "grid" in r:
        gr = r["grid"]
        fr = ", ".join(f"{k} {v:.2f}" for k, v in gr["pooled_fractions"].items() if v > 0)
        lines.append(
            f"grid: {len(gr['cells'])} nearest cell(s) predict {gr['predicted']} ({fr}); observed {gr['observed']}: "
            + ("agrees" if gr["agrees"] else "DISAGREES")
        )
        for c in gr["cells"]:
            coords = " ".join(f"{k}={v:.4g}" for k, v in c["coords"].items())
            cf = ", ".join(f"{k} {v:.2f}" for k, v in c["fractions"].items() if v > 0)
            lines.append(f"  cell {coords}: {cf} over {c['seeds']} seeds")
    lines += [f"warning: {w}" for w in r["warnings"]]
    return "\n".join(lines)


def run_replay(log: str | Path, meta: str | Path, grid: str | Path | None = None, out: str | Path | None = None) -> str:
    """Replay LOG (sidecar META), compared with the campaign store GRID if given; the text report.

    With ``out``, also writes ``report.json``, ``report.txt`` and the figures there. Raises
    ReplayError (one line naming the file, line or key) on a malformed log, sidecar or grid.
    """
    ds = None
    if grid:
        from sweepengine.store import StoreError, open_campaign

        try:
            ds = open_campaign(grid)
        except StoreError as exc:
            raise ReplayError(f"--grid: {exc}") from None
    result = replay(log, meta, ds)
    text = text_report(result.report)
    if out:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        result.report["figures"] = _figures(result, ds, out)
        (out / "report.json").write_text(json.dumps(result.report, indent=2, default=float) + "\n")
        (out / "report.txt").write_text(text + "\n")
    return text


def _figures(result: Replay, ds, out: Path) -> list[str]:
    """The centre-of-mass figure (over the nearest cell's simulated tracks with a grid)."""
    from sweepengine.analysis.plots import replay_com_figure

    aligned = None
    title = f"experiment ({result.report['outcome']})"
    if ds is not None and result.report["grid"]["cells"]:
        from sweepengine.analysis.replay.compare import align_tracks

        cell = result.report["grid"]["cells"][0]
        series = ds["series"].isel(cell["index"]).transpose("seed", "time", "feature").values
        aligned = align_tracks(result.trajectory.times, result.series, ds["time"].values, series)
        coords = ", ".join(f"{k}={v:.3g}" for k, v in cell["coords"].items())
        title += f" vs nearest grid cell {coords} ({cell['predicted']})"
    paths = replay_com_figure(result.trajectory.times, result.series, out, aligned=aligned, title=title)
    return [str(p) for p in paths]
