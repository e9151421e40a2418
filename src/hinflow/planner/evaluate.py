"""Planner accuracy on held-out videos against two reference predictors.

Errors are in pixels at 128 px (the paper's resolution), over visible positions, at future steps 4, 8, 16:
mean error and the fraction within 4 px. References: zero motion (every point stays put) and constant velocity
(each point keeps its last one-step displacement, from where it was at t - 1). `by_view` gives the same per camera;
`first_steps` the same per camera over plans from each video's first FIRST_STEPS frames only, where the arm stands as
at every reset and the approach is decided by where the objects are (a planner can be right on average and wrong
there: the mean over all steps hides it).
"""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import DataLoader

from hinflow.data.datasets import VIEW_ORDER

STEPS = (4, 8, 16)
EVAL_PX = 128
FIRST_STEPS = 6  # frames 0..5 of every video: the plans a policy commits its approach on


def _metrics(pred: np.ndarray, gt: np.ndarray, vis: np.ndarray) -> dict:
    """pred, gt (M, H, N, 2) in [0, 1]; vis (M, H, N)."""
    err = np.linalg.norm(pred - gt, axis=-1) * EVAL_PX
    out = {}
    for s in STEPS:
        e = err[:, s - 1][vis[:, s - 1]]
        out[f"px_err_at_{s}"] = float(e.mean())
        out[f"within_4px_at_{s}"] = float((e < 4).mean())
    return out


@torch.no_grad()
def evaluate_planner(model, dataset, batch_size: int = 256) -> dict:
    """dataset: PlannerDataset (held-out episodes). Returns {"planner": {...}, "zero_motion": ..., "constant_velocity": ...}."""
    model.eval()
    preds, gts, vis, queries, views = [], [], [], [], []
    for b in DataLoader(dataset, batch_size=batch_size, shuffle=False):
        preds.append(model.predict(b["image"], b["points"], b["task_id"], b["view_id"]).numpy())
        gts.append(b["tracks"].numpy())
        vis.append(b["vis"].numpy())
        queries.append(b["points"].numpy())
        views.append(b["view_id"].numpy())
    pred, gt, vis, q, view = map(np.concatenate, (preds, gts, vis, queries, views))
    H = gt.shape[1]
    past, past_ok = _past_positions(dataset)
    velocity = np.where(past_ok[..., None], q - past, 0.0)
    const_vel = q[:, None] + np.arange(1, H + 1)[None, :, None, None] * velocity[:, None]
    zero = np.repeat(q[:, None], H, 1)
    refs = {"planner": pred, "zero_motion": zero, "constant_velocity": const_vel}
    # per camera: the wrist camera rides on the arm, so its points move with the arm's own motion
    by_view = {name: {k: _metrics(p[view == i], gt[view == i], vis[view == i]) for k, p in refs.items()}
               for i, name in enumerate(VIEW_ORDER) if (view == i).any()}
    start = np.array([t < FIRST_STEPS for _, t, _ in dataset.index])
    first = {name: {k: _metrics(p[sel], gt[sel], vis[sel]) for k, p in refs.items()}
             for i, name in enumerate(VIEW_ORDER) if (sel := start & (view == i)).any()}
    return {**{k: _metrics(p, gt, vis) for k, p in refs.items()}, "by_view": by_view,
            "first_steps": {"frames": FIRST_STEPS, **first}, "items": int(len(gt)),
            "visible_fraction": float(vis.mean())}


def _past_positions(dataset) -> tuple[np.ndarray, np.ndarray]:
    past, ok = [], []
    for e, t, v in dataset.index:
        vd = dataset.episodes[e].views[dataset.views[v]]
        if vd.past is None:
            raise ValueError("the constant-velocity reference needs '/root/<view>/past' in the episodes")
        c = vd.point_set(0)  # the set PlannerDataset reads
        past.append(vd.past[t, c])
        ok.append(vd.past_vis[t, c] & vd.vis[t, 0, c])
    return np.stack(past), np.stack(ok)
