"""The in-process pipelined scheduler: same results as sequential, compute overlapped with writes."""

from __future__ import annotations

import threading

import pytest

from sweepengine.scheduling import InProcess, Pipelined, make_scheduler


def test_pipelined_yields_every_task_in_order_with_its_result():
    tasks = list(range(7))
    square = lambda k: {"value": k * k}  # noqa: E731
    assert list(Pipelined(depth=3).map_unordered(square, tasks)) == list(InProcess().map_unordered(square, tasks))


def test_next_batch_computes_while_the_driver_writes():
    """While the driver holds result k (writing it), task k + 1 is already running."""
    started = {k: threading.Event() for k in range(4)}

    def compute(k):
        started[k].set()
        return {"k": k}

    seen = []
    for task, result in Pipelined(depth=2).map_unordered(compute, range(4)):
        seen.append(result["k"])
        if task + 1 < 4:
            # the driver is "writing" task's result now: the next one must start without us
            assert started[task + 1].wait(timeout=10), f"task {task + 1} did not start during the write of {task}"
    assert seen == [0, 1, 2, 3]


def test_errors_in_a_task_reach_the_driver():
    def compute(k):
        if k == 2:
            raise RuntimeError("boom in task 2")
        return k

    got = []
    with pytest.raises(RuntimeError, match="boom in task 2"):
        for _, r in Pipelined().map_unordered(compute, range(5)):
            got.append(r)
    assert got == [0, 1]


def test_default_scheduler_is_pipelined():
    assert isinstance(make_scheduler(), Pipelined)
    with pytest.raises(ValueError, match="depth"):
        Pipelined(depth=0)


def test_local_gpus_gives_each_worker_its_own_device():
    """One worker process per GPU: worker k sees only GPU k (CUDA_VISIBLE_DEVICES=k)."""
    import os

    with make_scheduler(2, gpus=True) as sched:
        seen = sched.client.run(lambda: os.environ.get("CUDA_VISIBLE_DEVICES"))
        assert sorted(seen.values()) == ["0", "1"]
        assert [r for _, r in sched.map_unordered(abs, [-3, -4])] in ([3, 4], [4, 3])
