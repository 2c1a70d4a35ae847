"""Many recorded logs against one grid: ``sweepengine replay LOG... --grid STORE --table OUT.csv``.

docs/physics.md §6; conventions documented in ``docs/replay.md`` ("Many logs"):

* LOG may be a log file, a ROS 2 bag folder, or a folder of logs. In a folder, the logs are its
  ``*.csv``, ``*.mcap`` and ``*.db3`` files and its bag sub-folders (a folder holding
  ``metadata.yaml`` or a ``.mcap`` / ``.db3`` file); files that a sidecar names as its
  ``log.virtual_log`` are not logs.
* the sidecar: ``--meta META.toml`` given once applies to every log; without ``--meta`` each log
  needs ``LOG.toml`` beside it (``run1.csv`` -> ``run1.toml``, bag folder ``run2/`` ->
  ``run2.toml``). A log named on the command line without its sidecar is an error; a log found in
  a folder without one is skipped, and the report says so.
* every log is replayed; a log that fails (ReplayError) gets a row with its error and the verb
  exits 2 after the others, printing one ``sweepengine: error:`` line per failed log.
* ``--table OUT.csv``: one row per log (``TABLE_COLUMNS``): outcome, features, the grid's cells
  and weights, prediction, agreement, confidence, replicas, warnings; with ``--grid``, a figure
  ``OUT_map.png`` / ``.pdf`` beside it places the experiments on the grid's outcome map
  (``sweepengine.analysis.plots.replay_grid_map``). ``--out DIR`` writes each log's report and
  figure into ``DIR/<log name>/``.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

from sweepengine.analysis.replay.command import open_grid, replay, text_report, write_outputs
from sweepengine.analysis.replay.sidecar import ReplayError, load_sidecar

LOG_SUFFIXES = (".csv", ".mcap", ".db3")
TABLE_COLUMNS = (
    "log", "meta", "format", "N_A", "N_B", "theta", "approach_t_start", "approach_t_end", "approach_ended_by",
    "lam", "C", "l", "alpha", "beta", "outcome", "flags", "polarization", "angular_momentum", "separation",
    "separation_trend", "speed", "gamma_slope", "speed_ratio", "spacing_ratio", "predicted", "agreement",
    "confidence", "replicas", "effective_replicas", "cells", "warnings", "error",
)  # fmt: skip


def is_bag(path: Path) -> bool:
    """A ROS 2 bag folder: holds metadata.yaml or a .mcap / .db3 file."""
    return path.is_dir() and (
        (path / "metadata.yaml").exists() or any(p.suffix in (".mcap", ".db3") for p in path.iterdir())
    )


def sidecar_of(log: Path) -> Path:
    """``LOG.toml`` beside the log (``run1.csv`` -> ``run1.toml``; bag folder ``run2/`` -> ``run2.toml``)."""
    return log.parent / f"{log.name}.toml" if log.is_dir() else log.with_suffix(".toml")


def _virtual_logs(sidecars: list[Path]) -> set[Path]:
    out = set()
    for sc in sidecars:
        try:
            s = load_sidecar(sc)
        except ReplayError:
            continue  # reported when that log is replayed
        if s.virtual_log:
            out.add(s.resolve(s.virtual_log).resolve())
    return out


def expand_logs(paths: list[str | Path], meta: str | Path | None) -> tuple[list[tuple[Path, Path]], list[str]]:
    """(log, sidecar) pairs of LOG... and notes on folder entries skipped (see module docstring)."""
    pairs, skipped = [], []
    for p in map(Path, paths):
        if not p.exists():
            raise ReplayError(f"{p.name}: no such log file or folder")
        if p.is_dir() and not is_bag(p):
            found = sorted(e for e in p.iterdir() if (e.is_file() and e.suffix.lower() in LOG_SUFFIXES) or is_bag(e))
            cars = [Path(meta)] if meta else [e for e in p.glob("*.toml")]
            virtual = _virtual_logs(cars)
            for e in found:
                if e.resolve() in virtual:
                    continue
                sc = Path(meta) if meta else sidecar_of(e)
                if sc.exists():
                    pairs.append((e, sc))
                else:
                    skipped.append(f"{e.name}: skipped, no sidecar {sc.name} beside it (or give --meta)")
            if not found:
                raise ReplayError(f"{p.name}: the folder holds no logs (*.csv, *.mcap, *.db3, bag folders)")
        else:
            sc = Path(meta) if meta else sidecar_of(p)
            if not sc.exists():
                raise ReplayError(f"{p.name}: no sidecar: give --meta, or put {sc.name} beside the log")
            pairs.append((p, sc))
    return pairs, skipped


def _fmt(v) -> str:
    return "" if v is None else f"{v:.6g}" if isinstance(v, float) else str(v)


def table_row(report: dict) -> dict[str, str]:
    """One row of ``--table`` from a replay report."""
    q, w, ap, u = report["dimensionless"], report["window"], report["approach"], report["unit_check"]
    row = {
        "log": report["log"], "meta": report["meta"], "format": report["format"],
        "N_A": report["agents"]["A"], "N_B": report["agents"]["B"], "theta": report["theta"],
        "approach_t_start": ap["t_start"], "approach_t_end": ap["t_end"], "approach_ended_by": ap["ended_by"],
        "lam": q["lam"], "C": q["C"], "l": q["l"], "alpha": q["alpha"], "beta": q["beta"],
        "outcome": report["outcome"], "flags": ";".join(report["flags"]),
        "polarization": w["polarization"], "angular_momentum": w["angular_momentum"], "separation": w["separation"],
        "separation_trend": w["separation_trend"], "speed": w["speed"],
        "gamma_slope": report["gamma"]["slope"] if report["gamma"]["defined"] else "not defined",
        "speed_ratio": u["speed_ratio"], "spacing_ratio": u["spacing_ratio"],
        "warnings": " | ".join(report["warnings"]),
    }  # fmt: skip
    g = report.get("grid")
    if g:
        cells = []
        for c in g["cells"]:
            coords = " ".join(f"{k}={v:.4g}" for k, v in c["coords"].items())
            cells.append(f"{coords} w={c['weight']:.3g} n={c['seeds']} ({c['predicted']})")
        row |= {
            "predicted": g["predicted"], "agreement": g["agreement"], "confidence": g["confidence"],
            "replicas": g["replicas"], "effective_replicas": g["effective_replicas"], "cells": " | ".join(cells),
        }  # fmt: skip
    return {k: _fmt(row.get(k)) for k in TABLE_COLUMNS}


def write_table(path: Path, rows: list[dict[str, str]]) -> None:
    """The ``--table`` CSV: a header of ``TABLE_COLUMNS``, one row per log."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS)
        w.writeheader()
        w.writerows(rows)


