"""Where work units run: in this process, on a Dask LocalCluster, or on an existing Dask cluster.

A scheduler maps a picklable task function over tasks and yields ``(task, result)`` pairs as
they finish (any order). Results go back to the driver, the store's only writer. Workers import
the engine (and so Warp) inside the task, never at module import. See docs/scaling.md for
starting a cluster with one worker per GPU (``CUDA_VISIBLE_DEVICES``) and on SLURM.
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future
from concurrent.futures import wait as wait_futures
from typing import Any

_END = object()


class Cancelled(Exception):
    """Raised inside a task that gives up because its run was asked to stop (Ctrl-C)."""


class InProcess:
    """Run tasks one after another in this process (the default; no server)."""

    description = "in-process"

    def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """fn(*args) where the tasks run (here)."""
        return fn(*args)

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        for task in tasks:
            yield task, fn(task)

    def close(self) -> None:
        pass

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Pipelined(InProcess):
    """In this process, computing the next batches while the driver writes the last one.

    One compute thread (a device runs one batch at a time) with ``depth`` tasks queued on it: when
    the driver takes a result to write it, the next batch is already running, so the GPU is idle
    only during the last write. Warp kernel launches release the GIL, so this overlaps on the CPU
    too. Results are yielded in task order; ``intervals`` (compute start, end per task, from the
    result's ``started``/``finished`` when present) and ``write_seconds`` (time the driver spent
    between taking a result and asking for the next) are kept for benchmarks.

    Stopping: when the ``stop`` Event given to ``map_unordered`` is set, tasks not started are
    cancelled (and never taken from ``tasks``), results already computed are still yielded, and
    the running task is waited for ``grace`` seconds (a task that checks ``stop``, as the runner's
    does at every engine segment, raises ``Cancelled`` and is skipped); after that it is abandoned
    on its daemon thread, which ends with the process, so a launch that cannot be interrupted
    never holds the driver's exit.
    """

    supports_stop = True

    def __init__(self, depth: int = 2, grace: float = 2.0) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self.depth = depth
        self.grace = grace
        self.description = f"in-process, compute overlapped with writes (up to {depth} batches in flight)"
        self.intervals: list[tuple[float, float]] = []
        self.write_seconds = 0.0

    def map_unordered(
        self, fn: Callable[[Any], Any], tasks: Iterable[Any], stop: threading.Event | None = None
    ) -> Iterator[tuple[Any, Any]]:
        tasks = iter(tasks)
        stop = stop if stop is not None else threading.Event()
        jobs: queue.SimpleQueue = queue.SimpleQueue()

        def work() -> None:
            while (item := jobs.get()) is not None:
                task, future = item
                if not future.set_running_or_notify_cancel():
                    continue
                try:
                    future.set_result(fn(task))
                except BaseException as exc:  # noqa: BLE001 - handed to the driver
                    future.set_exception(exc)

        thread = threading.Thread(target=work, name="sweepengine-compute", daemon=True)
        thread.start()
        pending: collections.deque[tuple[Any, Future]] = collections.deque()

        def submit() -> None:
            if stop.is_set():
                return
            task = next(tasks, _END)
            if task is not _END:
                future: Future = Future()
                pending.append((task, future))
                jobs.put((task, future))

        try:
            for _ in range(self.depth):
                submit()
            while pending:
                task, future = pending[0]
                if not self._wait(future, stop):
                    break  # stopping, and the running task did not give up in time: abandon it
                pending.popleft()
                if stop.is_set():
                    for _, f in pending:
                        f.cancel()
                else:
                    submit()
                if future.cancelled():
                    continue
                try:
                    result = future.result()
                except Cancelled:
                    continue
                if isinstance(result, dict) and "started" in result and "finished" in result:
                    self.intervals.append((result["started"], result["finished"]))
                t0 = time.time()
                yield task, result  # the driver writes this one now
                self.write_seconds += time.time() - t0
        finally:
            if pending:  # the driver stopped early (stop, an error, or it closed us)
                stop.set()
                for _, f in pending:
                    f.cancel()
            jobs.put(None)

    def _wait(self, future: Future, stop: threading.Event) -> bool:
        """Wait for ``future``; False if ``stop`` has been set for ``grace`` s and it is still running."""
        stopped_at = None
        while True:
            if wait_futures([future], timeout=0.05).done:
                return True
            if future.cancelled():
                return True
            if stop.is_set():
                stopped_at = stopped_at or time.monotonic()
                if not future.running():
                    future.cancel()
                    return True
                if time.monotonic() - stopped_at > self.grace:
                    return False


class DaskScheduler:
    """Run tasks on a Dask distributed cluster, at most ``in_flight`` per worker at a time.

    ``DaskScheduler.local(n)`` starts a LocalCluster of n single-threaded worker processes;
    ``DaskScheduler.connect(address)`` joins an existing scheduler (e.g. ``tcp://host:8786``).
    """

    def __init__(self, client, cluster=None, description: str = "dask", in_flight: int = 2) -> None:
        self.client = client
        self.cluster = cluster
        self.description = description
        self.in_flight = in_flight

    @classmethod
    def local(cls, n_workers: int) -> DaskScheduler:
        from dask.distributed import Client, LocalCluster

        if n_workers < 1:
            raise ValueError(f"workers must be >= 1, got {n_workers}")
        cluster = LocalCluster(
            n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
        )
        return cls(Client(cluster), cluster, f"Dask LocalCluster, {n_workers} worker processes")

    @classmethod
    def local_gpus(cls, n_gpus: int) -> DaskScheduler:
        """A local cluster of n_gpus single-threaded worker processes, worker k seeing only GPU k.

        Each worker gets ``CUDA_VISIBLE_DEVICES=k``, so inside it that GPU is ``cuda:0``.
        """
        from dask.distributed import Client, Nanny, Scheduler, SpecCluster

        if n_gpus < 1:
            raise ValueError(f"workers must be >= 1, got {n_gpus}")
        workers = {
            f"gpu{k}": {
                "cls": Nanny,
                "options": {"nthreads": 1, "dashboard": False, "env": {"CUDA_VISIBLE_DEVICES": str(k)}},
            }
            for k in range(n_gpus)
        }
        cluster = SpecCluster(
            workers=workers, scheduler={"cls": Scheduler, "options": {"dashboard_address": None}}, silence_logs=40
        )
        return cls(Client(cluster), cluster, f"Dask, {n_gpus} worker processes, one GPU each")

    @classmethod
    def connect(cls, address: str) -> DaskScheduler:
        from dask.distributed import Client

        client = Client(address, timeout=30)
        n = len(client.scheduler_info().get("workers", {}))
        return cls(client, None, f"Dask scheduler {address} ({n} workers)")

    def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        """fn(*args) on a worker (e.g. to resolve a GPU the driver's machine may not have)."""
        return self.client.submit(fn, *args, pure=False).result()

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        from dask.distributed import as_completed

        tasks = iter(tasks)
        futures: dict[str, Any] = {}
        pending = as_completed()
        exhausted = False

        def top_up() -> None:
            # workers may join late (SLURM jobs): re-read the count at every completion
            nonlocal exhausted
            limit = self.in_flight * max(1, len(self.client.scheduler_info().get("workers", {})))
            while not exhausted and len(futures) < limit:
                task = next(tasks, _END)
                if task is _END:
                    exhausted = True
                    break
                future = self.client.submit(fn, task, pure=False)
                futures[future.key] = task
                pending.add(future)

        top_up()
        for future in pending:
            task = futures.pop(future.key)
            result = future.result()
            future.release()
            top_up()
            yield task, result

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> DaskScheduler:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_scheduler(
    workers: int | None = None, scheduler: str | None = None, *, gpus: bool = False
) -> InProcess | DaskScheduler:
    """Pipelined (in-process) by default; a local cluster with ``workers`` (one GPU per worker when
    ``gpus``); or a connection to ``scheduler``."""
    if workers is not None and scheduler is not None:
        raise ValueError("give --workers or --scheduler, not both")
    if scheduler is not None:
        return DaskScheduler.connect(scheduler)
    if workers is not None:
        return DaskScheduler.local_gpus(workers) if gpus else DaskScheduler.local(workers)
    return Pipelined()
