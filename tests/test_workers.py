"""The process pool behind collection, online rollouts and evaluation (hinflow.workers)."""
import os
from concurrent.futures import Future

import pytest

from hinflow.workers import InOrder, SpawnPool


def _setup(base: int) -> dict:
    return {"base": base, "pid": os.getpid()}


def _task(state: dict, x: int):
    import torch

    return state["base"] + x, state["pid"], torch.get_num_threads()


def test_spawn_pool_sets_each_worker_up_once_and_runs_tasks_there():
    with SpawnPool(1, _setup, 100) as pool:
        results = [pool.submit(_task, x).result(timeout=120) for x in (1, 2)]
    assert [r[0] for r in results] == [101, 102]
    assert results[0][1] == results[1][1] != os.getpid()  # one worker process, set up once, not this one
    assert results[0][2] == 1  # one torch thread per worker


class _Immediate:
    """A pool that runs each task on submission and records the order."""

    def __init__(self):
        self.submitted = []

    def submit(self, fn, *args) -> Future:
        self.submitted.append(args[0])
        f = Future()
        f.set_result(fn(*args))
        return f


def test_in_order_keeps_tasks_ahead_builds_them_when_submitted_and_refuses_skipped_keys():
    pool = _Immediate()
    queue = InOrder(pool, 3, "episode")
    weights = {"version": 0}

    def task(k):
        return (lambda key, w: (key, w), k, weights["version"])

    assert queue.next(5, task) == (5, 0)
    assert pool.submitted == [5, 6, 7]  # three in flight from the first call
    weights["version"] = 1
    assert queue.next(6, task) == (6, 0)  # submitted earlier: it carries what it captured then
    assert pool.submitted[-1] == 8 and queue.next(7, task) == (7, 0) and queue.next(8, task) == (8, 1)
    with pytest.raises(ValueError, match="episode 12 requested, but episode 9 is next in flight"):
        queue.next(12, task)
