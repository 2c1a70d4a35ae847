"""Command line: ``sweepengine [-v|-q] VERB ...`` (verbs: run, status, analyze, plot, replay; see ``VERBS``).

``sweepengine run [CAMPAIGN.toml] --store OUT.zarr [--device cpu|cuda:0] [--workers N |
--scheduler ADDRESS] [--dry-run]`` runs a campaign (the embedded quickstart without a file) into
a Zarr store, resuming whatever an earlier run left; ``sweepengine status OUT.zarr`` reports
progress; ``analyze``, ``plot`` and ``replay`` reach the analysis layer.

The CLI is the top layer. Building the parser imports nothing beyond the core's campaign, spec
and store-error modules; the analysis layer (scipy, matplotlib, the replay readers) is imported
inside the handler of the verb that needs it, so ``run``, ``status`` and ``--help`` never load it.

Bad input: one line ``sweepengine: error: ...`` on stderr naming the key and the problem, exit
status 2, no store created or changed. Diagnostics go through ``logging`` (logger
``sweepengine``): ``-v`` shows debug lines, ``-q`` only warnings and errors.

To add a verb, append ``Verb(name, help, add_arguments, handler)`` to ``VERBS``: ``add_arguments``
fills an ``argparse`` sub-parser, ``handler(args) -> int`` returns the exit status.
"""

from __future__ import annotations

import argparse
import logging
import os
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sweepengine import __version__
from sweepengine.campaign import CampaignError, default_campaign, load_campaign
from sweepengine.progress import keyboard_interrupts
from sweepengine.specs import check_device
from sweepengine.store import StoreError

EXIT_USAGE = 2
EXIT_FAILED = 1  # the verb could not do what was asked (not bad input)
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: stdout's reader went away
PROG = "sweepengine"
log = logging.getLogger("sweepengine")


@dataclass(frozen=True)
class Verb:
    """One ``sweepengine`` sub-command."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    handler: Callable[[argparse.Namespace], int]


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line with the prefix of every sweepengine message
    (``sweepengine: error: ...``) and a pointer to the verb's --help, instead of the usage block."""

    def error(self, message: str):  # noqa: D401 - argparse's signature
        self.exit(EXIT_USAGE, f"{PROG}: error: {message} (see: {self.prog} --help)\n")


class _Formatter(logging.Formatter):
    """``sweepengine: message`` for info and debug, ``sweepengine: warning: message`` and up."""

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"{PROG}: {record.levelname.lower()}: {text}"
        return f"{PROG}: {text}"


