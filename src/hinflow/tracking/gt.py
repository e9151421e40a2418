"""Ground-truth point tracking from simulator state (the default tracker in simulation).

A query pixel at frame t0 is lifted to 3-D with the rendered depth, attached to the body its segmentation id
names (stored in that body's frame), carried along by the body's recorded poses, and projected back into the
same camera at each later frame (whose pose may change: the wrist camera). A point is visible where it lands
inside the image in front of the camera, the rendered depth there agrees with its own depth (so the body's far
side and anything clearly in front of it are flagged), and the pixel's segmentation shows its own body: depth
alone cannot see an occluder in contact, such as fingers closed around a 2 cm sphere. Everything is vectorised over queries and points, so a whole
finished episode is relabelled from its recording without re-simulating.
"""
from __future__ import annotations

import numpy as np

from hinflow.tracking.base import Clip, TrackerInputError, frames_at
from hinflow.tracking.geometry import backproject, invert, pixel_index, project, transform


class GroundTruthTracker:
    name = "gt"

    def __init__(self, depth_tol: float = 0.01, depth_tol_rel: float = 0.01, check_segmentation: bool = True):
        # Visible if |rendered depth - point depth| < depth_tol + depth_tol_rel * depth (metres); 1 cm covers the
        # 1 mm depth quantisation and the slope of surfaces inside one pixel at table-top distances.
        self.depth_tol = depth_tol
        self.depth_tol_rel = depth_tol_rel
        self.check_segmentation = check_segmentation

    def track(self, clip: Clip, t0: np.ndarray, queries: np.ndarray, horizon: int,
              offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        missing = [k for k in ("depth", "seg", "K", "E", "body_poses") if getattr(clip, k) is None]
        if missing:
            raise TrackerInputError(
                f"the ground-truth tracker needs simulator recordings; this clip lacks {missing}. "
                "Use a video tracker (--tracker lk or cotracker) for videos without simulator state."
            )
        t0 = np.asarray(t0, np.int64)
        queries = np.asarray(queries, np.float64)
        T, H, W = clip.depth.shape
        Q, N, _ = queries.shape

        # Lift each query to its body's frame.
        row, col, inside0 = pixel_index(queries, H, W)
        tq = t0[:, None]
        z0 = clip.depth[tq, row, col].astype(np.float64)  # (Q, N)
        body = clip.seg[tq, row, col].astype(np.int64)  # (Q, N)
        world0 = backproject(queries, z0, clip.K[t0], clip.E[t0])  # (Q, N, 3)
        to_body = invert(clip.body_poses[tq, body].astype(np.float64))  # (Q, N, 4, 4)
        local = transform(to_body, world0)
        valid = inside0 & (z0 > 0)

        offsets = np.arange(horizon + 1) if offsets is None else np.asarray(offsets)
        frames = frames_at(t0, offsets, T)  # (Q, K)
        poses = clip.body_poses[frames[:, :, None], body[:, None, :]].astype(np.float64)  # (Q, H+1, N, 4, 4)
        world = transform(poses, local[:, None])  # (Q, H+1, N, 3)
        uv, z = project(world, clip.K[frames], clip.E[frames])  # (Q, H+1, N, 2), (Q, H+1, N)

        r, c, inside = pixel_index(uv, H, W)
        rendered = clip.depth[frames[:, :, None], r, c]
        visible = inside & (z > 0) & (rendered > 0) & (np.abs(rendered - z) < self.depth_tol + self.depth_tol_rel * z)
        if self.check_segmentation:
            visible &= clip.seg[frames[:, :, None], r, c] == body[:, None]
        visible &= valid[:, None]
        # Points with no depth at the query (nothing hit) cannot be lifted: they stay where they were asked.
        uv = np.where(valid[:, None, :, None], uv, queries[:, None])
        uv[:, offsets == 0] = queries[:, None]  # the query frame gives back the query exactly
        return uv.astype(np.float32), visible
