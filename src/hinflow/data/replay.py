"""Replay buffer of the online phase: the demos (kept forever) plus the policy's own relabelled episodes.

Uniform over steps. When the online episodes exceed `capacity` steps the oldest online episode goes; demos
never do. Samples are built with PolicyDataset's item logic, so the learner sees exactly what pretraining saw.
"""
from __future__ import annotations

import numpy as np
from hinflow.data.datasets import PolicyDataset, random_batch
from hinflow.data.hdf5 import EpisodeData


class ReplayBuffer:
    def __init__(self, capacity: int, frame_stack: int, flow_len: int, chunk: int, seed: int = 0):
        self.capacity = capacity
        self.frame_stack, self.flow_len, self.chunk = frame_stack, flow_len, chunk
        self.demos: list[EpisodeData] = []
        self.online: list[EpisodeData] = []
        self.rng = np.random.default_rng(seed)
        self._ds = None

    def add_demo(self, ep: EpisodeData) -> None:
        self.demos.append(ep)
        self._ds = None

    def add(self, ep: EpisodeData) -> list[EpisodeData]:
        """Add an online episode; returns the episodes evicted to stay within capacity."""
        self.online.append(ep)
        evicted = []
        while sum(e.num_steps for e in self.online) > self.capacity and len(self.online) > 1:
            evicted.append(self.online.pop(0))
        self._ds = None
        return evicted

    @property
    def episodes(self) -> list[EpisodeData]:
        return self.demos + self.online

    def __len__(self) -> int:
        return sum(e.num_steps for e in self.episodes)

    @property
    def online_steps(self) -> int:
        return sum(e.num_steps for e in self.online)

    def sample(self, batch_size: int) -> dict:
        if self._ds is None:
            self._ds = PolicyDataset(self.episodes, self.frame_stack, self.flow_len, self.chunk)
        return random_batch(self._ds, batch_size, self.rng)

    def batches(self, n: int, batch_size: int):
        for _ in range(n):
            yield self.sample(batch_size)

    def fingerprint(self) -> list[tuple]:
        """What is in the buffer (for checks after resuming): (task, kind, seed, steps) per episode."""
        return [(e.task, e.kind, e.seed, e.num_steps) for e in self.episodes]

