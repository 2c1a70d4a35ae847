"""``sweepengine analyze OUT.zarr`` and ``sweepengine plot OUT.zarr --out DIR [--figure NAME ...]``.

The lead wires these into ``sweepengine/cli.py``; the Python API is ``analysis.pipeline.run`` and
``analysis.plots.make_figures``. ``analyze`` classifies every cell (physics notes §3), finds
lam_min and the constant-density theory (§4), the collapse and gamma(r) slopes (§5), and writes
them to the store's ``analysis`` group (the raw results are never changed). ``plot`` reads that
group (analysing in memory, without writing, when it is absent) and writes each figure as PNG and
PDF. Bad input: one line on stderr naming the problem and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_USAGE = 2

FIGURE_NAMES = ("polarization", "outcome_map", "snapshots", "trajectories", "excursion", "collapse", "gamma")


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _thresholds(args: argparse.Namespace):
    from analysis.classify import ClassifierThresholds

    kw = {k: getattr(args, k) for k in ("late_fraction", "flock_polarization") if getattr(args, k, None) is not None}
    return ClassifierThresholds(**kw)


def add_analyze_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sweepengine analyze``."""
    parser.add_argument("store", help="campaign store OUT.zarr")
    parser.add_argument("--group", default="analysis", help="analysis group to write (default: analysis)")
    parser.add_argument("--late-fraction", type=float, help="classifier late window, fraction of T (default 0.25)")
    parser.add_argument("--flock-polarization", type=float, help="classifier flock threshold on P (default 0.7)")


def summary(an) -> str:
    """A few lines: outcome counts, lam_min per parameter cell against theory, collapse fit."""
    import numpy as np

    from analysis.classify import Outcome

    oc = np.asarray(an["outcome"].values)
    from analysis.classify import FLAG_NAMES

    lines = ["outcomes: " + ", ".join(f"{o.name.lower()} {int((oc == o).sum())}" for o in Outcome)]
    fl = np.asarray(an["flags"].values)
    lines.append(
        "flagged cells: " + ", ".join(f"{name} {int((fl & bit != 0).sum())}" for bit, name in FLAG_NAMES.items())
    )
    if "lam_min_best" in an:
        best = an["lam_min_best"]
        for idx in np.ndindex(*best.shape):
            sel = {d: best[d].values[i] for d, i in zip(best.dims, idx, strict=True)}
            label = " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sel.items())
            lm, err = float(best.values[idx]), float(an["lam_min_best_err"].values[idx])
            th = float(an["lam_min_theory"].sel(sel).values)
            lines.append(f"lam_min {label}: {lm:.4g} +- {err:.2g} (theory {th:.4g})")
        lines.append(f"collapse spread {an.attrs.get('collapse_spread')}, fit {an.attrs.get('collapse_fit')}")
    return "\n".join(lines)


def run_analyze(args: argparse.Namespace) -> int:
    """Analyse the store and write its analysis group; prints a summary. Returns the exit status."""
    from analysis import pipeline
    from sweepengine.store import StoreError

    try:
        thresholds = _thresholds(args)
        an = pipeline.run(args.store, thresholds, group=args.group)
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    print(f"{args.store}: analysis written to group {args.group!r}")
    print(summary(an))
    return 0


def add_plot_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sweepengine plot``."""
    parser.add_argument("store", help="campaign store OUT.zarr")
    parser.add_argument("--out", required=True, help="directory for the PNG and PDF files")
    parser.add_argument(
        "--figure", action="append", choices=FIGURE_NAMES, help="figure to draw (repeatable; default: all)"
    )
    parser.add_argument("--group", default="analysis", help="analysis group to read (default: analysis)")


def run_plot(args: argparse.Namespace) -> int:
    """Write the figures; a figure the store cannot support is reported and skipped (exit 1 if any)."""
    from analysis import pipeline
    from analysis.plots import make_figures
    from sweepengine.store import StoreError, open_analysis, open_campaign

    try:
        ds = open_campaign(args.store)
        try:
            an = open_analysis(args.store, group=args.group)
        except StoreError:
            an = pipeline.analyze(ds)
        done = make_figures(ds, an, Path(args.out), list(args.figure or FIGURE_NAMES))
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    skipped = 0
    for name, result in done.items():
        if isinstance(result, str):
            skipped += 1
            print(f"{name}: skipped ({result})", file=sys.stderr)
        else:
            print(f"{name}: " + ", ".join(str(p) for p in result))
    return 1 if skipped else 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m analysis.commands analyze|plot ...``) until the CLI wires the verbs."""
    parser = argparse.ArgumentParser(prog="python -m analysis.commands")
    sub = parser.add_subparsers(dest="verb", required=True)
    add_analyze_arguments(sub.add_parser("analyze", help="classify and fit a campaign store"))
    add_plot_arguments(sub.add_parser("plot", help="draw the figures of a campaign store"))
    args = parser.parse_args(argv)
    return run_analyze(args) if args.verb == "analyze" else run_plot(args)


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["add_analyze_arguments", "run_analyze", "add_plot_arguments", "run_plot", "summary"]
