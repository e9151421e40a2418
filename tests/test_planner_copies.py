"""Demos given twice, with their exact flows and with the planner's (PretrainConfig.demo_flows = exact+planner)."""
import numpy as np
import pytest
import torch

from hinflow.data.datasets import VIEW_ORDER, load_episodes, resize
from hinflow.errors import HinflowError
from hinflow.planner.checkpoint import load_planner
from hinflow.policy.checkpoint import load_policy
from hinflow.train.planner_flows import with_planner_copies
from hinflow.train.pretrain import PretrainConfig, pretrain


def test_copies_carry_the_planners_flows_from_the_demos_own_points(tiny_pipeline):
    demos = load_episodes(tiny_pipeline["demos"])
    planner = load_planner(tiny_pipeline["planner"])
    before = {v: demos[0].views[v].tracks.copy() for v in VIEW_ORDER}
    copies = with_planner_copies(demos, planner)
    assert len(copies) == len(demos)
    for v in VIEW_ORDER:
        np.testing.assert_array_equal(demos[0].views[v].tracks, before[v])  # the demos themselves are untouched
        vd, cd = demos[0].views[v], copies[0].views[v]
        np.testing.assert_array_equal(cd.tracks[:, 0], vd.tracks[:, 0])  # same query points, same frames
        assert cd.video is vd.video and cd.vis.all()
        assert not np.allclose(cd.tracks[:, 1:], vd.tracks[:, 1:], atol=1e-3)  # a 5-update planner is not exact
        for t in (0, len(vd.video) // 2, len(vd.video) - 1):  # each step as the agent plans it, alone
            img = torch.from_numpy(resize(vd.video[t], planner.cfg.image_size).transpose(2, 0, 1))[None]
            for r in range(vd.point_sets):
                c = vd.point_set(r)
                want = planner.predict(img, torch.from_numpy(vd.tracks[t, 0, c])[None].float(),
                                       torch.tensor([demos[0].task_id]), torch.tensor([VIEW_ORDER.index(v)]))[0]
                np.testing.assert_allclose(cd.tracks[t, 1:, c], want.numpy(), atol=1e-5)
    np.testing.assert_array_equal(copies[0].actions, demos[0].actions)


def test_pretraining_on_both_records_it(tiny_pipeline, tmp_path):
    cfg = PretrainConfig(demos=tiny_pipeline["demos"], out=tmp_path / "p", steps=2, batch_size=4,
                         policy=load_policy(tiny_pipeline["policy"])[0].cfg, planner=tiny_pipeline["planner"],
                         demo_flows="exact+planner", progress=False, threads=1)
    pretrain(cfg)
    _, ck = load_policy(tmp_path / "p" / "policy.pt")
    assert ck["demo_flows"] == "exact+planner" and ck["demos"] == 2


@pytest.mark.parametrize("kw, match", [(dict(method="bc"), "methods trained on tracked flows"),
                                       (dict(method="atm-grid"), "methods trained on tracked flows"),
                                       (dict(planner=None), "pass --planner")])
def test_demo_flows_refused_where_it_means_nothing(tmp_path, kw, match):
    with pytest.raises(HinflowError, match=match):
        PretrainConfig(demos=tmp_path, out=tmp_path / "p", demo_flows="exact+planner",
                       **{"planner": tmp_path / "planner.pt", **kw})


def test_atm_grid_learns_from_the_planners_grid_flows_on_the_recorded_frames(tiny_pipeline):
    from hinflow.train.pretrain import load_policy_demos
    from hinflow.tracking.samplers import GridSampler

    raw = load_episodes(tiny_pipeline["demos"])
    planner = load_planner(tiny_pipeline["planner"])
    demos, n = load_policy_demos(tiny_pipeline["demos"], "atm-grid", planner=tiny_pipeline["planner"], image_size=16)
    assert n == len(raw) == len(demos)
    for v in VIEW_ORDER:
        vd, rv = demos[0].views[v], raw[0].views[v]
        assert vd.video.shape[1] == 16  # the policy's resolution, once the planner has planned
        grid = GridSampler(rv.video.shape[1]).sample() / rv.video.shape[1]
        t = len(rv.video) // 2
        np.testing.assert_allclose(vd.tracks[t, 0], grid, atol=1e-6)
        img = torch.from_numpy(resize(rv.video[t], planner.cfg.image_size).transpose(2, 0, 1))[None]
        want = planner.predict(img, torch.from_numpy(grid)[None].float(), torch.tensor([raw[0].task_id]),
                               torch.tensor([VIEW_ORDER.index(v)]))[0]
        np.testing.assert_allclose(vd.tracks[t, 1:], want.numpy(), atol=1e-5)  # planned on the recorded frame
