"""Command line: ``sweepengine VERB ...`` (verbs: run, status, analyze, plot, replay; see ``VERBS``).

``sweepengine run [CAMPAIGN.toml] --store OUT.zarr [--device cpu|cuda:0] [--workers N |
--scheduler ADDRESS] [--dry-run]`` runs a campaign (the embedded quickstart without a file) into
a Zarr store, resuming whatever an earlier run left; ``sweepengine status OUT.zarr`` reports
progress. Bad input: one line on stderr naming the key and the problem, exit status 2, no store
created or changed.

To add a verb, append ``Verb(name, help, add_arguments, handler)`` to ``VERBS``: ``add_arguments``
fills an ``argparse`` sub-parser, ``handler(args) -> int`` returns the exit status.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass

from sweepengine.campaign import CampaignError, default_campaign, load_campaign
from sweepengine.specs import check_device
from sweepengine.store import StoreError

EXIT_USAGE = 2


@dataclass(frozen=True)
class Verb:
    """One ``sweepengine`` sub-command."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    handler: Callable[[argparse.Namespace], int]


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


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
    from sweepengine.engine import resolve_device
    from sweepengine.scheduling import make_scheduler

    if args.scheduler is None:  # with --scheduler the device is resolved on a worker
        try:
            resolve_device(spec.device)
        except ValueError as exc:
            return _error(f"--device: {exc}")
    gpus = bool(args.workers) and spec.device.startswith("cuda")
    if gpus:  # one worker process per GPU; each sees only its own, as cuda:0
        import warp as wp

        if args.workers > wp.get_cuda_device_count():
            return _error(f"--workers {args.workers}: only {wp.get_cuda_device_count()} CUDA device(s) here")
        spec = spec.with_device("cuda:0")
    try:
        runner.check_store(spec, args.store)
    except StoreError as exc:
        return _error(str(exc))
    try:
        with make_scheduler(args.workers, args.scheduler, gpus=gpus) as scheduler:
            runner.run_campaign(
                spec, args.store, scheduler=scheduler, progress=not args.no_progress, max_units=args.max_units
            )
    except (StoreError, ValueError) as exc:
        return _error(str(exc))
    except OSError as exc:
        return _error(f"--scheduler {args.scheduler}: {exc}" if args.scheduler else str(exc))
    except KeyboardInterrupt:
        print("interrupted; finished units are stored - rerun the same command to resume", file=sys.stderr)
        return 130
    return 0


def _status_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("store", help="a campaign Zarr store")


def _status(args: argparse.Namespace) -> int:
    from sweepengine import runner

    try:
        print(runner.format_status(args.store))
    except StoreError as exc:
        return _error(str(exc))
    return 0


def _deferred(module: str, name: str) -> Callable:
    """``module.name``, imported when first called: the analysis layer loads only for its verbs."""

    def call(*args, **kwargs):
        import importlib

        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    return call


VERBS: list[Verb] = [
    Verb("run", "run (or resume) a campaign into a Zarr store", _run_arguments, _run),
    Verb("status", "cells done / total, elapsed, throughput and ETA of a store", _status_arguments, _status),
    Verb(
        "analyze",
        "classify every cell, find lam_min, fit the collapse; results to the store's analysis group",
        _deferred("analysis.commands", "add_analyze_arguments"),
        _deferred("analysis.commands", "run_analyze"),
    ),
    Verb(
        "plot",
        "draw the paper's figures (PNG and PDF) from a campaign store",
        _deferred("analysis.commands", "add_plot_arguments"),
        _deferred("analysis.commands", "run_plot"),
    ),
    Verb(
        "replay",
        "a recorded experiment through the same features and classifier, compared with a grid",
        _deferred("analysis.replay.command", "add_replay_arguments"),
        _deferred("analysis.replay.command", "run_replay"),
    ),
]


def build_parser() -> argparse.ArgumentParser:
    """The ``sweepengine`` parser with one sub-parser per entry of ``VERBS``."""
    parser = argparse.ArgumentParser(prog="sweepengine", description="Batched two-swarm collision sweeps.")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    for verb in VERBS:
        p = sub.add_parser(verb.name, help=verb.help, description=verb.help)
        verb.add_arguments(p)
        p.set_defaults(handler=verb.handler)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse ``argv`` (default sys.argv[1:]) and run the verb; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.handler(args))


if __name__ == "__main__":
    sys.exit(main())
