"""Ground-truth tracking inside ManiSkill: points follow the bodies they were sampled on."""
import numpy as np
import pytest

from hinflow.tracking import Clip, GroundTruthTracker
from hinflow.tracking.geometry import backproject, pixel_index, project
from hinflow.tracking.label import default_samplers, label_episode

pytestmark = pytest.mark.sim


def _on_body_fraction(clip, flows, moving_only):
    """Fraction of visible later positions whose pixel shows the body the point was sampled on."""
    T = len(clip)
    H, W = clip.size
    r0, c0, _ = pixel_index(flows.points, H, W)
    body = clip.seg[np.arange(T)[:, None], r0, c0]
    frames = np.minimum(np.arange(T)[:, None] + np.arange(flows.tracks.shape[1])[None], T - 1)
    r, c, _ = pixel_index(flows.tracks, H, W)
    seg_at = clip.seg[frames[:, :, None], r, c]
    sel = flows.visible.copy()
    sel[:, 0] = False  # later frames only
    if moving_only:
        moved = np.linalg.norm(flows.tracks - flows.tracks[:, :1], axis=-1) > 1.0
        sel &= moved
    return (seg_at == body[:, None])[sel].mean(), sel.sum()


def assert_points_stay_on_their_bodies(env, ep):
    """Geometry alone (poses, projection, depth test) must keep points on their bodies: segmentation is not
    consulted here, so this checks the 3-D bookkeeping independently (shared with the LIBERO tests)."""
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    tracker = GroundTruthTracker(check_segmentation=False)
    flows = label_episode(ep.observations, samplers, tracker, np.random.default_rng(0))
    for view in ("third", "wrist"):
        clip = Clip.from_observations(ep.observations, view)
        frac, n = _on_body_fraction(clip, flows[view], moving_only=True)
        assert n > 500, f"{view}: too few moving visible points to judge ({n})"
        assert frac >= 0.95, f"{view}: only {frac:.3f} of visible moving points stay on their body"


def test_points_stay_on_their_bodies(place_sphere_env, expert_episode):
    assert expert_episode.succeeded, "the scripted episode should succeed, or the bodies never move together"
    assert_points_stay_on_their_bodies(place_sphere_env, expert_episode)


def _landed_elsewhere(clip, flows):
    T = len(clip)
    r0, c0, _ = pixel_index(flows.points, 128, 128)
    body = clip.seg[np.arange(T)[:, None], r0, c0]
    frames = np.minimum(np.arange(T)[:, None] + np.arange(flows.tracks.shape[1])[None], T - 1)
    r, c, inside = pixel_index(flows.tracks, 128, 128)
    return (clip.seg[frames[:, :, None], r, c] != body[:, None]) & inside


def test_points_covered_by_other_bodies_are_flagged_occluded(place_sphere_env, expert_episode):
    """When a tracked point's pixel later shows another body (fingers closed over the sphere, the arm passing in
    front of the bin), the point is hidden. Depth alone misses occluders in contact; the default tracker must not."""
    env, ep = place_sphere_env, expert_episode
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    clip = Clip.from_observations(ep.observations, "third")
    depth_only = label_episode(ep.observations, samplers, GroundTruthTracker(check_segmentation=False),
                               np.random.default_rng(1))["third"]
    flows = label_episode(ep.observations, samplers, GroundTruthTracker(), np.random.default_rng(1))["third"]
    elsewhere = _landed_elsewhere(clip, flows)
    assert elsewhere.sum() > 100, "the episode should contain occlusions"
    assert depth_only.visible[_landed_elsewhere(clip, depth_only)].any(), "contact occlusions exist in this episode"
    assert not flows.visible[elsewhere].any()
    assert flows.visible.mean() > 0.5  # most points are still seen most of the time


def test_reprojection_round_trip_in_sim(expert_episode):
    for view in ("third", "wrist"):
        clip = Clip.from_observations(expert_episode.observations, view)
        rng = np.random.default_rng(2)
        for t in (0, len(clip) // 2, len(clip) - 1):
            uv = (rng.integers(0, 128, (1, 64, 2)) + 0.5).astype(np.float64)
            r, c, _ = pixel_index(uv, 128, 128)
            z = clip.depth[t][r, c].astype(np.float64)
            keep = z > 0
            world = backproject(uv, z, clip.K[t][None], clip.E[t][None])
            uv2, z2 = project(world, clip.K[t][None], clip.E[t][None])
            assert np.abs(uv2 - uv)[keep].max() < 0.5


def test_relabel_from_recording_needs_no_simulator(expert_episode):
    """Tracking reads only the recorded arrays: the same clip gives the same tracks twice."""
    clip = Clip.from_observations(expert_episode.observations, "third")
    q = np.tile(np.array([[64.5, 64.5], [30.5, 90.5]]), (len(clip), 1, 1))
    a = GroundTruthTracker().track(clip, np.arange(len(clip)), q, 16)
    b = GroundTruthTracker().track(clip, np.arange(len(clip)), q, 16)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_several_point_sets_are_independent_draws_tracked_like_one(place_sphere_env, expert_episode):
    """label_episode(sets=3): set 0 is what one set draws, every set is tracked exactly as it would be alone."""
    env, ep = place_sphere_env, expert_episode
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    one = label_episode(ep.observations, samplers, GroundTruthTracker(), np.random.default_rng(5))["third"]
    three = label_episode(ep.observations, samplers, GroundTruthTracker(), np.random.default_rng(5), sets=3)["third"]
    n = samplers["third"].num_points
    T = len(one.points)  # every observation, the last one included
    assert three.sets == 3 and three.points.shape == (T, 3 * n, 2)
    np.testing.assert_array_equal(three.points[:, :n], one.points)
    np.testing.assert_allclose(three.tracks[:, :, :n], one.tracks, atol=1e-4)
    clip = Clip.from_observations(ep.observations, "third")
    for r in (1, 2):
        cols = slice(r * n, (r + 1) * n)
        alone, vis = GroundTruthTracker().track(clip, np.arange(T), three.points[:, cols], 16)
        np.testing.assert_allclose(three.tracks[:, :, cols], alone, atol=1e-4)
        np.testing.assert_array_equal(three.visible[:, :, cols], vis)
        assert np.abs(three.points[:, cols] - one.points).mean() > 1.0  # pixels: really another draw
