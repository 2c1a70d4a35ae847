"""``sweepengine replay LOG --meta META.toml [--grid OUT.zarr] [--out DIR] [--strict]``: replay one recording.

Pipeline (docs/physics.md §3, §5, §6): sidecar -> reader -> ``kinematics.build_trajectory`` (model
units via ``sweepengine.units``) -> ``sweepengine.features.feature_record`` (the same observables
as simulations) -> ``sweepengine.analysis.classify.classify`` (the same classifier); the approach
window (``approach``: theta, the alignment and the scale check come from it), the unit and scale
check (``sanity``), the mixing metric gamma(r) with its log-log slope (bound outcomes only) ->
optionally ``compare.compare_with_grid``. Many logs at once: ``batch``. ``run_replay`` returns
the short text report and, given ``out``, also writes ``report.json``, ``report.txt`` and the
figures. A malformed log or sidecar raises ``ReplayError`` with one line naming the file, line or key.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sweepengine.analysis.classify import FLAG_NAMES, Outcome, classify, flags, window_statistics
from sweepengine.analysis.replay.approach import (
    ApproachWindow,
    approach_window,
    inter_swarm_distance,
    interaction_range,
    theta_from_window,
)
from sweepengine.analysis.replay.kinematics import Trajectory, build_trajectory
from sweepengine.analysis.replay.readers import read_log
from sweepengine.analysis.replay.sanity import equilibrium_spacing, measured_spacing, unit_check
from sweepengine.analysis.replay.sidecar import ReplayError, Sidecar, load_sidecar
from sweepengine.features import INDEX, feature_record
from sweepengine.units import invariants, to_dimensionless


@dataclass(frozen=True)
class Replay:
    """A replayed recording: trajectory, feature series [K, F] (float64), outcome, report, approach window."""

    trajectory: Trajectory
    series: np.ndarray
    outcome: int
    report: dict
    approach: ApproachWindow | None = None


#: gamma(r) is averaged over the last quarter of the record (the classifier's default late window)
LATE_FRACTION = 0.25
#: the outcomes with one merged, settled region of both swarms, where gamma(r) has an inertial range
SLOPE_OUTCOMES = ("mill", "flock")


def gamma_slope(traj: Trajectory, outcome: str | None = None, late_fraction: float = LATE_FRACTION,
                n_frames: int = 25, n_r: int = 40) -> dict:  # fmt: skip
    """Mixing metric gamma(r) and its log-log slope mu (docs/physics.md §5) over the late window.

    Defined only for mill and flock (``SLOPE_OUTCOMES``: the swarms share one settled region and
    gamma(r) has an inertial range); for scatter, bound (unsettled), unrelaxed or diverged the
    slope is "not defined" (``defined`` False, slope None) and gamma is not computed. Uses
    ``sweepengine.analysis.mixing`` (the same definition as for simulations): mu is the mean of
    ``fit_slope`` over up to ``n_frames`` frames of the last ``late_fraction`` of the record
    (their spread is the uncertainty); gamma is averaged over the same frames on a common
    log-spaced r grid. ``window`` states the frames used.
    """
    from sweepengine.analysis.mixing import cross_distances, fit_slope, gamma

    k0 = int((1 - late_fraction) * len(traj.times))
    window = {"t_start": float(traj.times[k0]), "t_end": float(traj.times[-1]), "late_fraction": late_fraction}
    if outcome is not None and outcome not in SLOPE_OUTCOMES:
        return {"defined": False, "reason": f"not defined for {outcome}: not a merged, settled mill or flock",
                "slope": None, "slope_error": None, "frames": 0, "window": window, "r": [], "gamma": []}  # fmt: skip
    frames = np.unique(np.linspace(k0, len(traj.times) - 1, n_frames).astype(int))
    fits = [fit_slope(traj.x[k], traj.swarm[k]) for k in frames]
    mus = np.array([f.mu for f in fits])
    mus = mus[np.isfinite(mus)]
    d = np.concatenate([cross_distances(traj.x[k], traj.swarm[k]) for k in frames])
    d = d[d > 0]
    window["frames"] = int(frames.size)
    if d.size == 0 or mus.size == 0:
        return {"defined": False, "reason": "no usable inertial range in the late window", "slope": None,
                "slope_error": None, "frames": 0, "window": window, "r": [], "gamma": []}  # fmt: skip
    r = np.geomspace(d.min(), d.max(), n_r)
    g = np.mean([gamma(r, traj.x[k], traj.swarm[k]) for k in frames], axis=0)
    return {
        "defined": True,
        "slope": float(mus.mean()),
        "slope_error": float(mus.std(ddof=1)) if mus.size > 1 else None,
        "frames": int(mus.size),
        "window": window,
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


def initial_frame(traj: Trajectory) -> int:
    """The first frame holding every agent (else the first with the most agents present)."""
    present = np.sum(traj.swarm >= 0, axis=1)
    return int(np.argmax(present == present.max()))


def _approach(traj: Trajectory, series: np.ndarray, q, n_a: int, n_b: int) -> ApproachWindow:
    dist = inter_swarm_distance(traj.x, traj.swarm)
    r_int = max(interaction_range(q.lam, n_b, q.alpha, q.beta), interaction_range(q.lam_b, n_a, q.alpha_b, q.beta))
    return approach_window(traj.times, series, dist, r_int)


def _scale_check(traj: Trajectory, series: np.ndarray, q, window: ApproachWindow, sidecar: Sidecar, log_format: str):
    sl = slice(window.start, window.stop)
    speed = float(np.nanmean(series[sl, INDEX["mean_speed"]]))
    n_a, n_b = traj.n_per_swarm
    eq = [s for s in (equilibrium_spacing(round(q.C, 9), round(q.l, 9), n) for n in (n_a, n_b)) if s is not None]
    return unit_check(
        speed if np.isfinite(speed) else None,
        measured_spacing(traj.x[sl], traj.swarm[sl]),
        float(np.sqrt(q.alpha / q.beta)) if q.alpha > 0 else 0.0,
        float(np.mean(eq)) if eq else None,
        sidecar.length_unit,
        sidecar.time_unit,
        log_format,
    )


def replay(log: str | Path, meta: str | Path, grid=None, strict: bool = False) -> Replay:
    """Replay LOG with its sidecar META; ``grid`` an open campaign Dataset (or None).

    With ``strict``, a failed unit/scale check or an experiment outside the grid's N, alpha, C or
    l raises ReplayError (the CLI's ``--strict``: exit 2) instead of a warning.
    """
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
    n_a, n_b = traj.n_per_swarm
    window = _approach(traj, series, q, n_a, n_b)
    theta = sidecar.theta if sidecar.theta is not None else theta_from_window(series, window)
    units, unit_warnings = _scale_check(traj, series, q, window, sidecar, raw.format)
    k0 = initial_frame(traj)
    name = Outcome(outcome).name.lower()
    report = {
        "log": str(log),
        "meta": str(meta),
        "format": raw.format,
        "agents": {"A": n_a, "B": n_b, "real": int(traj.real.sum()), "virtual": int((~traj.real).sum())},
        "scales": asdict(scales),
        "dimensional": asdict(sidecar.params),
        "dimensionless": asdict(q),
        "invariants": invariants(q),
        "theta": theta,
        "theta_source": "sidecar" if sidecar.theta is not None else "estimated over the approach window",
        "approach": window.as_dict(),
        "initial_separation": float(series[k0, INDEX["separation"]]),
        "initial_frame": {
            "index": k0,
            "time": float(traj.times[k0]),
            "agents_present": int(np.sum(traj.swarm[k0] >= 0)),
            "agents": len(traj.names),
        },  # fmt: skip
        "outcome": name,
        "flags": [name for bit, name in FLAG_NAMES.items() if flag & bit],
        "window": stats,
        "gamma": gamma_slope(traj, name),
        "unit_check": units,
        "kinematics": traj.report,
        "warnings": list(unit_warnings),
    }
    if window.mid_collision:
        d = f"{window.distance_at_start:.3g}" if window.distance_at_start is not None else "?"
        r_int = f"{window.interaction_range:.3g}" if window.interaction_range is not None else "?"
        report["warnings"].append(
            f"the log starts mid-collision (swarms {d} apart at its first frame, interaction range {r_int}, "
            f"or already deflected): theta and the approach come from its first {window.frames} frames "
            "and are unreliable"
        )
    if report["initial_frame"]["agents_present"] < len(traj.names):
        report["warnings"].append(
            f"no frame holds all {len(traj.names)} agents; the initial separation comes from a frame with "
            f"{report['initial_frame']['agents_present']}"
        )
    if q.lam_b != q.lam or q.alpha_b != q.alpha:
        report["warnings"].append("swarms differ in lam or alpha; the grid is matched on swarm A's values")
    if strict and unit_warnings:
        raise ReplayError(f"{Path(log).name}: {unit_warnings[0]} (--strict)")
    if grid is not None:
        from sweepengine.analysis.replay.compare import compare_with_grid

        point = {"theta": theta, "lam": q.lam, "C": q.C, "l": q.l, "alpha": q.alpha, "N": n_a, "N_B": n_b}
        point["alpha_B"] = q.alpha_b
        report["grid"] = compare_with_grid(grid, point, outcome)
        report["warnings"] += report["grid"]["warnings"]
        if strict and report["grid"]["warnings"]:
            raise ReplayError(f"{Path(log).name}: {report['grid']['warnings'][0]} (--strict)")
        beta = report["grid"]["grid_fixed"].get("beta")
        if beta is not None and abs(float(beta) - q.beta) > 0.05 * float(beta):
            report["warnings"].append(f"experiment beta = {q.beta:.4g} but the grid's beta = {float(beta):.4g}")
        if "N_B" not in grid.dims and n_a != n_b:
            report["warnings"].append(f"swarms have {n_a} and {n_b} agents; the grid has N_A = N_B")
    return Replay(traj, series, outcome, report, window)


def text_report(r: dict) -> str:
    """A short human-readable summary of a replay report."""
    q = r["dimensionless"]
    ap = r["approach"]
    lines = [
        f"replay of {r['log']} ({r['format']}): {r['agents']['A']} + {r['agents']['B']} agents "
        f"({r['agents']['real']} real, {r['agents']['virtual']} virtual), {r['kinematics']['grid_points']} frames",
        f"model parameters: C={q['C']:.4g} l={q['l']:.4g} alpha={q['alpha']:.4g} beta={q['beta']:.4g} "
        f"lam={q['lam']:.4g}; theta={r['theta']:.3g} rad ({r['theta_source']})",
        f"approach window: t = {ap['t_start']:.4g} to {ap['t_end']:.4g} ({ap['frames']} frames, ended by "
        f"{ap['ended_by']}; interaction range {ap['interaction_range']:.3g})",
        f"initial separation {r['initial_separation']:.4g} at t = {r['initial_frame']['time']:.4g} "
        f"({r['initial_frame']['agents_present']} of {r['initial_frame']['agents']} agents)",
        f"observed outcome: {r['outcome']}" + (f" (flags: {', '.join(r['flags'])})" if r["flags"] else ""),
        "late window: P={polarization:.3f} |L|={angular_momentum:.3f} separation={separation:.3g} "
        "trend={separation_trend:.3g}".format(**r["window"]),
    ]
    u = r["unit_check"]
    if u["speed_ratio"] is not None:
        sp = f", nearest-neighbour spacing / model {u['spacing_ratio']:.3g}" if u["spacing_ratio"] is not None else ""
        lines.append(f"scale check: free-flight speed / sqrt(alpha/beta) {u['speed_ratio']:.3g}{sp} "
                     f"({'ok' if u['ok'] else 'OFF'}, factor {u['factor']:g})")  # fmt: skip
    g = r["gamma"]
    w = g["window"]
    if g["defined"]:
        err = f" +- {g['slope_error']:.2f}" if g["slope_error"] is not None else ""
        lines.append(
            f"gamma(r) log-log slope: {g['slope']:.2f}{err} over t = {w['t_start']:.4g} to {w['t_end']:.4g} "
            f"({g['frames']} frames)"
        )
    else:
        lines.append(f"gamma(r) log-log slope: {g['reason']}")
    gaps = r["kinematics"]["agents"]
    lost = {a: v for a, v in gaps.items() if v["lost_samples"] or v["masked_points"] or v["interpolated_points"]}
    for a, v in lost.items():
        lines.append(
            f"  {a}: {v['lost_samples']} lost samples, {v['interpolated_points']} interpolated, "
            f"{v['masked_points']} masked grid points (longest gap {v['longest_gap_s']:.2f} s)"
        )
    if "grid" in r:
        lines += grid_lines(r["grid"])
    lines += [f"warning: {w}" for w in r["warnings"]]
    return "\n".join(lines)


def grid_lines(gr: dict) -> list[str]:
    """The grid comparison's lines of the text report."""
    from sweepengine.analysis.replay.compare import distance_line

    fr = ", ".join(
        f"{k} {v:.2f} +- {gr['uncertainty'][k]:.2f}" for k, v in gr["fractions"].items() if v > 0 or k == gr["observed"]
    )
    weights = ", ".join(f"{c['weight']:.3g}" for c in gr["cells"])
    pred = gr["predicted"]
    if pred == "undecided":
        pred = f"undecided between {' and '.join(gr['leading'])}"
    lines = [
        f"grid: {len(gr['cells'])} cell(s) (weights {weights}), "
        f"{gr['replicas']} replicas (effective {gr['effective_replicas']:.3g}): {fr}",
        f"grid predicts {pred} (confidence {gr['confidence']:.2f}); observed {gr['observed']}: {gr['agreement']}",
        f"grid distance: {distance_line(gr['coverage'])}",
    ]
    for c in gr["cells"]:
        coords = " ".join(f"{k}={v:.4g}" for k, v in c["coords"].items())
        cf = ", ".join(f"{k} {v:.2f}" for k, v in c["fractions"].items() if v > 0)
        lines.append(f"  cell {coords} (weight {c['weight']:.3g}): {cf} over {c['seeds']} seeds")
    return lines


def open_grid(grid: str | Path | None):
    """The campaign Dataset of ``--grid`` (None without one); ReplayError naming --grid otherwise."""
    if not grid:
        return None
    from sweepengine.store import StoreError, open_campaign

    try:
        return open_campaign(grid)
    except StoreError as exc:
        raise ReplayError(f"--grid: {exc}") from None


def run_replay(
    log: str | Path,
    meta: str | Path,
    grid: str | Path | None = None,
    out: str | Path | None = None,
    strict: bool = False,
) -> str:
    """Replay LOG (sidecar META), compared with the campaign store GRID if given; the text report.

    With ``out``, also writes ``report.json``, ``report.txt`` and the figures there. Raises
    ReplayError (one line naming the file, line or key) on a malformed log, sidecar or grid, and
    with ``strict`` on a failed scale check or an experiment outside the grid.
    """
    ds = open_grid(grid)
    result = replay(log, meta, ds, strict=strict)
    text = text_report(result.report)
    if out:
        write_outputs(result, ds, Path(out), text)
    return text


def write_outputs(result: Replay, ds, out: Path, text: str) -> None:
    """report.json, report.txt and the figures of one replay into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    result.report["figures"] = _figures(result, ds, out)
    (out / "report.json").write_text(json.dumps(result.report, indent=2, default=float) + "\n")
    (out / "report.txt").write_text(text + "\n")


def _figures(result: Replay, ds, out: Path) -> list[str]:
    """The centre-of-mass figure (over the heaviest grid cell's simulated tracks with a grid)."""
    from sweepengine.analysis.plots import replay_com_figure

    aligned = None
    title = f"experiment ({result.report['outcome']})"
    if ds is not None and result.report["grid"]["cells"]:
        from sweepengine.analysis.replay.compare import align_tracks

        cell = max(result.report["grid"]["cells"], key=lambda c: c["weight"])
        series = ds["series"].isel(cell["index"]).transpose("seed", "time", "feature").values
        aligned = align_tracks(result.trajectory.times, result.series, ds["time"].values, series, result.approach)
        coords = ", ".join(f"{k}={v:.3g}" for k, v in cell["coords"].items())
        title += f" vs grid cell {coords} ({cell['predicted']})"
    paths = replay_com_figure(result.trajectory.times, result.series, out, aligned=aligned, title=title)
    return [str(p) for p in paths]
