"""Torch datasets over episode files (or in-memory episodes): one for the planner, one for the policy.

Episodes are held in memory as uint8 (resized once at load to the model's resolution); tracks are in [0, 1]
and so do not depend on the resolution. Augmentation is applied per batch on the training side
(hinflow.data.augment), where it is vectorised.
"""
from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, default_collate

from hinflow.data.hdf5 import EpisodeData, episode_files, read_episode

VIEW_ORDER = ("third", "wrist")


def frame_inputs(ep: EpisodeData, views: Sequence[str], frames: np.ndarray) -> dict:
    """The image and proprio inputs of the given frames: images (V, F, 3, H, W) uint8, proprio (F, P)."""
    return {"images": torch.from_numpy(np.stack([ep.views[v].video[frames].transpose(0, 3, 1, 2) for v in views])),
            "proprio": torch.from_numpy(ep.proprio[frames].astype(np.float32))}


def random_batch(dataset: Dataset, batch_size: int, rng: np.random.Generator) -> dict:
    """A batch of items drawn uniformly with replacement."""
    return default_collate([dataset[int(i)] for i in rng.integers(0, len(dataset), batch_size)])


def resize(img: np.ndarray, size: int) -> np.ndarray:
    """One square frame at `size` px, area-averaged: how every model input is resized, in training and acting."""
    return img if img.shape[0] == size else cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)


def push_padded(window: deque, item) -> None:
    """Append to a fixed-length window; at the start of an episode the first item fills the places before it
    (as stack_frames pads a recorded episode's first frames)."""
    while len(window) < window.maxlen - 1:
        window.append(item)
    window.append(item)


def _resize_video(video: np.ndarray, size: int) -> np.ndarray:
    return video if video.shape[1] == size else np.stack([resize(f, size) for f in video])


def load_episodes(sources: Sequence[str | Path | EpisodeData] | str | Path, image_size: int | None = None,
                  max_episodes: int | None = None) -> list[EpisodeData]:
    """Read a dataset folder, a list of files, or pass in-memory episodes through; resize videos to image_size."""
    if isinstance(sources, (str, Path)):
        sources = episode_files(sources)
    eps = []
    for s in list(sources)[:max_episodes]:
        ep = s if isinstance(s, EpisodeData) else read_episode(s)
        if image_size is not None:
            for v in ep.views.values():
                v.video = _resize_video(v.video, image_size)
        eps.append(ep)
    return eps


def stack_frames(video: np.ndarray, frames: int) -> np.ndarray:
    """video (T, ...) of one view -> the planner's input at every step: itself for one frame, else (T, frames, ...)
    with each step's `frames - 1` predecessors before it (the first frame repeats before the start)."""
    if frames == 1:
        return video
    idx = np.clip(np.arange(len(video))[:, None] + np.arange(1 - frames, 1)[None], 0, None)
    return video[idx]


