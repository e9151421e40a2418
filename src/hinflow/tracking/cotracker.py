"""CoTracker3 (offline model) as a tracker, from a checkpoint file the user supplies.

Nothing is downloaded: the model code comes from the `cotracker` package (Meta's co-tracker repository, which is
not on PyPI: `pip install git+https://github.com/facebookresearch/co-tracker`) and the weights from
`checkpoint` (e.g. scaled_offline.pth from the CoTracker3 release). On CPU it costs seconds per frame, so it is
meant for real videos, not for the online loop in simulation.

All query sets of a clip go to the model in one call, each point with its own query frame; CoTracker tracks
forwards and backwards from there, and the positions at t0 + offsets are read off its output.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch

from hinflow.tracking.base import Clip, TrackerInputError, frames_at

INSTALL_HINT = ("CoTracker needs Meta's `cotracker` package, which is not on PyPI: "
                "pip install git+https://github.com/facebookresearch/co-tracker (no other download is made)")


def load_cotracker(checkpoint: Path) -> Callable:
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise TrackerInputError(f"CoTracker checkpoint {checkpoint} does not exist; pass the path of a local "
                                "CoTracker3 offline checkpoint (e.g. scaled_offline.pth) with --tracker-checkpoint")
    try:
        from cotracker.predictor import CoTrackerPredictor
    except ImportError as e:
        raise TrackerInputError(f"{INSTALL_HINT} ({e})") from None
    try:
        return CoTrackerPredictor(checkpoint=str(checkpoint), offline=True, v2=False, window_len=60).eval()
    except Exception as e:  # a foreign or truncated file surfaces here, deep inside torch.load
        raise TrackerInputError(f"could not load CoTracker checkpoint {checkpoint}: {e}") from None


def cotracker_queries(t0: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """(Q,) frames + (Q, N, 2) pixels -> CoTracker's (1, Q*N, 3) rows of (frame, x, y)."""
    Q, N, _ = queries.shape
    t = np.repeat(np.asarray(t0, np.float32), N)
    return np.concatenate([t[:, None], queries.reshape(-1, 2).astype(np.float32)], 1)[None]


class CoTrackerTracker:
    name = "cotracker"

    def __init__(self, checkpoint: Path | None = None, model: Callable | None = None):
        """`model(video (1, T, 3, H, W) float 0..255, queries=(1, M, 3), backward_tracking=True)` ->
        (tracks (1, T, M, 2), visibility (1, T, M)), pixels with integer centres; loaded from `checkpoint`
        unless given (tests pass a stand-in)."""
        if model is None:
            if checkpoint is None:
                raise TrackerInputError("the CoTracker tracker needs --tracker-checkpoint PATH (a local CoTracker3 checkpoint)")
            model = load_cotracker(checkpoint)
        self.model = model

    def track(self, clip: Clip, t0: np.ndarray, queries: np.ndarray, horizon: int,
              offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        t0 = np.asarray(t0, np.int64)
        queries = np.asarray(queries, np.float64)
        Q, N, _ = queries.shape
        T = len(clip)
        offsets = np.arange(horizon + 1) if offsets is None else np.asarray(offsets)
        video = torch.from_numpy(np.ascontiguousarray(clip.rgb)).permute(0, 3, 1, 2)[None].float()
        q = torch.from_numpy(cotracker_queries(t0, queries - 0.5))  # CoTracker's pixel centres are integers
        with torch.no_grad():
            tracks, vis = self.model(video, queries=q, backward_tracking=True)
        tracks = tracks[0].numpy().reshape(T, Q, N, 2) + 0.5
        vis = vis[0].numpy().reshape(T, Q, N) > 0.5 if vis.dtype != torch.bool else vis[0].numpy().reshape(T, Q, N)
        frames = frames_at(t0, offsets, T)  # (Q, K)
        qi = np.arange(Q)[:, None]
        return tracks[frames, qi], vis[frames, qi]
