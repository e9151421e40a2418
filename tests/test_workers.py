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


_ORPHAN_PARENT = """
import sys, time
sys.path.insert(0, {tests!r})
from hinflow.workers import SpawnPool
from test_workers import _setup, _task

if __name__ == "__main__":
    pool = SpawnPool(2, _setup, 0)
    pids = {{pool.submit(_task, i).result()[1] for i in range(8)}}
    print(" ".join(map(str, sorted(pids))), flush=True)
    time.sleep(600)
"""


def test_workers_end_when_their_parent_is_killed_outright(tmp_path):
    """A parent killed with SIGKILL never shuts its pool down; its workers notice within seconds and end, instead of
    rendering on beside the next job."""
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    script = tmp_path / "parent.py"
    script.write_text(_ORPHAN_PARENT.format(tests=str(Path(__file__).parent)))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    workers = [int(p) for p in parent.stdout.readline().split()]
    assert workers and all(_alive(p) for p in workers)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 15
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    assert not any(_alive(p) for p in workers)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False
