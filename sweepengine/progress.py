"""Cost-based progress of a run, and the driver's Ctrl-C handling (core layer, no zarr, no Warp).

Cost: a cell's work is counted in directed pair-force evaluations of its time loop,
``4 M (M - 1) x steps`` with M = N + N_B (RK4's four stages; ``time_loop_pair_evaluations``, the one
count that progress, ``status`` and the --dry-run estimate share; relaxation and the feature record
are left out here), so that a unit of 20-agent cells counts about four times one of 10-agent cells
and the ETA follows the work, not the cell count. ``unit_costs`` sums it over the store's work
units (store chunks, C order, as ``unit_cells``).

``Progress`` is what the runner reports to: the bar (tqdm, in pair evaluations, cells done as its
postfix) and an optional ``on_progress(done, total)`` callback. In-process tasks report inside a
batch at every engine segment (``engine.simulate(on_segment=...)``); tasks on Dask workers
report when their result arrives.

``interrupt_guard`` turns the first SIGINT into a request to stop (an Event the compute thread
checks at every segment) instead of a KeyboardInterrupt in the middle of a store write; a second
SIGINT raises KeyboardInterrupt at once.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager

import numpy as np

log = logging.getLogger("sweepengine")

#: on_progress(done, total): pair evaluations done (finished or in progress) and in all
ProgressCallback = Callable[[float, float], None]


def time_loop_pair_evaluations(M, n_steps: int):
    """Directed pair-force evaluations of one system of M agents over n_steps RK4 steps:
    4 M (M - 1) per step (every ordered pair at each of the four stages; pair_loop "serial"
    computes each unordered pair once, half of them). M: int or array."""
    return 4.0 * M * (M - 1) * float(n_steps)


def relaxation_pair_evaluations(n, iterations: int):
    """Directed pair-force evaluations of relaxing one flock of n agents: n (n - 1) per iteration
    (an upper bound: FIRE stops at its tolerance, usually sooner). n: int or array."""
    return n * (n - 1) * float(iterations)


def format_duration(s: float, minute_digits: int = 1) -> str:
    """Seconds as "42 s", "3.5 min" (``minute_digits`` decimals) or "2.0 h" (estimates, ETAs, ages)."""
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.{minute_digits}f} min"
    return f"{s / 3600:.1f} h"


def cell_costs(coords: Mapping[str, np.ndarray], axes: Sequence[str], n_steps: int) -> np.ndarray:
    """Work of every cell [grid...] float64: ``time_loop_pair_evaluations(N + N_B, n_steps)``
    (N_B = N if absent)."""
    shape = tuple(len(coords[a]) for a in axes)

    def along(name: str) -> np.ndarray:
        values = np.asarray(coords[name], dtype=np.float64)
        return values.reshape([-1 if a == name else 1 for a in axes])

    total = along("N") + (along("N_B") if "N_B" in axes else along("N"))
    return np.broadcast_to(time_loop_pair_evaluations(total, n_steps), shape).astype(np.float64)


def unit_costs(costs: np.ndarray, chunks: Sequence[int]) -> np.ndarray:
    """Sum of ``costs`` [grid...] over each chunk (work unit) [n_units], chunks in C order."""
    out = np.asarray(costs, dtype=np.float64)
    for axis, c in enumerate(chunks):
        out = np.add.reduceat(out, np.arange(0, out.shape[axis], int(c)), axis=axis)
    return out.reshape(-1)


class Progress:
    """Thread-safe progress in pair evaluations: a tqdm bar and/or a callback.

    ``advance(key, fraction)`` records that task ``key`` (of cost ``cost``, ``start(key, cost)``)
    is ``fraction`` done (it may be called from the compute thread); ``finish(key, cells)`` marks
    it done and written. Increments never go backwards and never exceed a task's cost.
    """

    def __init__(
        self,
        total: float,
        done: float,
        cells_total: int,
        cells_done: int,
        *,
        bar: bool = True,
        on_progress: ProgressCallback | None = None,
    ) -> None:
        self.total, self.done = float(total), float(done)
        self.cells_total, self.cells_done = int(cells_total), int(cells_done)
        self.on_progress = on_progress
        self._lock = threading.Lock()
        self._tasks: dict[object, list[float]] = {}  # key -> [cost, fraction reported]
        self._bar = None
        if bar:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total, initial=self.done, unit="pair", unit_scale=True, file=sys.stderr, smoothing=0.1
            )
            self._bar.set_postfix_str(self._cells(), refresh=False)

    def _cells(self) -> str:
        return f"{self.cells_done}/{self.cells_total} cells"

    def start(self, key: object, cost: float) -> None:
        with self._lock:
            self._tasks[key] = [float(cost), 0.0]

    def advance(self, key: object, fraction: float) -> None:
        """Task ``key`` is ``fraction`` (0..1) done."""
        with self._lock:
            entry = self._tasks.get(key)
            if entry is None:
                return
            fraction = min(max(float(fraction), entry[1]), 1.0)
            delta = (fraction - entry[1]) * entry[0]
            entry[1] = fraction
            self._add(delta)

    def finish(self, key: object, cells: int) -> None:
        """Task ``key`` is written: count what is left of its cost and its cells."""
        with self._lock:
            entry = self._tasks.pop(key, None)
            self.cells_done += int(cells)
            if self._bar is not None:
                self._bar.set_postfix_str(self._cells(), refresh=False)
            self._add(0.0 if entry is None else (1.0 - entry[1]) * entry[0])

    def abandon(self, key: object) -> None:
        """Task ``key`` was cancelled or abandoned: take back what it reported."""
        with self._lock:
            entry = self._tasks.pop(key, None)
            if entry is not None:
                self._add(-entry[1] * entry[0])

    def _add(self, delta: float) -> None:
        self.done += delta
        if self._bar is not None:  # the bar within [0, total]: the fractions' sum may round past it
            self._bar.n = min(max(self.done, 0.0), self.total)  # set, not added (n + (t - n) may miss t)
            self._bar.update(0)  # redraws when due (tqdm's own rate limits)
        if self.on_progress is not None:
            self.on_progress(self.done, self.total)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


@contextmanager
def _on_sigint(handler) -> Iterator[None]:
    """``handler`` for SIGINT while active, in the main thread (the only one Python delivers signals
    to); elsewhere nothing changes. The previous handler comes back on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def interrupt_guard(stop: threading.Event) -> Iterator[threading.Event]:
    """While active (main thread only), the first SIGINT sets ``stop``; a second one raises
    KeyboardInterrupt. Elsewhere (a non-main thread) it does nothing. Yields ``stop``."""

    def handler(signum, frame) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        log.warning("interrupted: cancelling the batches not started, finishing the writes (Ctrl-C again to quit now)")

    with _on_sigint(handler):
        yield stop


def keyboard_interrupts() -> AbstractContextManager[None]:
    """While active (main thread only), SIGINT raises KeyboardInterrupt, even in a process that
    started with SIGINT ignored (a background job of a shell script inherits SIG_IGN, and Python
    then installs no handler). The CLI runs every verb inside it, so Ctrl-C or ``kill -INT`` stops
    a search, a replay or the set-up of a grid campaign as it does in a terminal
    (``interrupt_guard`` then takes over inside the runner)."""
    return _on_sigint(signal.default_int_handler)
