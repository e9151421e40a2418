"""Online rollouts in worker processes, so the env steps on one core while the learner updates on another.

Each worker owns an environment and a copy of the actor (policy + frozen planner). The learner submits an
episode together with the current policy weights and collects finished episodes in submission order; with
`n` workers, `n` episodes are in flight while the learner trains, so an episode acts with weights that miss
the updates of up to `n` earlier episodes (the usual actor-learner lag; the paper's loop has none, and
`--env-workers 0`, the default, keeps it that way). Episode k always uses env seed `env_seed(k)` and noise
stream `noise_seed(k)`, so a run does not depend on which worker picked the episode up.

Workers are spawned (not forked): the parent's renderer and torch threads must not leak into them.
"""
from __future__ import annotations

import multiprocessing as mp
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

_WORKER: dict = {}  # per worker process: env, actor, policy


def _init_worker(policy_path: str, planner_path: str | None, actor_kwargs: dict) -> None:
    from hinflow.eval.rollouts import worker_actor

    _WORKER.update(worker_actor(policy_path, planner_path, **actor_kwargs))


def _rollout(state_dict: dict, env_seed: int, noise_seed: list[int], max_steps: int | None):
    from hinflow.envs.rollout import run_episode

    policy, actor = _WORKER["policy"], _WORKER["actor"]
    policy.load_state_dict(state_dict)
    policy.eval()
    actor.rng = np.random.default_rng(noise_seed)  # query sampling and exploration noise of this episode only
    actor.reset()
    return run_episode(_WORKER["env"], actor, env_seed, max_steps)


class RolloutWorkers:
    """`n` processes that run whole episodes; `next(k)` returns episode k and leaves `n` episodes in flight."""

    def __init__(self, n: int, policy_path: Path, planner_path: Path | None, actor_kwargs: dict,
                 env_seed, noise_seed, max_steps: int | None):
        self.n, self.env_seed, self.noise_seed, self.max_steps = n, env_seed, noise_seed, max_steps
        self.pool = ProcessPoolExecutor(n, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                        initargs=(str(policy_path), planner_path and str(planner_path), actor_kwargs))
        self.pending: deque[tuple[int, Future]] = deque()

    def next(self, k: int, policy: torch.nn.Module):
        """Episode k (k must follow the previous call's k by one), acted with the current or slightly older weights."""
        if self.pending and self.pending[0][0] != k:
            raise ValueError(f"episode {k} requested, but episode {self.pending[0][0]} is next in flight")
        weights = {name: t.detach().cpu().clone() for name, t in policy.state_dict().items()}  # workers act on the CPU
        nxt = self.pending[-1][0] + 1 if self.pending else k
        while len(self.pending) < self.n + 1:  # n running while the learner works on episode k, one queued
            self.pending.append((nxt, self.pool.submit(_rollout, weights, self.env_seed(nxt), self.noise_seed(nxt),
                                                       self.max_steps)))
            nxt += 1
        return self.pending.popleft()[1].result()

    def close(self) -> None:
        """Drop queued episodes; wait for the ones already running (a worker cannot be stopped mid-step)."""
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.pending.clear()
