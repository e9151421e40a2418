"""Label every step of a recorded episode with flows: query points sampled at t, their positions t..t+H."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hinflow.tracking.base import Clip, Tracker
from hinflow.tracking.samplers import GridSampler, PointSampler, TaskCentricSampler, sample_frames

FLOW_HORIZON = 16  # the planner predicts 16 future positions; the policy reads the first 8


@dataclass
class ViewFlows:
    points: np.ndarray  # (T, N, 2) query pixels at each step
    tracks: np.ndarray  # (T, H + 1, N, 2) pixels; tracks[t, 0] == points[t]
    visible: np.ndarray  # (T, H + 1, N) bool
    past: np.ndarray  # (T, N, 2) pixels: where the points queried at t were at t - 1 (for velocity baselines)
    past_visible: np.ndarray  # (T, N) bool
    sets: int = 1  # N = sets x the sampler's count: independent draws side by side (see label_clip)


def default_samplers(spec, body_names, image_size: int) -> dict[str, PointSampler]:
    """The paper's query points: task-centric on the third-person view, the fixed 32-point grid on the wrist."""
    return {"third": TaskCentricSampler.from_task(spec, body_names), "wrist": GridSampler(image_size)}


def label_clip(clip: Clip, sampler: PointSampler, tracker: Tracker, rng: np.random.Generator,
               horizon: int = FLOW_HORIZON, sets: int = 1) -> ViewFlows:
    """Flows of every step. With `sets` > 1 the query points of each step are drawn `sets` times independently and
    stored side by side (set r is points[:, r*n:(r+1)*n]); training picks one set per sample, so a handful of
    demos teach the policy flows from many different query points (the authors' code keeps 16 sets per step,
    `track_repeat`; the paper does not mention it). Set 0 is what `sets=1` draws."""
    T = len(clip)
    if isinstance(sampler, GridSampler):  # fixed points: every set would be the same
        sets = 1
    points = sample_frames(sampler, clip.seg, T, rng, sets)
    tracks, visible = tracker.track(clip, np.arange(T), points, horizon)
    past, past_visible = tracker.track(clip, np.arange(T), points, 1, offsets=np.array([-1]))
    return ViewFlows(points, tracks, visible, past[:, 0], past_visible[:, 0], sets)


def label_episode(observations, samplers: dict[str, PointSampler], tracker: Tracker, rng: np.random.Generator,
                  horizon: int = FLOW_HORIZON, sets: int = 1) -> dict[str, ViewFlows]:
    return {view: label_clip(Clip.from_observations(observations, view), s, tracker, rng, horizon, sets)
            for view, s in samplers.items()}
