import numpy as np
import pytest

from hinflow.data.datasets import PlannerDataset, PolicyDataset, load_episodes
from test_data_format import _episode


def test_planner_items():
    eps = load_episodes([_episode(T=6, N=5, H=32)], image_size=16)
    ds = PlannerDataset(eps)
    assert len(ds) == 2 * 6
    it = ds[7]
    assert it["image"].shape == (3, 16, 16) and it["points"].shape == (5, 2)
    assert it["tracks"].shape == (16, 5, 2) and it["vis"].shape == (16, 5)
    np.testing.assert_array_equal(it["points"].numpy(), eps[0].views["wrist"].tracks[1, 0])
    assert int(it["view_id"]) == 1


def test_planner_items_of_the_first_steps_can_be_listed_more_often():
    eps = load_episodes([_episode(T=6, N=5, H=32)], image_size=16)
    ds = PlannerDataset(eps, start_steps=2, start_repeat=3)
    assert len(ds) == 2 * (6 + 2 * 2)  # per view: steps 0 and 1 three times, the other four once
    steps = [ds.index[i][1] for i in range(len(ds)) if ds.index[i][2] == 1]
    assert sorted(steps) == [0, 0, 0, 1, 1, 1, 2, 3, 4, 5]
    first = [i for i in range(len(ds)) if ds.index[i][1:] == (0, 1)]
    assert all(np.array_equal(ds[i]["tracks"].numpy(), ds[first[0]]["tracks"].numpy()) for i in first)


def test_policy_items_stack_flows_and_chunk_padding():
    ep = _episode(T=6, N=5, H=32)
    ds = PolicyDataset(load_episodes([ep]), frame_stack=2, flow_len=8, chunk=5)
    first = ds[0]
    assert first["images"].shape == (2, 2, 3, 32, 32)
    # before the start, frame 0 repeats
    np.testing.assert_array_equal(first["images"][0, 0].numpy(), first["images"][0, 1].numpy())
    assert first["flows"].shape == (2, 9, 5, 2) and first["proprio"].shape == (2, 8)
    last = ds[5]
    np.testing.assert_array_equal(last["actions"].numpy(), np.repeat(ep.actions[5:6], 5, 0))
    assert last["action_mask"].tolist() == [True, False, False, False, False]
    mid = ds[2]
    np.testing.assert_array_equal(mid["actions"].numpy(), np.concatenate([ep.actions[2:6], ep.actions[5:6]]))
    np.testing.assert_array_equal(mid["images"][1, 0].numpy(), ep.views["wrist"].video[1].transpose(2, 0, 1))


def test_policy_refuses_action_free_videos():
    with pytest.raises(ValueError, match="no actions"):
        PolicyDataset([_episode(kind="videos")])


def _with_point_sets(ep, view, sets):
    """The episode with `view` holding `sets` query-point sets side by side (set r = the original + r)."""
    vd = ep.views[view]
    vd.points = np.concatenate([vd.points + r for r in range(sets)], 1)
    vd.tracks = np.concatenate([vd.tracks + r for r in range(sets)], 2)
    vd.vis = np.concatenate([vd.vis] * sets, 2)
    vd.past, vd.past_vis = np.concatenate([vd.past] * sets, 1), np.concatenate([vd.past_vis] * sets, 1)
    vd.point_sets = sets
    return ep


def test_policy_items_cover_every_point_set_and_keep_steps_uniform():
    from hinflow.train.pretrain import fit_to_data
    from hinflow.policy.configuration import PolicyConfig

    plain = _episode(T=6, N=5, H=32, seed=1)
    multi = _with_point_sets(_episode(T=6, N=5, H=32, seed=1), "third", 3)
    ds = PolicyDataset(load_episodes([multi, _episode(T=4, N=5, H=32, seed=2)]), frame_stack=2, flow_len=8, chunk=5)
    assert len(ds) == (6 + 4) * 3  # every step of either episode has 3 items: sampling stays uniform over steps
    for r in range(3):
        it = ds[2 * 3 + r]  # step 2, set r
        assert it["flows"].shape == (2, 9, 5, 2)
        np.testing.assert_allclose(it["flows"][0].numpy(), plain.views["third"].tracks[2, :9] + r)
        np.testing.assert_array_equal(it["flows"][1].numpy(), plain.views["wrist"].tracks[2, :9])  # wrist: one set
    assert fit_to_data(PolicyConfig(), [multi]).points_per_view == 5
    planner_item = PlannerDataset([multi])[2]  # the planner reads set 0
    np.testing.assert_array_equal(planner_item["points"].numpy(), plain.views["third"].tracks[2, 0])