class PlannerDataset(Dataset):
    """Items: one view of one step.

    image (3, H, W) uint8; points (N, 2) query points in [0, 1]; tracks (H_f, N, 2) their next H_f positions;
    vis (H_f, N) bool; task_id () long; view_id () long (0 third, 1 wrist). Of several query-point sets per step
    (ViewData.point_sets) the planner reads the first. With `frames` > 1 (PlannerConfig.frames) the image is
    (frames, 3, H, W): steps t - frames + 1 .. t, the first frame repeated before the start. `start_steps` and
    `start_repeat`: the first `start_steps` steps of every episode are listed `start_repeat` times, so uniform
    sampling draws them that much more often.
    """

    def __init__(self, episodes: list[EpisodeData], views: Sequence[str] = VIEW_ORDER, frames: int = 1,
                 start_steps: int = 0, start_repeat: int = 1):
        self.episodes = episodes
        self.views = list(views)
        self.frames = frames
        self.index = [(e, t, v) for e, ep in enumerate(episodes) for v in range(len(self.views))
                      for t in range(ep.num_steps) for _ in range(start_repeat if t < start_steps else 1)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        e, t, v = self.index[i]
        ep = self.episodes[e]
        vd = ep.views[self.views[v]]
        c = vd.point_set(0)
        steps = np.clip(np.arange(t - self.frames + 1, t + 1), 0, None)
        image = np.moveaxis(vd.video[t] if self.frames == 1 else vd.video[steps], -1, -3)  # (..., 3, H, W)
        return {
            "image": torch.from_numpy(image.copy()),
            "points": torch.from_numpy(vd.tracks[t, 0, c].astype(np.float32)),
            "tracks": torch.from_numpy(vd.tracks[t, 1:, c].astype(np.float32)),
            "vis": torch.from_numpy(vd.vis[t, 1:, c].copy()),
            "task_id": torch.tensor(ep.task_id, dtype=torch.long),
            "view_id": torch.tensor(VIEW_ORDER.index(self.views[v]), dtype=torch.long),
        }


class PolicyDataset(Dataset):
    """Items: one step of an action-labelled episode.

    images (V, F, 3, H, W) uint8 for frames t-F+1..t (repeating frame 0 before the start);
    proprio (F, P); flows (V, L + 1, N, 2) in [0, 1]: the query points at t and their next L positions
    (L = flow_len, paper: 8 of the 16); flow_vis (V, L + 1, N); actions (K, A) for t..t+K-1 (K = chunk,
    paper: 5), padded past the end with the last action, which is where the robot stays; action_mask (K,).
    A view stored with several query-point sets per step (ViewData.point_sets) gives one item per step and set
    (N = the points of one set); every step has as many items as the most sets any episode has (set r of a view
    with fewer is r mod its count), so uniform sampling stays uniform over steps.
    """

    def __init__(self, episodes: list[EpisodeData], frame_stack: int = 2, flow_len: int = 8, chunk: int = 5,
                 views: Sequence[str] = VIEW_ORDER):
        for ep in episodes:
            if ep.actions is None:
                raise ValueError(f"episode of {ep.task} (seed {ep.seed}) has no actions: the policy needs demos")
            if flow_len > ep.flow_horizon:
                raise ValueError(f"flow_len {flow_len} exceeds the stored flow horizon {ep.flow_horizon}")
        self.episodes, self.frame_stack, self.flow_len, self.chunk = episodes, frame_stack, flow_len, chunk
        self.views = list(views)
        self.sets = max([ep.views[v].point_sets for ep in episodes for v in self.views], default=1)
        self.index = [(e, t) for e, ep in enumerate(episodes) for t in range(ep.num_steps)]  # item i: step i // sets

    def __len__(self) -> int:
        return len(self.index) * self.sets

    def __getitem__(self, i: int) -> dict:
        (e, t), r = self.index[i // self.sets], i % self.sets
        ep = self.episodes[e]
        T = ep.num_steps
        frames = np.clip(np.arange(t - self.frame_stack + 1, t + 1), 0, None)
        steps = np.arange(t, t + self.chunk)
        mask = steps < T
        steps = np.minimum(steps, T - 1)
        L = self.flow_len + 1
        vds = [ep.views[v] for v in self.views]
        cols = [vd.point_set(r % vd.point_sets) for vd in vds]
        return {
            **frame_inputs(ep, self.views, frames),
            "flows": torch.from_numpy(np.stack([vd.tracks[t, :L, c] for vd, c in zip(vds, cols)]).astype(np.float32)),
            "flow_vis": torch.from_numpy(np.stack([vd.vis[t, :L, c] for vd, c in zip(vds, cols)])),
            "actions": torch.from_numpy(ep.actions[steps].astype(np.float32)),
            "action_mask": torch.from_numpy(mask),
            "task_id": torch.tensor(ep.task_id, dtype=torch.long),
        }
