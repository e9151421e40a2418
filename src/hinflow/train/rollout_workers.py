"""Online rollouts in worker processes, so the env steps on one core while the learner updates on another.

Each worker owns an environment and a copy of the actor (policy + frozen planner). The learner submits an
episode together with the current policy weights and collects finished episodes in submission order; with
`n` workers, `n` episodes are in flight while the learner trains, so an episode acts with weights that miss
the updates of up to `n` earlier episodes (the usual actor-learner lag; the paper's loop has none, and
`--env-workers 0`, the default, keeps it that way). Episode k always uses env seed `env_seed(k)` and noise
stream `noise_seed(k)`, so a run does not depend on which worker picked the episode up.

The processes are a hinflow.workers.SpawnPool.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from hinflow.envs.rollout import run_episode
from hinflow.eval.rollouts import worker_actor
from hinflow.workers import InOrder, SpawnPool


def _rollout(worker: dict, state_dict: dict, env_seed: int, noise_seed: list[int], max_steps: int | None):
    policy, actor = worker["policy"], worker["actor"]
    policy.load_state_dict(state_dict)
    policy.eval()
    actor.rng = np.random.default_rng(noise_seed)  # query sampling and exploration noise of this episode only
    actor.reset()
    return run_episode(worker["env"], actor, env_seed, max_steps)


class RolloutWorkers:
    """`n` processes that run whole episodes; `next(k)` returns episode k and leaves `n` episodes in flight."""

    def __init__(self, n: int, policy_path: Path, planner_path: Path | None, actor_kwargs: dict,
                 env_seed, noise_seed, max_steps: int | None):
        self.env_seed, self.noise_seed, self.max_steps = env_seed, noise_seed, max_steps
        self.pool = SpawnPool(n, worker_actor, str(policy_path), planner_path and str(planner_path), actor_kwargs)
        self.queue = InOrder(self.pool, n + 1, "episode")  # n running while the learner works on episode k, one queued

    def next(self, k: int, policy: torch.nn.Module):
        """Episode k (k must follow the previous call's k by one), acted with the current or slightly older weights."""
        weights = {name: t.detach().cpu().clone() for name, t in policy.state_dict().items()}  # workers act on the CPU
        return self.queue.next(k, lambda j: (_rollout, weights, self.env_seed(j), self.noise_seed(j), self.max_steps))

    def close(self) -> None:
        """Drop queued episodes; wait for the ones already running (a worker cannot be stopped mid-step)."""
        self.pool.close()
        self.queue.clear()