def configure_logging(verbosity: int) -> None:
    """Route the ``sweepengine`` logger to stderr: -1 warnings and up, 0 info, 1 debug."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    log.handlers[:] = [handler]
    log.propagate = False
    log.setLevel({-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG))


def _error(message: str) -> int:
    log.error(message)
    return EXIT_USAGE


def _out_folder_problem(out: str | None) -> str | None:
    """Why ``--out`` cannot be an output folder (None: it can): it, or the nearest part of its path
    that exists, must be a folder."""
    if out is None:
        return None
    path = Path(out)
    if path.exists() and not path.is_dir():
        return f"--out {out}: exists and is not a folder"
    parent = next((q for q in path.absolute().parents if q.exists()), None)
    if not path.exists() and parent is not None and not parent.is_dir():
        return f"--out {out}: cannot be made, {parent} is not a folder"
    return None


def _os_error(exc: OSError) -> int:
    """A file-system failure as one line naming the path (the traceback under -v). A closed pipe
    on stdout is no failure of the command: it goes on to ``main``, which stops quietly."""
    if isinstance(exc, BrokenPipeError):
        raise exc
    log.debug("file-system error", exc_info=exc)
    where = exc.filename if exc.filename is not None else "error"
    return _error(f"{where}: {exc.strerror or exc}")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


# ---------------------------------------------------------------------------------------------
# run, status: the core only
# ---------------------------------------------------------------------------------------------


def _run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", nargs="?", help="campaign TOML file (default: the embedded quickstart)")
    p.add_argument("--store", required=True, help="output Zarr store (created, or resumed if it exists)")
    p.add_argument("--device", help="cpu, cuda or cuda:N (overrides [run].device)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive_int, help="run on a Dask LocalCluster of N worker processes")
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster (tcp://host:8786)")
    p.add_argument("--dry-run", action="store_true", help="print grid size, memory and a time estimate; run nothing")
    p.add_argument("--max-units", type=_positive_int, help="stop after writing this many units (resume later)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run(args: argparse.Namespace) -> int:
    from sweepengine import search

    if args.campaign and search.is_search_campaign(args.campaign):  # lam_min search (sweepengine.search)
        return _run_search(args)
    try:
        spec = load_campaign(args.campaign) if args.campaign else default_campaign()
    except CampaignError as exc:
        return _error(str(exc))
    if args.device is not None:
        try:
            spec = spec.with_device(check_device(args.device))
        except ValueError as exc:
            return _error(f"--device: {exc}")
    from sweepengine import runner

    if args.dry_run:
        print(runner.format_estimate(spec, workers=args.workers or 1))
        return 0
    from sweepengine.scheduling import make_scheduler

    if args.scheduler is None:  # with --scheduler the device is resolved on a worker
        unavailable = _unavailable_device(spec.device, args)
        if unavailable:
            return _error(unavailable)
    gpus = bool(args.workers) and spec.device.startswith("cuda")
    if gpus:  # one worker process per GPU; each sees only its own, as cuda:0
        from sweepengine.engine import cuda_device_count

        if args.workers > cuda_device_count():
            return _error(f"--workers {args.workers}: only {cuda_device_count()} CUDA device(s) here")
        spec = spec.with_device("cuda:0")
    try:
        runner.check_store(spec, args.store)
    except StoreError as exc:
        return _error(str(exc))
    try:
        with make_scheduler(args.workers, args.scheduler, gpus=gpus) as scheduler:
            log.debug(f"campaign {spec.name!r} on {spec.device}, scheduler {type(scheduler).__name__}")
            report = runner.run_campaign(
                spec,
                args.store,
                scheduler=scheduler,
                progress=not (args.no_progress or args.quiet),  # -q: only warnings and errors
                max_units=args.max_units,
                log=log.info,
            )
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    except BrokenPipeError:
        raise
    except OSError as exc:
        return _error(f"--scheduler {args.scheduler}: {exc}" if args.scheduler else str(exc))
    except KeyboardInterrupt:
        log.warning(f"interrupted; finished units are stored - to resume, run: {_resume_command(args)}")
        return EXIT_INTERRUPTED
    if report.interrupted:
        log.warning(
            f"interrupted: {report.units_written} units written now, {report.cells_done} of {report.cells_total} "
            f"cells stored; work not started was cancelled - to resume, run: {_resume_command(args)}"
        )
        return EXIT_INTERRUPTED
    return 0


def _run_search(args: argparse.Namespace) -> int:
    """``run`` of a search campaign: in-process, round by round (sweepengine.search)."""
    from sweepengine import search, search_text

    unsupported = [f"--{k.replace('_', '-')}" for k in ("workers", "scheduler", "max_units") if getattr(args, k)]
    if unsupported:
        return _error(f"{', '.join(unsupported)}: not available for a search campaign (it runs in-process)")
    try:
        spec = search.load_search(args.campaign, args.device)
    except (CampaignError, ValueError) as exc:
        return _error(str(exc))
    if args.dry_run:
        print(search_text.format_estimate(spec))
        return 0
    unavailable = _unavailable_device(spec.base.device, args)
    if unavailable:
        return _error(unavailable)
    from sweepengine.analysis.classify import classify  # the search classifies every round as it runs
    from sweepengine.analysis.theory import symmetric_threshold

    try:
        report = search.start_search(spec, args.store, classify, symmetric_threshold)
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    except OSError as exc:
        return _os_error(exc)
    except KeyboardInterrupt:  # rounds are written whole (store.write_search_round): the finished ones stay
        log.warning(f"interrupted; finished rounds are stored - to resume, run: {_resume_command(args)}")
        return EXIT_INTERRUPTED
    print(search_text.format_report(spec, report))
    return 0


def _unavailable_device(device: str, args: argparse.Namespace) -> str | None:
    """The one-line refusal of a device Warp does not have here, naming where it was asked for
    (--device or the campaign's [run] device); None if it is there."""
    from sweepengine.engine import resolve_device

    try:
        resolve_device(device)
    except ValueError as exc:
        return f"{'--device' if args.device is not None else '[run] device'}: {exc}"
    return None


def _resume_command(args: argparse.Namespace) -> str:
    """The ``sweepengine run`` command line that resumes this run."""
    parts = [PROG, "run"] + ([args.campaign] if args.campaign else []) + ["--store", args.store]
    if args.device is not None:
        parts += ["--device", args.device]
    if args.workers is not None:
        parts += ["--workers", str(args.workers)]
    if args.scheduler is not None:
        parts += ["--scheduler", args.scheduler]
    return shlex.join(parts)


def _status_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("store", help="a campaign or search Zarr store")


def _status(args: argparse.Namespace) -> int:
    from sweepengine import search_text, status
    from sweepengine.store import is_search_store

    try:
        text = search_text.format_status if is_search_store(args.store) else status.format_status
        print(text(args.store))
    except StoreError as exc:
        return _error(str(exc))
    return 0


# ---------------------------------------------------------------------------------------------
# analyze, plot, replay: the analysis layer, imported by the handler
# ---------------------------------------------------------------------------------------------


def _analyze_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("store", help="campaign store OUT.zarr")
    p.add_argument("--group", default="analysis", help="analysis group to write (default: analysis)")
    p.add_argument("--late-fraction", type=float, help="classifier late window, fraction of T (default 0.25)")
    p.add_argument("--flock-polarization", type=float, help="classifier flock threshold on P (default 0.7)")
    p.add_argument(
        "--partial", action="store_true", help="analyse the finished cells of an unfinished store (the rest: not run)"
    )


def _analyze(args: argparse.Namespace) -> int:
    from sweepengine.analysis import pipeline
    from sweepengine.analysis.classify import ClassifierThresholds

    kw = {k: getattr(args, k) for k in ("late_fraction", "flock_polarization") if getattr(args, k) is not None}
    try:
        thresholds = ClassifierThresholds(**kw)
    except ValueError as exc:  # name the flag, not the field
        message = str(exc)
        for k in kw:
            message = message.replace(k, "--" + k.replace("_", "-"))
        return _error(message)
    from sweepengine import store

    if store.is_search_store(args.store):  # lam_min per cell of a search, theory, collapse
        from sweepengine.analysis import search_pipeline

        if kw:  # the search classified every collision as it ran, and chose its next lam from that
            flag = "--" + next(iter(kw)).replace("_", "-")
            return _error(f"{flag}: not available for a search store (its outcomes were classified as it ran)")

        try:
            print(search_pipeline.run(args.store, group=args.group))
        except (StoreError, ValueError) as exc:
            return _error(str(exc))
        return 0
    try:
        an = pipeline.run(args.store, thresholds, group=args.group, partial=args.partial)
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    print(f"{args.store}: analysis written to group {args.group!r}")
    print(pipeline.summary(an))
    return 0


def _plot_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("store", help="campaign store OUT.zarr")
    p.add_argument("--out", required=True, help="directory for the PNG and PDF files")
    p.add_argument("--figure", action="append", metavar="NAME", help="figure to draw (repeatable; default: all)")
    p.add_argument("--group", default="analysis", help="analysis group to read (default: analysis)")


def _plot(args: argparse.Namespace) -> int:
    from sweepengine.analysis import pipeline
    from sweepengine.analysis.plots import FIGURES, make_figures
    from sweepengine.store import is_search_store, open_analysis, open_campaign

    unknown = [n for n in args.figure or () if n not in FIGURES]
    if unknown:
        return _error(f"--figure {unknown[0]!r}: unknown figure (known: {', '.join(FIGURES)})")
    if problem := _out_folder_problem(args.out):
        return _error(problem)
    try:
        if is_search_store(args.store):  # lam_min per cell: the figures of a dense grid are skipped
            import xarray as xr

            from sweepengine.analysis import search_pipeline

            ds = xr.Dataset()
            try:
                an = open_analysis(args.store, group=args.group)
            except StoreError:
                an = None
            if an is None or an.attrs.get("store_kind") != search_pipeline.STORE_KIND:  # none, or an older one
                an = search_pipeline.analyze(args.store)
        else:
            ds = open_campaign(args.store)
            try:
                an = open_analysis(args.store, group=args.group)
            except StoreError:
                if args.group != "analysis":  # the default group is computed in memory if absent, as documented
                    log.warning(f"--group {args.group}: not in the store; drawing from an analysis made in memory")
                an = pipeline.analyze(ds)
        done = make_figures(ds, an, Path(args.out), list(args.figure or FIGURES))
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    except OSError as exc:
        return _os_error(exc)
    # a figure the store has no data for is skipped and reported; only one asked for by name
    # (--figure NAME) that cannot be drawn is a failure
    asked = set(args.figure or ())
    failed = 0
    for name, result in done.items():
        if not isinstance(result, str):
            print(f"{name}: " + ", ".join(str(p) for p in result))
        elif name in asked:
            failed += 1
            log.error(f"--figure {name}: cannot be drawn ({result})")
        else:
            log.warning(f"{name}: skipped ({result})")
    return EXIT_FAILED if failed else 0


def _replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "log",
        nargs="+",
        help="recorded log(s): long CSV, Vicon CSV, ROS 2 bag (folder, .mcap or .db3), or a folder of logs",
    )
    p.add_argument(
        "--meta",
        help="sidecar TOML for every log (agents, units, parameters; docs/replay.md); default: LOG.toml beside each",
    )
    p.add_argument("--grid", help="campaign store OUT.zarr to compare with")
    p.add_argument("--out", help="folder for report.json, report.txt and figures (per log with several)")
    p.add_argument("--table", help="CSV with one row per log (and, with --grid, OUT_map.png placing them on the grid)")
    p.add_argument(
        "--strict", action="store_true", help="exit 2 on a failed unit/scale check or an experiment outside the grid"
    )