def grid_figure(ds, reports: list[dict], out_dir: Path, name: str) -> list[Path]:
    """The experiments on the grid's outcome map (the slice through the most common heaviest cell)."""
    from sweepengine.analysis.plots import replay_grid_map
    from sweepengine.analysis.replay.compare import outcome_fraction_map

    def fixed(r):
        cell = max(r["grid"]["cells"], key=lambda c: c["weight"])
        return tuple(sorted((a, i) for a, i in cell["index"].items() if a not in ("theta", "lam")))

    key = Counter(fixed(r) for r in reports).most_common(1)[0][0]
    theta, lam, fractions = outcome_fraction_map(ds, dict(key))
    experiments = [
        {
            "label": Path(r["log"]).name,
            "lam": r["grid"]["experiment_point"]["lam"],
            "theta": r["grid"]["experiment_point"]["theta"],
            "observed": r["outcome"],
            "agreement": r["grid"]["agreement"],
            "on_slice": fixed(r) == key,
        }
        for r in reports
    ]
    where = ", ".join(f"{a}={ds[a].values[i].item():.4g}" for a, i in key)
    return replay_grid_map(theta, lam, fractions, experiments, out_dir, name=name, title=where)


def run_replay_many(
    logs: list[str | Path],
    meta: str | Path | None = None,
    grid: str | Path | None = None,
    table: str | Path | None = None,
    out: str | Path | None = None,
    strict: bool = False,
) -> tuple[str, list[str]]:
    """Replay every log (see module docstring); the text summary and the one-line errors of failed logs."""
    ds = open_grid(grid)
    pairs, skipped = expand_logs(logs, meta)
    rows, reports, errors, lines = [], [], [], []
    for log, sc in pairs:
        try:
            result = replay(log, sc, ds, strict=strict)
        except ReplayError as exc:
            errors.append(str(exc))
            rows.append({k: "" for k in TABLE_COLUMNS} | {"log": str(log), "meta": str(sc), "error": str(exc)})
            lines.append(f"{log}: FAILED ({exc})")
            continue
        reports.append(result.report)
        rows.append(table_row(result.report))
        if out:
            write_outputs(result, ds, Path(out) / log.name, text_report(result.report))
        g = result.report.get("grid")
        vs = f"; grid predicts {g['predicted']} ({g['agreement']}, {g['replicas']} replicas)" if g else ""
        warn = f"; {len(result.report['warnings'])} warning(s)" if result.report["warnings"] else ""
        lines.append(f"{log}: {result.report['outcome']} (theta {result.report['theta']:.3g}){vs}{warn}")
    lines += skipped
    if table:
        table = Path(table)
        write_table(table, rows)
        lines.append(f"table: {table} ({len(rows)} rows)")
        if ds is not None and reports:
            paths = grid_figure(ds, reports, table.parent, f"{table.stem}_map")
            lines.append("figure: " + ", ".join(str(p) for p in paths))
    return "\n".join(lines), errors
