"""Ground-truth tracker on hand-made scenes where the right answer is known exactly."""
import numpy as np
import pytest

from hinflow.tracking import Clip, GroundTruthTracker, TrackerInputError

K = np.array([[64.0, 0, 64], [0, 64, 64], [0, 0, 1]])
E = np.concatenate([np.eye(3), np.zeros((3, 1))], 1)  # camera at the world origin looking down +z


def _scene(T=5, occluder_at=None):
    """A plane of body 1 at z = 1 m moving +x by 1 cm per frame; optionally body 2 covers the left half at 0.5 m."""
    H = W = 128
    depth = np.ones((T, H, W), np.float32)
    seg = np.ones((T, H, W), np.int32)
    poses = np.repeat(np.eye(4)[None, None], T, 0).repeat(3, 1)
    for t in range(T):
        poses[t, 1, 0, 3] = 0.01 * t
    if occluder_at is not None:
        depth[occluder_at:, :, :64] = 0.5
        seg[occluder_at:, :, :64] = 2
    return Clip(rgb=np.zeros((T, H, W, 3), np.uint8), depth=depth, seg=seg,
                K=np.repeat(K[None], T, 0), E=np.repeat(E[None], T, 0), body_poses=poses.astype(np.float32))


def test_moving_body_projection_exact():
    clip = _scene()
    q = np.array([[[70.5, 40.5], [100.5, 90.5]]])
    tracks, vis = GroundTruthTracker().track(clip, np.array([0]), q, horizon=4)
    # 1 cm at 1 m depth with fx = 64 is 0.64 px per frame, along +u.
    expect_u = q[0, :, 0][None] + 0.64 * np.arange(5)[:, None]
    np.testing.assert_allclose(tracks[0, :, :, 0], expect_u, atol=1e-3)
    np.testing.assert_allclose(tracks[0, :, :, 1], np.repeat(q[0, :, 1][None], 5, 0), atol=1e-3)
    assert vis.all()


def test_occluded_point_flagged_invisible():
    clip = _scene(occluder_at=2)
    q = np.array([[[20.5, 64.5], [100.5, 64.5]]])  # left point gets covered from frame 2; right one never
    _, vis = GroundTruthTracker().track(clip, np.array([0]), q, horizon=4)
    assert vis[0, :2, 0].all() and not vis[0, 2:, 0].any()
    assert vis[0, :, 1].all()


def test_point_leaving_image_invisible_and_horizon_clamped():
    clip = _scene(T=3)
    q = np.array([[[127.5, 10.5]]])
    tracks, vis = GroundTruthTracker().track(clip, np.array([1]), q, horizon=6)
    assert vis[0, 0, 0] and not vis[0, 1:, 0].any()  # moved past the right edge
    # Past the end of the clip the last frame repeats, so the position stops changing.
    np.testing.assert_allclose(tracks[0, 1:], np.repeat(tracks[0, 1:2], 6, 0))


def test_video_only_clip_is_refused_with_reason():
    clip = Clip(rgb=np.zeros((3, 128, 128, 3), np.uint8))
    with pytest.raises(TrackerInputError, match="lk or cotracker"):
        GroundTruthTracker().track(clip, np.array([0]), np.zeros((1, 4, 2)), 2)
