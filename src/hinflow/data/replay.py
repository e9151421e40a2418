"""Replay buffer of the online phase: the demos (kept forever) plus the policy's own relabelled episodes.

Uniform over steps by default (the paper, the authors' code). With `demo_fraction` f > 0, each batch instead takes
a fixed round(f * batch) items from the demos and the rest from the online episodes (RLPD-style symmetric sampling),
so the demos' share of the gradient does not shrink as the buffer grows. When the online episodes exceed
`capacity` steps the oldest online episode goes; demos never do. Samples are built with PolicyDataset's item
logic, so the learner sees exactly what pretraining saw.
"""
from __future__ import annotations

import numpy as np
import torch
from hinflow.data.datasets import PolicyDataset, random_batch
from hinflow.data.hdf5 import EpisodeData


class ReplayBuffer:
    def __init__(self, capacity: int, frame_stack: int, flow_len: int, chunk: int, seed: int = 0,
                 demo_fraction: float = 0.0):
        if not 0 <= demo_fraction <= 1:
            raise ValueError(f"demo_fraction must be in [0, 1] (0 = uniform over all steps), not {demo_fraction}")
        self.capacity, self.demo_fraction = capacity, demo_fraction
        self.frame_stack, self.flow_len, self.chunk = frame_stack, flow_len, chunk
        self.demos: list[EpisodeData] = []
        self.online: list[EpisodeData] = []
        self.rng = np.random.default_rng(seed)
        self._ds: dict[str, PolicyDataset] = {}  # built lazily per episode group, dropped when the group changes

    def add_demo(self, ep: EpisodeData) -> None:
        self.demos.append(ep)
        self._ds.clear()

    def add(self, ep: EpisodeData) -> list[EpisodeData]:
        """Add an online episode; returns the episodes evicted to stay within capacity."""
        self.online.append(ep)
        evicted = []
        while sum(e.num_steps for e in self.online) > self.capacity and len(self.online) > 1:
            evicted.append(self.online.pop(0))
        self._ds.pop("online", None)
        self._ds.pop("all", None)
        return evicted

    @property
    def episodes(self) -> list[EpisodeData]:
        return self.demos + self.online

    def __len__(self) -> int:
        return sum(e.num_steps for e in self.episodes)

    @property
    def online_steps(self) -> int:
        return sum(e.num_steps for e in self.online)

    def _dataset(self, group: str) -> PolicyDataset:
        if group not in self._ds:
            eps = {"demos": self.demos, "online": self.online, "all": self.episodes}[group]
            self._ds[group] = PolicyDataset(eps, self.frame_stack, self.flow_len, self.chunk)
        return self._ds[group]

    def sample(self, batch_size: int) -> dict:
        if self.demo_fraction == 0 or not self.online or not self.demos:
            return random_batch(self._dataset("all"), batch_size, self.rng)
        n_demo = round(self.demo_fraction * batch_size)
        parts = [random_batch(self._dataset(g), n, self.rng)
                 for g, n in (("demos", n_demo), ("online", batch_size - n_demo)) if n > 0]
        return parts[0] if len(parts) == 1 else {k: torch.cat([p[k] for p in parts]) for k in parts[0]}

    def peek_batch(self, batch_size: int) -> dict:
        """A batch like the next one, leaving the sampling RNG where it was (to time an update on real data)."""
        state = self.rng.bit_generator.state
        try:
            return self.sample(batch_size)
        finally:
            self.rng.bit_generator.state = state

    def batches(self, n: int, batch_size: int):
        for _ in range(n):
            yield self.sample(batch_size)

    def fingerprint(self) -> list[tuple]:
        """What is in the buffer (for checks after resuming): (task, kind, seed, steps) per episode."""
        return [(e.task, e.kind, e.seed, e.num_steps) for e in self.episodes]

