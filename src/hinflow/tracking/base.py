"""What every point tracker reads and returns.

A `Clip` is one camera view of one recorded episode. Video trackers (Lucas-Kanade, CoTracker) read only `rgb`;
the simulator's ground-truth tracker also needs depth, segmentation, camera parameters and body poses, which the
simulator recorded at every step.

Coordinates are continuous pixels: pixel (i, j) covers x in [j, j+1), y in [i, i+1), so its centre is
(j + 0.5, i + 0.5). Tracks are returned in pixels; datasets store them divided by the image size ([0, 1]).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from hinflow.errors import HinflowError


@dataclass
class Clip:
    rgb: np.ndarray  # (T, H, W, 3) uint8
    depth: np.ndarray | None = None  # (T, H, W) float32 metres, 0 = no hit
    seg: np.ndarray | None = None  # (T, H, W) int segmentation ids
    K: np.ndarray | None = None  # (T, 3, 3)
    E: np.ndarray | None = None  # (T, 3, 4) world -> camera (OpenCV)
    body_poses: np.ndarray | None = None  # (T, num_ids, 4, 4) body -> world

    def __len__(self) -> int:
        return len(self.rgb)

    @property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[1], self.rgb.shape[2]

    @classmethod
    def from_observations(cls, observations: Sequence[dict], view: str) -> "Clip":
        """Stack env observations (see hinflow.envs.base) of one view into a clip."""
        first = observations[0]

        def stack(get):
            return np.stack([get(o) for o in observations])

        has_sim = "body_poses" in first and first.get("depth") is not None
        return cls(
            rgb=stack(lambda o: o["rgb"][view]),
            depth=stack(lambda o: o["depth"][view]) if has_sim else None,
            seg=stack(lambda o: o["seg"][view]) if view in first.get("seg", {}) else None,
            K=stack(lambda o: o["cams"][view]["K"]) if has_sim else None,
            E=stack(lambda o: o["cams"][view]["E"]) if has_sim else None,
            body_poses=stack(lambda o: o["body_poses"]) if has_sim else None,
        )


class Tracker(Protocol):
    """Tracks query points forward through a clip.

    track(clip, t0 (Q,) int, queries (Q, N, 2) pixels at frame t0[q], horizon H, offsets=None)
      -> tracks (Q, K, N, 2) pixels, visible (Q, K, N) bool, at frames t0 + offsets; offsets default to
      0, 1, ..., H (so index 0 is the query itself). Negative offsets look back in time.
    Frames past either end of the clip repeat the end frame (the scene holds still outside the episode).
    """

    name: str

    def track(self, clip: Clip, t0: np.ndarray, queries: np.ndarray, horizon: int,
              offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        ...


def frames_at(t0: np.ndarray, offsets: np.ndarray, length: int) -> np.ndarray:
    """(Q, K) frame index t0 + offset, clamped to the clip (the scene holds still outside it)."""
    return np.clip(np.asarray(t0)[:, None] + np.asarray(offsets)[None], 0, length - 1)


class TrackerInputError(HinflowError, ValueError):
    pass
