import numpy as np

from hinflow.tasks import get_task
from hinflow.tracking.samplers import GridSampler, PointGroup, TaskCentricSampler, sample_frames


def _sampler():
    return TaskCentricSampler([PointGroup("a", np.array([1, 2]), 5), PointGroup("b", np.array([3]), 3)])


def test_counts_constant_when_bodies_disappear():
    s = _sampler()
    rng = np.random.default_rng(0)
    seg = np.zeros((4, 32, 32), np.int32)
    seg[0, :4, :4] = 1
    seg[0, 10:12, 10:12] = 3
    seg[1, :4, :4] = 2  # b gone
    # frame 2: nothing visible; frame 3: only b
    seg[3, 20:22, 20:22] = 3
    pts = sample_frames(s, seg, 4, rng)
    assert pts.shape == (4, 8, 2)
    # b in frame 1 and 2 falls back to its last visible points (frame 0)
    np.testing.assert_array_equal(pts[1, 5:], pts[0, 5:])
    np.testing.assert_array_equal(pts[2, 5:], pts[0, 5:])
    # every point lies on its group's mask when the group is visible
    for t, grp, ids in [(0, slice(0, 5), [1, 2]), (0, slice(5, 8), [3]), (1, slice(0, 5), [1, 2]), (3, slice(5, 8), [3])]:
        c, r = np.floor(pts[t, grp]).astype(int).T
        assert np.isin(seg[t, r, c], ids).all()


def test_never_seen_group_borrows_visible_pixels_then_whole_image():
    s = _sampler()
    rng = np.random.default_rng(1)
    seg = np.zeros((2, 16, 16), np.int32)
    seg[0, 5:7, 5:7] = 1
    pts = sample_frames(s, seg, 2, rng)
    c, r = np.floor(pts[0, 5:]).astype(int).T
    assert (seg[0, r, c] == 1).all()  # b never seen: drawn from a's mask
    blank = sample_frames(_sampler(), np.zeros((1, 16, 16), np.int32), 1, rng)
    assert blank.shape == (1, 8, 2) and np.isfinite(blank).all()


def test_points_are_pixel_centres_and_seeded():
    seg = np.zeros((1, 64, 64), np.int32)
    seg[0, 10:30, 10:30] = 1
    seg[0, 40:50, 40:50] = 3
    a = sample_frames(_sampler(), seg, 1, np.random.default_rng(5))
    b = sample_frames(_sampler(), seg, 1, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a % 1, 0.5)


def test_grid_sampler_32_fixed_points_inside_image():
    g = GridSampler(128)
    p = g.sample(None, None)
    assert p.shape == (32, 2) and len(np.unique(p, axis=0)) == 32
    assert (p > 0).all() and (p < 128).all()
    np.testing.assert_array_equal(p, g.sample(None, None))


def test_from_task_resolves_registry_names():
    names = ["background", "panda_hand", "panda_leftfinger", "panda_rightfinger", "sphere", "bin"]
    s = TaskCentricSampler.from_task(get_task("maniskill/place-sphere"), names)
    assert [g.count for g in s.groups] == [16, 10, 6]
    assert list(s.groups[0].ids) == [1, 2, 3] and list(s.groups[1].ids) == [4]
