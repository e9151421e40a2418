"""Run one episode with any actor and keep every observation (for relabelling, datasets and videos)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass
class Episode:
    observations: list[dict] = field(default_factory=list)  # T + 1 observations (the last one follows the last action)
    actions: list[np.ndarray] = field(default_factory=list)  # T actions
    success: list[bool] = field(default_factory=list)  # T per-step success flags, for evaluation only
    seed: int | None = None

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def succeeded(self) -> bool:
        return any(self.success)


def run_episode(env, act: Callable[[dict], np.ndarray], seed: int, max_steps: int | None = None,
                on_reset: Callable[[dict], None] | None = None,
                stop_when: Callable[[Episode], bool] | None = None) -> Episode:
    """Reset `env` with `seed` and step `act(obs)` until the horizon (or `stop_when(episode)` holds)."""
    obs, _ = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(obs)
    ep = Episode(observations=[obs], seed=seed)
    steps = max_steps or env.spec_.horizon
    for _ in range(steps):
        a = np.asarray(act(obs), np.float32)
        obs, _, terminated, truncated, info = env.step(a)
        ep.observations.append(obs)
        ep.actions.append(a)
        ep.success.append(bool(info["success"]))
        if terminated or truncated or (stop_when is not None and stop_when(ep)):
            break
    return ep