def _replay(args: argparse.Namespace) -> int:
    from sweepengine.analysis.replay import ReplayError, run_replay
    from sweepengine.analysis.replay.batch import is_bag, run_replay_many, sidecar_of

    single = len(args.log) == 1 and not args.table and (not Path(args.log[0]).is_dir() or is_bag(Path(args.log[0])))
    if problem := _out_folder_problem(args.out):
        return _error(problem)
    if args.table and Path(args.table).is_dir():
        return _error(f"--table {args.table}: is a folder (give the path of the CSV file to write)")
    missing = [log for log in args.log if not Path(log).exists()]
    if missing:
        return _error(f"{missing[0]}: no such log file or folder")
    try:
        if single:
            meta = args.meta or sidecar_of(Path(args.log[0]))
            if not args.meta and not Path(meta).exists():
                return _error(f"{Path(args.log[0]).name}: no sidecar: give --meta, or put {Path(meta).name} beside it")
            print(run_replay(args.log[0], meta, grid=args.grid, out=args.out, strict=args.strict))
            return 0
        text, errors = run_replay_many(args.log, args.meta, args.grid, args.table, args.out, strict=args.strict)
    except ReplayError as exc:
        return _error(str(exc))
    except OSError as exc:
        return _os_error(exc)
    print(text)
    for message in errors:
        log.error(message)
    return EXIT_USAGE if errors else 0


