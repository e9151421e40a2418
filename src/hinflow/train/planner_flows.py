"""Dataset flows replaced by the planner's predictions.

ATM (grid) trains its policy on the planner's flows of a fixed grid (`with_planner_flows`). HinFlow's demos may
also be given twice (`with_planner_copies`): once with their exact flows, once with the flows the planner predicts
from the same query points and frames, so that the policy also learns the demo's actions from flows as imprecise
as those it acts on.
"""
from __future__ import annotations

import copy
from typing import Literal

import numpy as np
import torch

from hinflow.data.datasets import resize
from hinflow.data.datasets import VIEW_ORDER, stack_frames
from hinflow.tracking.samplers import GridSampler

# Which flows the demos teach the policy with (PretrainConfig.demo_flows)
DemoFlows = Literal["exact", "exact+planner"]


@torch.no_grad()
def predict_view(planner, video: np.ndarray, queries: np.ndarray, task_id: int, view: str,
                 batch: int = 256) -> np.ndarray:
    """The planner's tracks (T, horizon, N, 2) of query points `queries` (T, N, 2) in [0, 1] at every frame of
    one view's `video` (T, H, W, 3); each step sees the frames the planner reads (PlannerConfig.frames)."""
    size = planner.cfg.image_size
    imgs = torch.from_numpy(stack_frames(np.stack([resize(f, size).transpose(2, 0, 1) for f in video]),
                                         planner.cfg.frames))
    q = torch.from_numpy(np.ascontiguousarray(queries)).float()
    T = len(video)
    return np.concatenate([planner.predict(imgs[i:i + batch], q[i:i + batch],
                                           torch.full((len(q[i:i + batch]),), task_id),
                                           torch.full((len(q[i:i + batch]),), VIEW_ORDER.index(view))).numpy()
                           for i in range(0, T, batch)])


def _with_views_replaced(episodes, views, replace):
    """Shallow copies of `episodes` whose data of each view in `views` is `replace(copy of the view's data,
    episode)`; the episodes given are left as they are."""
    out = []
    for ep in episodes:
        ep = copy.copy(ep)
        ep.views = dict(ep.views)
        for view in views:
            ep.views[view] = replace(copy.copy(ep.views[view]), ep, view)
        out.append(ep)
    return out


def with_planner_flows(episodes, planner, grid_views=("third", "wrist"), batch: int = 256):
    """Copies of `episodes` whose tracks are [grid query, planner's 16 predictions] on `grid_views`."""

    def grid_flows(vd, ep, view):
        H = vd.video.shape[1]
        pts = GridSampler(H).sample() / H  # the grid is fixed: same points every frame
        q = np.repeat(pts[None], len(vd.video), 0).astype(np.float32)
        pred = predict_view(planner, vd.video, q, ep.task_id, view, batch)
        vd.tracks = np.concatenate([q[:, None], pred], 1).astype(np.float32)
        vd.vis = np.ones(vd.tracks.shape[:3], bool)
        vd.points = q
        vd.point_sets = 1
        return vd

    return _with_views_replaced(episodes, grid_views, grid_flows)


def with_planner_copies(episodes, planner, views=VIEW_ORDER, batch: int = 256):
    """Copies of `episodes` whose tracks past the query points are the planner's predictions from those points,
    each query-point set planned on its own (as when acting); visibility all true, as the planner's flows are."""

    def planned_flows(vd, ep, view):
        tracks = vd.tracks.copy()
        horizon = tracks.shape[1] - 1
        for r in range(vd.point_sets):
            c = vd.point_set(r)
            tracks[:, 1:, c] = predict_view(planner, vd.video, tracks[:, 0, c], ep.task_id, view, batch)[:, :horizon]
        vd.tracks = tracks
        vd.vis = np.ones(tracks.shape[:3], bool)
        return vd

    return _with_views_replaced(episodes, views, planned_flows)
