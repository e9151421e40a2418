import h5py
import numpy as np
import pytest

from hinflow.data.hdf5 import DatasetError, EpisodeData, ViewData, episode_files, open_episode, read_episode, write_episode


def _episode(kind="demos", T=7, N=5, H=32, seed=3):
    rng = np.random.default_rng(seed)
    views = {v: ViewData(video=rng.integers(0, 256, (T, H, H, 3), dtype=np.uint8),
                         points=rng.random((T, N, 2), dtype=np.float32),
                         tracks=rng.random((T, 17, N, 2), dtype=np.float32),
                         vis=rng.random((T, 17, N)) > 0.3,
                         seg=rng.integers(0, 20, (T, H, H), dtype=np.uint8) if v == "third" else None,
                         past=rng.random((T, N, 2), dtype=np.float32), past_vis=rng.random((T, N)) > 0.5)
             for v in ("third", "wrist")}
    return EpisodeData(task="maniskill/place-sphere", kind=kind, seed=seed, proprio=rng.random((T, 8), dtype=np.float32),
                       success=rng.random(T) > 0.5, views=views,
                       actions=rng.random((T, 4), dtype=np.float32) if kind == "demos" else None,
                       task_id=1, task_emb=np.eye(3, dtype=np.float32)[1], point_groups=[["gripper", 3], ["sphere", 2]],
                       body_names=["background", "sphere"], flow_horizon=16)


@pytest.mark.parametrize("kind", ["demos", "videos"])
def test_round_trip_is_exact(tmp_path, kind):
    ep = _episode(kind)
    back = read_episode(write_episode(tmp_path / "e.h5", ep))
    for key in ("proprio", "success", "task_emb"):
        np.testing.assert_array_equal(getattr(back, key), getattr(ep, key))
    if kind == "demos":
        np.testing.assert_array_equal(back.actions, ep.actions)
    else:
        assert back.actions is None
    for view, v in ep.views.items():
        for key in ("video", "points", "tracks", "vis", "seg", "past", "past_vis"):
            a, b = getattr(v, key), getattr(back.views[view], key)
            if a is None:
                assert b is None
            else:
                np.testing.assert_array_equal(a, b)
                assert a.dtype == b.dtype
    assert (back.task, back.kind, back.seed, back.task_id, back.point_groups, back.body_names, back.flow_horizon) == \
        (ep.task, ep.kind, ep.seed, ep.task_id, ep.point_groups, ep.body_names, ep.flow_horizon)
    assert [p.name for p in episode_files(tmp_path)] == ["e.h5"]
    assert back.success_recorded is True
    ep.success_recorded = False
    assert read_episode(write_episode(tmp_path / "e.h5", ep)).success_recorded is False


def test_truncated_file_named_error(tmp_path):
    p = write_episode(tmp_path / "e.h5", _episode())
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"e\.h5"):
        read_episode(p)


def test_foreign_hdf5_names_missing_key(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f.create_dataset("data", data=np.zeros(3))
    with pytest.raises(DatasetError, match=r"foreign\.h5: missing key '/root'"):
        open_episode(p)


def test_missing_view_key_named(tmp_path):
    p = write_episode(tmp_path / "e.h5", _episode())
    with h5py.File(p, "a") as f:
        del f["root/wrist/tracks"]
    with pytest.raises(DatasetError, match=r"missing key '/root/wrist/tracks'"):
        read_episode(p)


def test_demo_without_actions_and_missing_file(tmp_path):
    p = write_episode(tmp_path / "e.h5", _episode())
    with h5py.File(p, "a") as f:
        del f["root/actions"]
    with pytest.raises(DatasetError, match="'/root/actions'"):
        open_episode(p)
    with pytest.raises(DatasetError, match="no such file"):
        read_episode(tmp_path / "absent.h5")


def test_write_is_atomic_no_partial_final_file(tmp_path, monkeypatch):
    ep = _episode()
    ep.views["wrist"].tracks = None  # makes the writer fail midway
    with pytest.raises(Exception):
        write_episode(tmp_path / "e.h5", ep)
    assert not (tmp_path / "e.h5").exists()
    assert episode_files(tmp_path) == []


def test_point_sets_round_trip_and_old_files_have_one(tmp_path):
    ep = _episode()
    ep.views["third"].point_sets = 5  # N = 5 points: five sets of one
    path = write_episode(tmp_path / "a.h5", ep)
    back = read_episode(path)
    assert back.views["third"].point_sets == 5 and back.views["wrist"].point_sets == 1
    assert back.views["third"].point_set(2) == slice(2, 3)
    with h5py.File(path, "a") as f:  # a file written before point sets existed
        del f["root/third"].attrs["point_sets"]
    assert read_episode(path).views["third"].point_sets == 1
