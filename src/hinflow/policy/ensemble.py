"""Temporal ensembling of action chunks (ACT): average every prediction made for the current step."""
from __future__ import annotations

import numpy as np


def ensemble_weights(n: int, m: float) -> np.ndarray:
    """Normalised weights of n predictions for one step, oldest first: w_i = exp(-m i) / sum."""
    w = np.exp(-m * np.arange(n))
    return w / w.sum()


class TemporalEnsembler:
    def __init__(self, chunk: int, m: float = 0.01):
        self.chunk, self.m = chunk, m
        self.reset()

    def reset(self) -> None:
        self._preds: list[tuple[int, np.ndarray]] = []  # (step the chunk was predicted at, chunk (K, A))
        self._t = 0

    def update(self, chunk: np.ndarray) -> np.ndarray:
        """Add the chunk predicted now (K, A); return the action for now."""
        self._preds.append((self._t, np.asarray(chunk)))
        self._preds = [(s, c) for s, c in self._preds if self._t - s < self.chunk]
        acts = np.stack([c[self._t - s] for s, c in self._preds])  # oldest first
        self._t += 1
        return (ensemble_weights(len(acts), self.m)[:, None] * acts).sum(0)
