"""Query-point samplers: where on the image the planner and policy look.

`TaskCentricSampler` (third-person view): `count` points uniformly inside each body group's segmentation mask,
in the task registry's order. When a group is not visible, its last visible points are reused, so the number
of points (and their order, which the policy's flow input depends on) never changes. Before a group has ever
been seen, its points are taken from the other groups' masks, or the whole image if nothing is visible.

`GridSampler` (wrist view): a fixed double 4x4 grid (32 points), the same every frame.
All samplers return continuous pixel coordinates (N, 2) at pixel centres.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np


class PointSampler(Protocol):
    num_points: int

    def reset(self) -> None: ...

    def sample(self, seg: np.ndarray | None, rng: np.random.Generator) -> np.ndarray: ...


def sample_frames(sampler: PointSampler, seg: np.ndarray | None, length: int, rng: np.random.Generator,
                  sets: int = 1) -> np.ndarray:
    """(T, sets x N, 2) query points for every frame of an episode, sampled in time order (history matters);
    `sets` independent passes side by side, drawn one after another (so the first is what sets=1 draws)."""
    frames = [None if seg is None else seg[t] for t in range(length)]
    if isinstance(sampler, TaskCentricSampler) and seg is not None and sets > 1:  # find the mask pixels once
        frames = [sampler.pixels(f) for f in frames]
    out = []
    for _ in range(sets):
        sampler.reset()
        out.append(np.stack([sampler.sample(f, rng) for f in frames]))
    return np.concatenate(out, axis=1)


@dataclass
class PointGroup:
    name: str
    ids: np.ndarray  # segmentation ids whose union is this group's mask
    count: int


class TaskCentricSampler:
    def __init__(self, groups: Sequence[PointGroup]):
        self.groups = list(groups)
        self.num_points = sum(g.count for g in self.groups)
        self._last: dict[str, np.ndarray] = {}

    @classmethod
    def from_task(cls, spec, body_names: Sequence[str]) -> "TaskCentricSampler":
        """Resolve the task registry's body names against a scene's segmentation id -> name table."""
        groups = []
        for b in spec.bodies:
            ids = np.array([i for i, n in enumerate(body_names) if n in b.seg_names], np.int64)
            if len(ids) == 0:
                raise KeyError(f"task {spec.name}: none of {b.seg_names} is in the scene ({sorted(set(body_names))})")
            groups.append(PointGroup(b.name, ids, b.count))
        return cls(groups)

    def reset(self) -> None:
        self._last.clear()

    def pixels(self, seg: np.ndarray) -> "GroupPixels":
        """Each group's mask pixels in a segmentation image; `sample` accepts these instead of the image."""
        masks = [np.isin(seg, g.ids) for g in self.groups]
        return GroupPixels([np.nonzero(m) for m in masks], np.logical_or.reduce(masks))

    @staticmethod
    def _draw(rows: np.ndarray, cols: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
        pick = rng.choice(len(rows), size=count, replace=len(rows) < count)
        return np.stack([cols[pick] + 0.5, rows[pick] + 0.5], -1).astype(np.float32)

    def sample(self, seg: "np.ndarray | GroupPixels", rng: np.random.Generator) -> np.ndarray:
        if seg is None:
            raise ValueError("the task-centric sampler needs a segmentation (or mask label) image")
        px = seg if isinstance(seg, GroupPixels) else self.pixels(seg)
        out = []
        for g, (rows, cols) in zip(self.groups, px.groups):
            if len(rows):
                pts = self._draw(rows, cols, g.count, rng)
                self._last[g.name] = pts
            elif g.name in self._last:
                pts = self._last[g.name]
            else:
                rows, cols = np.nonzero(px.union if px.union.any() else np.ones_like(px.union))
                pts = self._draw(rows, cols, g.count, rng)
            out.append(pts)
        return np.concatenate(out)


@dataclass
class GroupPixels:
    """(rows, cols) of each group's mask in one segmentation image, and the union mask (read only when a group
    has never been seen, so its pixels are not looked up on every frame)."""
    groups: list[tuple[np.ndarray, np.ndarray]]
    union: np.ndarray


class GridSampler:
    """ATM's double grid: a 4x4 grid over [0.05, 0.85] and another over [0.15, 0.95] of the image (32 points)."""

    def __init__(self, image_size: int, n: int = 4):
        lin1, lin2 = np.linspace(0.05, 0.85, n), np.linspace(0.15, 0.95, n)
        g = [np.stack(np.meshgrid(lin, lin, indexing="xy"), -1).reshape(-1, 2) for lin in (lin1, lin2)]
        unit = np.concatenate(g)
        # Snap to pixel centres so depth/segmentation lookups and back-projection agree exactly.
        self.points = (np.floor(unit * image_size) + 0.5).astype(np.float32)
        self.num_points = len(self.points)

    def reset(self) -> None:
        pass

    def sample(self, seg: np.ndarray | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.points.copy()
