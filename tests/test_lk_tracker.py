import cv2
import numpy as np
import pytest

from hinflow.tracking import Clip, TrackerInputError
from hinflow.tracking.lk import LucasKanadeTracker


def texture(size: int = 192, seed: int = 0) -> np.ndarray:
    """Smooth random texture: blurred noise has gradients everywhere, which Lucas-Kanade needs."""
    noise = np.random.default_rng(seed).random((size, size)).astype(np.float32)
    img = cv2.GaussianBlur(noise, (0, 0), 2.0)
    img = (img - img.min()) / (img.max() - img.min()) * 255
    return np.repeat(img[..., None], 3, -1)


def translating_clip(shift: tuple[float, float], frames: int = 8, size: int = 128) -> Clip:
    """128x128 crops of a bigger texture moving by `shift` (dx, dy) pixels per frame (sub-pixel, bilinear)."""
    big = texture()
    out = []
    for t in range(frames):
        M = np.float32([[1, 0, shift[0] * t], [0, 1, shift[1] * t]])
        moved = cv2.warpAffine(big, M, big.shape[1::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        out.append(moved[32:32 + size, 32:32 + size])
    return Clip(rgb=np.clip(np.stack(out), 0, 255).round().astype(np.uint8))


def test_recovers_a_subpixel_translation_within_half_a_pixel():
    shift = (1.3, -0.7)
    clip = translating_clip(shift)
    rng = np.random.default_rng(1)
    queries = rng.uniform(40, 88, (3, 20, 2))
    t0 = np.array([0, 2, 4])
    tracks, vis = LucasKanadeTracker().track(clip, t0, queries, horizon=3)
    expected = queries[:, None] + np.arange(4)[None, :, None, None] * np.array(shift)
    assert vis.all()
    assert np.abs(tracks - expected).max() < 0.5


def test_points_that_leave_the_frame_are_flagged_and_held():
    shift = (6.0, 0.0)
    clip = translating_clip(shift, frames=6)
    queries = np.array([[[120.0, 64.0], [30.0, 64.0]]])  # the first leaves through the right edge after 2 frames
    tracks, vis = LucasKanadeTracker().track(clip, np.array([0]), queries, horizon=5)
    assert vis[0, :, 1].all()
    assert vis[0, 0, 0] and not vis[0, 2:, 0].any()
    assert (tracks[0, 2:, 0] == tracks[0, 2, 0]).all() and tracks[0, 2, 0, 0] < 128  # held inside the image
    _, vis = LucasKanadeTracker(keep_lost=False).track(clip, np.array([0]), queries, horizon=5)
    assert not vis[0, 2:, 0].any()


def test_forward_backward_check_flags_a_point_whose_content_vanishes():
    clip = translating_clip((0.0, 0.0), frames=3)
    rgb = clip.rgb.copy()
    rgb[1:, 50:78, 50:78] = 128  # the texture under the point is replaced by a flat patch
    tracks, vis = LucasKanadeTracker().track(Clip(rgb=rgb), np.array([0]), np.array([[[64.0, 64.0], [20.0, 20.0]]]), 2)
    assert vis[0, :, 1].all()
    assert not vis[0, 1:, 0].any()


def test_negative_offsets_track_back_in_time_and_clip_ends_hold():
    shift = (1.0, 0.5)
    clip = translating_clip(shift, frames=5)
    queries = np.array([[[60.0, 60.0]], [[70.0, 50.0]]])
    t0 = np.array([0, 4])
    tracks, vis = LucasKanadeTracker().track(clip, t0, queries, 1, offsets=np.array([-1, 0, 1]))
    assert vis[0].all() and vis[1].all()
    # query 0 is at the first frame (offset -1 holds), query 1 at the last (offset +1 holds)
    assert np.allclose(tracks[0, 0], queries[0]) and np.allclose(tracks[1, 2], queries[1])
    assert np.abs(tracks[0, 2] - (queries[0] + shift)).max() < 0.5
    assert np.abs(tracks[1, 0] - (queries[1] - np.array(shift))).max() < 0.5


def test_rejects_non_video_input():
    with pytest.raises(TrackerInputError, match="uint8"):
        LucasKanadeTracker().track(Clip(rgb=np.zeros((3, 8, 8), np.float32)), np.array([0]), np.zeros((1, 1, 2)), 1)
