import numpy as np
import pytest
import torch

from hinflow.data.datasets import PlannerDataset
from hinflow.data.hdf5 import EpisodeData, ViewData
from hinflow.planner.evaluate import evaluate_planner
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer


def _tiny(**kw):
    return PlannerConfig(image_size=32, patch_size=8, dim=64, depth=2, heads=4, num_points=6, num_tasks=3, **kw)


def _moving_square_episode(T=8, N=6, S=32, seed=0):
    """A white square moving at constant velocity; query points on it; tracks follow it exactly."""
    rng = np.random.default_rng(seed)
    v = np.array([1.0, 0.5]) / S  # per frame, in [0, 1] units
    video = np.zeros((T, S, S, 3), np.uint8)
    pts = np.zeros((T, N, 2), np.float32)
    for t in range(T):
        x0, y0 = 4 + t * 1.0, 6 + t * 0.5
        video[t, int(y0) : int(y0) + 6, int(x0) : int(x0) + 6] = 255
        pts[t] = (np.array([x0, y0]) + rng.uniform(0, 6, (N, 2))) / S
    tracks = pts[:, None] + np.arange(17)[None, :, None, None] * v
    vis = np.ones((T, 17, N), bool)
    vd = ViewData(video, pts, tracks.astype(np.float32), vis, past=pts - v, past_vis=np.ones((T, N), bool))
    return EpisodeData("maniskill/place-sphere", "videos", 0, np.zeros((T, 8), np.float32), np.zeros(T, bool),
                       {"third": vd}, task_id=1)


def _whole_batch(ds) -> dict:
    return {k: torch.stack([ds[i][k] for i in range(len(ds))]) for k in ds[0]}


def _fit(model, batch: dict, steps: int) -> None:
    """Full-batch Adam steps on the planner's loss."""
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    for _ in range(steps):
        loss, _ = model.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()


def test_shapes_and_masking():
    m = TrackTransformer(_tiny())
    B = 3
    img = torch.randint(0, 255, (B, 3, 32, 32), dtype=torch.uint8)
    pts = torch.rand(B, 6, 2)
    tracks, rec, mask = m(img, pts, torch.zeros(B, dtype=torch.long), torch.ones(B, dtype=torch.long), mask_ratio=0.5)
    assert tracks.shape == (B, 16, 6, 2) and rec.shape == (B, 16, 3 * 64) and mask.shape == (B, 16)
    assert 0 < mask.float().mean() < 1
    # untrained: predicts no motion exactly (zero-initialised head)
    torch.testing.assert_close(tracks, pts[:, None].expand(-1, 16, -1, -1))
    # masking changes the input: with everything masked the image cannot matter
    _, _, full = m(img, pts, torch.zeros(B, dtype=torch.long), torch.zeros(B, dtype=torch.long), mask_ratio=1.0)
    assert full.all()


def test_paper_config_is_the_papers():
    c = PlannerConfig.paper()
    assert (c.image_size, c.patch_size, c.track_patch, c.dim, c.depth, c.heads) == (128, 16, 4, 384, 8, 8)


def test_tiny_planner_overfits_one_episode_below_1px():
    torch.manual_seed(0)
    ds = PlannerDataset([_moving_square_episode()], views=["third"])
    m = TrackTransformer(_tiny(mask_ratio=0.0, lambda_image=0.0))
    _fit(m, _whole_batch(ds), 400)
    res = evaluate_planner(m, ds)
    assert res["planner"]["px_err_at_16"] < 1.0, res
    # the references are evaluated on the same data: constant velocity is exact here, zero motion is not
    assert res["constant_velocity"]["px_err_at_16"] < 1e-3
    assert res["zero_motion"]["px_err_at_16"] > 10


def test_a_128px_planner_with_64_image_tokens_trains_and_predicts():
    """The CPU planner's input size: 128 px in 16 px patches (64 image tokens), 4-step track tokens."""
    torch.manual_seed(0)
    cfg = PlannerConfig(image_size=128, patch_size=16, track_patch=4, dim=32, depth=1, heads=2, num_points=6,
                        num_tasks=3, mask_ratio=0.0, lambda_image=0.0)
    m = TrackTransformer(cfg)
    assert m.num_img == 64 and m.num_tp == 4
    ds = PlannerDataset([_moving_square_episode(S=128)], views=["third"])
    batch = _whole_batch(ds)
    assert batch["image"].shape[-2:] == (128, 128)
    before = evaluate_planner(m, ds)["planner"]["px_err_at_16"]
    _fit(m, batch, 150)
    res = evaluate_planner(m, ds)
    pred = m.predict(batch["image"][:2], batch["points"][:2], batch["task_id"][:2], batch["view_id"][:2])
    assert pred.shape == (2, 16, 6, 2)
    assert res["planner"]["px_err_at_16"] < 0.25 * before, (before, res)


