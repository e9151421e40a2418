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
