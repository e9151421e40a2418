"""What can be tested of the CoTracker adapter without Meta's package and weights: its errors, and that it
hands the model every query with its own frame and reads the answer back at t0 + offsets."""
import sys

import numpy as np
import pytest
import torch

from hinflow.tracking import Clip, TrackerInputError, make_tracker
from hinflow.tracking.cotracker import CoTrackerTracker, cotracker_queries


def moving_model(video, queries, backward_tracking):
    """Stand-in for CoTrackerPredictor: every point moves +1 px in x per frame, visible from its query frame on."""
    assert backward_tracking and video.shape[:3] == (1, 6, 3)
    T = video.shape[1]
    t, xy = queries[0, :, 0], queries[0, :, 1:]
    frames = torch.arange(T, dtype=torch.float32)[:, None]
    tracks = xy[None].repeat(T, 1, 1)
    tracks[..., 0] += frames - t[None]
    return tracks[None], (frames >= t[None])[None]


def test_queries_carry_their_own_frame():
    q = cotracker_queries(np.array([0, 3]), np.arange(8, dtype=float).reshape(2, 2, 2))
    assert q.shape == (1, 4, 3)
    assert q[0, :, 0].tolist() == [0, 0, 3, 3]
    assert q[0, 3, 1:].tolist() == [6, 7]


def test_reads_positions_and_visibility_at_t0_plus_offsets():
    clip = Clip(rgb=np.zeros((6, 16, 16, 3), np.uint8))
    queries = np.array([[[2.5, 3.5]], [[5.5, 5.5]]])
    tracks, vis = CoTrackerTracker(model=moving_model).track(clip, np.array([1, 4]), queries, 2, offsets=np.array([-1, 0, 2]))
    assert tracks.shape == (2, 3, 1, 2)
    assert tracks[0, :, 0, 0].tolist() == [1.5, 2.5, 4.5]  # frames 0, 1, 3
    assert tracks[1, :, 0, 0].tolist() == [4.5, 5.5, 6.5]  # frames 3, 4, 5 (6 is past the end: held)
    assert vis[0].tolist() == [[False], [True], [True]]


def test_missing_checkpoint_names_the_file(tmp_path):
    with pytest.raises(TrackerInputError, match="nope.pth does not exist"):
        make_tracker("cotracker", tmp_path / "nope.pth")
    with pytest.raises(TrackerInputError, match="--tracker-checkpoint"):
        make_tracker("cotracker", None)


def test_without_the_package_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "cotracker", None)  # as if not installed, even where it is
    monkeypatch.setitem(sys.modules, "cotracker.predictor", None)
    ck = tmp_path / "scaled_offline.pth"
    ck.write_bytes(b"weights")
    with pytest.raises(TrackerInputError, match="pip install git\\+https://github.com/facebookresearch/co-tracker"):
        make_tracker("cotracker", ck)


def test_unknown_tracker_lists_the_choices():
    with pytest.raises(TrackerInputError, match="gt, lk, cotracker"):
        make_tracker("raft")