def _back_and_forth_episodes(T=12, N=6, S=32):
    """Two squares over the same positions, one moving right and one moving left at 1 px a frame, with the same
    query points at the same position: a frame alone cannot say which way the square goes, the frame before it can."""
    eps = []
    for e, direction in enumerate((1.0, -1.0)):
        v = np.array([direction, 0.0]) / S
        video = np.zeros((T, S, S, 3), np.uint8)
        pts = np.zeros((T, N, 2), np.float32)
        for t in range(T):
            x0 = 4 + (t if direction > 0 else T - 1 - t)
            video[t, 10:16, x0 : x0 + 6] = 255
            pts[t] = (np.array([x0, 10]) + np.random.default_rng(x0).uniform(0, 6, (N, 2))) / S
        tracks = pts[:, None] + np.arange(17)[None, :, None, None] * v
        vd = ViewData(video, pts, tracks.astype(np.float32), np.ones((T, 17, N), bool), past=pts - v,
                      past_vis=np.ones((T, N), bool))
        eps.append(EpisodeData("maniskill/place-sphere", "videos", e, np.zeros((T, 8), np.float32), np.zeros(T, bool),
                               {"third": vd}, task_id=1))
    return eps


def test_the_planner_dataset_stacks_each_step_after_the_frames_before_it():
    ep = _moving_square_episode(T=5)
    video = ep.views["third"].video
    one, two = PlannerDataset([ep], views=["third"]), PlannerDataset([ep], views=["third"], frames=2)
    assert one[3]["image"].shape == (3, 32, 32) and two[3]["image"].shape == (2, 3, 32, 32)
    np.testing.assert_array_equal(two[3]["image"].numpy(), video[[2, 3]].transpose(0, 3, 1, 2))
    np.testing.assert_array_equal(two[0]["image"].numpy(), video[[0, 0]].transpose(0, 3, 1, 2))  # repeats at the start
    np.testing.assert_array_equal(two[3]["image"][-1].numpy(), one[3]["image"].numpy())


def test_a_two_frame_planner_predicts_the_motion_a_single_frame_cannot_show():
    eps = _back_and_forth_episodes()
    errors = {}
    for frames in (1, 2):
        torch.manual_seed(0)
        ds = PlannerDataset(eps, views=["third"], frames=frames)
        m = TrackTransformer(PlannerConfig(image_size=32, patch_size=8, dim=32, depth=1, heads=2, num_points=6,
                                           num_tasks=3, mask_ratio=0.0, lambda_image=0.0, frames=frames))
        _fit(m, _whole_batch(ds), 200)
        errors[frames] = evaluate_planner(m, ds)["planner"]["px_err_at_4"]
    # one frame: each input is seen going both ways (but at the first step), so at best it stands still: 4 px off
    assert errors[1] > 3.0, errors
    assert errors[2] < 1.0, errors


def test_a_planner_refuses_images_with_the_wrong_number_of_frames():
    m = TrackTransformer(_tiny(frames=2))
    pts, ids = torch.rand(2, 6, 2), torch.zeros(2, dtype=torch.long)
    with pytest.raises(ValueError, match="takes 2 frame"):
        m.predict(torch.zeros(2, 3, 32, 32, dtype=torch.uint8), pts, ids, ids)
    assert m.predict(torch.zeros(2, 2, 3, 32, 32, dtype=torch.uint8), pts, ids, ids).shape == (2, 16, 6, 2)


def test_the_first_steps_errors_are_over_plans_from_each_video_s_first_frames_only():
    """A square that moves over a video's first frames and stands still after: leaving the points where they are
    is off by the square's motion on those plans and exact on the others."""
    from hinflow.planner.evaluate import FIRST_STEPS

    ep = _moving_square_episode(T=FIRST_STEPS + 4)
    vd = ep.views["third"]
    vd.tracks[FIRST_STEPS:] = vd.points[FIRST_STEPS:, None]  # still from frame FIRST_STEPS on

    class StandStill:  # a planner that predicts no motion
        def eval(self):
            return self

        def predict(self, image, points, task_id, view_id):
            return points[:, None].expand(-1, 16, -1, -1)

    res = evaluate_planner(StandStill(), PlannerDataset([ep], views=["third"]))
    moved = 8 * np.hypot(1.0, 0.5) / 32 * 128  # px at 128 px after 8 steps
    first = res["first_steps"]["third"]["planner"]["px_err_at_8"]
    assert res["first_steps"]["frames"] == FIRST_STEPS and "wrist" not in res["first_steps"]
    assert abs(first - moved) < 1e-3 and first == res["first_steps"]["third"]["zero_motion"]["px_err_at_8"]
    assert abs(res["planner"]["px_err_at_8"] - moved * FIRST_STEPS / (FIRST_STEPS + 4)) < 1e-3
