"""The one process pool behind every "run episodes elsewhere": collection, online rollouts, evaluation.

Each worker is spawned (not forked: the parent's renderer and torch threads must not leak into it), runs
`setup(*setup_args)` once and keeps what it returns (typically its own env and actor); `submit(fn, *args)` then
runs `fn(state, *args)` in some worker. `setup` and `fn` must be module-level functions (they are pickled).
`InOrder` keeps tasks for keys k, k+1, ... a fixed number ahead and hands their results back strictly in key
order, so a run does not depend on which worker picked a task up.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor

import torch

_STATE: dict = {}  # per worker process: what its setup returned


def _exit_with(parent: int, every_s: float = 1.0) -> None:
    """End this worker once the process that started it is gone. A parent killed outright (SIGKILL, or SIGTERM,
    which skips Python's clean-up) never shuts its pool down, and a worker left behind would keep rendering on
    cores that the next job, a planner's training say, counts on."""
    while os.getppid() == parent:
        time.sleep(every_s)
    os._exit(0)


def _init(setup: Callable, setup_args: tuple, threads: int, parent: int) -> None:
    threading.Thread(target=_exit_with, args=(parent,), daemon=True, name="exit-with-parent").start()
    torch.set_num_threads(threads)  # one core per worker: the learner or the other workers have the rest
    _STATE["state"] = setup(*setup_args)


def _call(fn: Callable, args: tuple):
    return fn(_STATE["state"], *args)


class SpawnPool:
    """`n` spawned worker processes, each set up once with `setup(*setup_args)` and `threads` torch threads."""

    def __init__(self, n: int, setup: Callable, *setup_args, threads: int = 1):
        if n < 1:
            raise ValueError(f"SpawnPool needs at least one worker, got {n}")
        self.n = n
        self._pool = ProcessPoolExecutor(n, mp_context=mp.get_context("spawn"), initializer=_init,
                                         initargs=(setup, setup_args, threads, os.getpid()))

    def submit(self, fn: Callable, *args) -> Future:
        """Run `fn(state, *args)` in a worker, `state` being what that worker's setup returned."""
        return self._pool.submit(_call, fn, args)

    def close(self, wait: bool = True) -> None:
        """Drop queued tasks; with `wait`, let the running ones finish (a worker cannot be stopped mid-step)."""
        self._pool.shutdown(wait=wait, cancel_futures=True)

    def __enter__(self) -> SpawnPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class InOrder:
    """Tasks for consecutive keys kept `ahead` in flight on a pool and returned strictly in key order.
    `next(k, task)` returns key k's result; `task(key) -> (fn, *args)` builds a task when its key is submitted
    (so what it captures, e.g. current weights, is taken then). `what` names a key in errors."""

    def __init__(self, pool: SpawnPool, ahead: int, what: str = "key"):
        self.pool, self.ahead, self.what = pool, ahead, what
        self.pending: deque[tuple[int, Future]] = deque()

    def next(self, key: int, task: Callable[[int], tuple]):
        if self.pending and self.pending[0][0] != key:
            raise ValueError(f"{self.what} {key} requested, but {self.what} {self.pending[0][0]} is next in flight")
        nxt = self.pending[-1][0] + 1 if self.pending else key
        while len(self.pending) < self.ahead:
            fn, *args = task(nxt)
            self.pending.append((nxt, self.pool.submit(fn, *args)))
            nxt += 1
        return self.pending.popleft()[1].result()

    def clear(self) -> None:
        self.pending.clear()
