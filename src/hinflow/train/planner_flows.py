"""Replace dataset flows with the planner's predictions (ATM (grid) trains its policy on predicted flows)."""
from __future__ import annotations

import copy

import numpy as np
import torch

from hinflow.agent.agent import resize
from hinflow.data.datasets import VIEW_ORDER, stack_frames
from hinflow.tracking.samplers import GridSampler


@torch.no_grad()
def with_planner_flows(episodes, planner, grid_views=("third", "wrist"), batch: int = 256):
    """Copies of `episodes` whose tracks are [grid query, planner's 16 predictions] on `grid_views`."""
    out = []
    size = planner.cfg.image_size
    for ep in episodes:
        ep = copy.copy(ep)
        ep.views = dict(ep.views)
        for view in grid_views:
            vd = copy.copy(ep.views[view])
            H = vd.video.shape[1]
            pts = GridSampler(H).sample() / H  # the grid is fixed: same points every frame
            T = len(vd.video)
            q = torch.from_numpy(np.repeat(pts[None], T, 0)).float()
            imgs = torch.from_numpy(stack_frames(np.stack([resize(f, size).transpose(2, 0, 1) for f in vd.video]),
                                              planner.cfg.frames))
            preds = [planner.predict(imgs[i:i + batch], q[i:i + batch],
                                     torch.full((len(q[i:i + batch]),), ep.task_id),
                                     torch.full((len(q[i:i + batch]),), VIEW_ORDER.index(view))).numpy()
                     for i in range(0, T, batch)]
            vd.tracks = np.concatenate([q.numpy()[:, None], np.concatenate(preds)], 1).astype(np.float32)
            vd.vis = np.ones(vd.tracks.shape[:3], bool)
            vd.points = q.numpy()
            vd.point_sets = 1
            ep.views[view] = vd
        out.append(ep)
    return out
