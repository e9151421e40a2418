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


def default_samplers(spec, body_names, image_size: int) -> dict[str, PointSampler]:
    """The paper's query points: task-centric on the third-person view, the fixed 32-point grid on the wrist."""
    return {"third": TaskCentricSampler.from_task(spec, body_names), "wrist": GridSampler(image_size)}


def label_clip(clip: Clip, sampler: PointSampler, tracker: Tracker, rng: np.random.Generator,
               horizon: int = FLOW_HORIZON) -> ViewFlows:
    T = len(clip)
    points = sample_frames(sampler, clip.seg, T, rng)
    tracks, visible = tracker.track(clip, np.arange(T), points, horizon)
    past, past_visible = tracker.track(clip, np.arange(T), points, 1, offsets=np.array([-1]))
    return ViewFlows(points, tracks, visible, past[:, 0], past_visible[:, 0])


def label_episode(observations, samplers: dict[str, PointSampler], tracker: Tracker, rng: np.random.Generator,
                  horizon: int = FLOW_HORIZON) -> dict[str, ViewFlows]:
    return {view: label_clip(Clip.from_observations(observations, view), s, tracker, rng, horizon)
            for view, s in samplers.items()}