VERBS: list[Verb] = [
    Verb("run", "run (or resume) a campaign into a Zarr store", _run_arguments, _run),
    Verb("status", "cells done / total, elapsed, throughput and ETA of a store", _status_arguments, _status),
    Verb(
        "analyze",
        "classify every cell, find lam_min, fit the collapse; results to the store's analysis group",
        _analyze_arguments,
        _analyze,
    ),
    Verb(
        "plot",
        "draw the paper's figures (PNG and PDF) from a campaign store (a search store: lam_min_curve, collapse)",
        _plot_arguments,
        _plot,
    ),
    Verb(
        "replay",
        "a recorded experiment through the same features and classifier, compared with a grid",
        _replay_arguments,
        _replay,
    ),
]


def build_parser() -> argparse.ArgumentParser:
    """The ``sweepengine`` parser with one sub-parser per entry of ``VERBS``."""
    parser = _Parser(prog=PROG, description="Batched two-swarm collision sweeps.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    loud = parser.add_mutually_exclusive_group()
    loud.add_argument("-v", "--verbose", action="store_true", help="debug diagnostics")
    loud.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors (no progress bar)")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB", parser_class=_Parser)
    for verb in VERBS:
        p = sub.add_parser(verb.name, help=verb.help, description=verb.help)
        verb.add_arguments(p)
        p.set_defaults(handler=verb.handler)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse ``argv`` (default sys.argv[1:]) and run the verb; returns the exit status."""
    args = build_parser().parse_args(argv)
    configure_logging(-1 if args.quiet else 1 if args.verbose else 0)
    try:
        with keyboard_interrupts():  # also where the process started with SIGINT ignored
            status = int(args.handler(args))
        sys.stdout.flush()  # a pipe is block-buffered: its write (and EPIPE) happen here, not at exit
        return status
    except BrokenPipeError:  # the reader left (``sweepengine analyze S | head -1``): stop quietly, as filters do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
