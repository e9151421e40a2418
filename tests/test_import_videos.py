"""import-videos: a generated folder of episodes round-trips; each class of bad input names its file and
leaves no dataset behind."""
import json

import imageio.v3 as iio
import numpy as np
import pytest

from hinflow.data.hdf5 import episode_files, read_episode
from hinflow.data.import_videos import VideoImportError, import_videos
from test_lk_tracker import texture

T, SIZE = 12, 128
STEP = np.array([1.0, 0.5])  # the object's motion per frame, pixels (x, y)


def scene(t: int) -> np.ndarray:
    """A textured background with a textured 24 px square (the 'object') moving by STEP per frame."""
    bg = texture(SIZE, seed=0)
    obj = 255 - texture(24, seed=1)
    x0, y0 = (np.array([40.0, 50.0]) + STEP * t).round().astype(int)
    img = bg.copy()
    img[y0:y0 + 24, x0:x0 + 24] = obj
    return img.astype(np.uint8)


def make_folder(root, episodes=2, actions=True):
    src = root / "src"
    for e in range(episodes):
        d = src / f"ep{e}"
        (d / "wrist").mkdir(parents=True)
        frames = np.stack([scene(t) for t in range(T)])
        iio.imwrite(d / "third.mp4", frames, fps=10, codec="libx264", quality=10)
        for t in range(T):
            iio.imwrite(d / "wrist" / f"{t:03d}.png", frames[t])
        if actions:
            np.save(d / "actions.npy", np.random.default_rng(e).uniform(-1, 1, (T, 4)).astype(np.float32))
        (d / "masks" / "third").mkdir(parents=True)
        mask = np.zeros((SIZE, SIZE), np.uint8)
        mask[54:70, 44:60] = 255  # the square's interior at frame 0 (a margin off its edges)
        iio.imwrite(d / "masks" / "third" / "cube.png", mask)
    return src


def test_round_trip_of_a_generated_folder(tmp_path):
    src = make_folder(tmp_path)
    out = tmp_path / "data"
    r = import_videos(src, out, "real/push-square", points_per_object=8, progress=False)
    assert r == {"episodes": 2, "kind": "demos", "steps": 2 * T, "out": str(out), "tracker": "lk"}
    files = episode_files(out)
    assert len(files) == 2
    ep = read_episode(files[0])
    assert ep.task == "real/push-square" and ep.kind == "demos"
    assert np.array_equal(ep.actions, np.load(src / "ep0" / "actions.npy"))
    assert np.array_equal(ep.views["wrist"].video[3], scene(3))  # PNG frames are lossless
    assert np.abs(ep.views["third"].video.astype(int) - [scene(t) for t in range(T)]).mean() < 8  # MP4 is lossy
    assert ep.point_groups == [["cube", 8]]
    third = ep.views["third"]
    assert third.tracks.shape == (T, 17, 8, 2) and ep.views["wrist"].tracks.shape == (T, 17, 32, 2)
    # queries sit on the square at every step, and their flows move with it
    for t in (0, 5, 10):
        x0, y0 = np.array([40.0, 50.0]) + STEP * t
        px = third.points[t] * SIZE
        assert ((px[:, 0] > x0 - 1) & (px[:, 0] < x0 + 25) & (px[:, 1] > y0 - 1) & (px[:, 1] < y0 + 25)).all()
    k = 4
    moved = (third.tracks[:T - k, k] - third.tracks[:T - k, 0]) * SIZE
    ok = third.vis[:T - k, k]
    assert ok.mean() > 0.8
    assert np.abs(moved[ok] - k * STEP).mean() < 1.0


def test_videos_without_actions_import_as_videos(tmp_path):
    src = make_folder(tmp_path, episodes=1, actions=False)
    (src / "ep0" / "points.json").write_text(json.dumps({"wrist": {"cube": [[50, 60], [55, 62]]}}))
    r = import_videos(src, tmp_path / "v", "real/push-square", points_per_object=4, progress=False)
    ep = read_episode(episode_files(tmp_path / "v")[0])
    assert r["kind"] == "videos" and ep.actions is None
    assert ep.views["wrist"].points.shape == (T, 4, 2)  # clicked points replace the grid on that view


def test_dataset_info_says_success_is_not_recorded_for_imports(tmp_path, capsys):
    from hinflow.commands.dataset_info import DatasetInfo

    src = make_folder(tmp_path, episodes=1)
    import_videos(src, tmp_path / "d", "real/push-square", points_per_object=4, progress=False)
    assert read_episode(episode_files(tmp_path / "d")[0]).success_recorded is False
    DatasetInfo(tmp_path / "d", out=tmp_path / "f.png").run()
    out = capsys.readouterr().out
    assert "success (evaluation only): not recorded" in out and (tmp_path / "f.png").exists()


def test_dataset_info_reads_a_read_only_dataset_and_writes_nothing_into_it(tmp_path, monkeypatch):
    from hinflow.commands.dataset_info import DatasetInfo

    src = make_folder(tmp_path, episodes=1)
    import_videos(src, tmp_path / "d", "real/push-square", points_per_object=4, progress=False)
    before = sorted(p.name for p in (tmp_path / "d").iterdir())
    (tmp_path / "d").chmod(0o555)
    monkeypatch.chdir(tmp_path)
    try:
        DatasetInfo(tmp_path / "d").run()
    finally:
        (tmp_path / "d").chmod(0o755)
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == before
    assert list((tmp_path / "runs" / "dataset-info").glob("d_*.png"))


def _assert_fails(src, tmp_path, match):
    out = tmp_path / "data"
    with pytest.raises(VideoImportError, match=match):
        import_videos(src, out, "real/push-square", progress=False)
    assert not out.exists() and not (tmp_path / "data.partial").exists()


def test_missing_view(tmp_path):
    src = make_folder(tmp_path)
    (src / "ep1" / "third.mp4").unlink()
    _assert_fails(src, tmp_path, r"ep1: missing view 'third'")


def test_unequal_lengths(tmp_path):
    src = make_folder(tmp_path)
    (src / "ep0" / "wrist" / "011.png").unlink()
    _assert_fails(src, tmp_path, r"ep0: views have unequal lengths \{'third': 12, 'wrist': 11\}")


def test_actions_shorter_than_video(tmp_path):
    src = make_folder(tmp_path)
    np.save(src / "ep1" / "actions.npy", np.zeros((T - 3, 4), np.float32))
    _assert_fails(src, tmp_path, r"ep1/actions.npy: 9 actions for 12 video frames")


def test_nan_actions_are_named_by_file_and_row(tmp_path):
    src = make_folder(tmp_path)
    a = np.zeros((T, 4), np.float32)
    a[5, 2] = np.nan
    np.save(src / "ep1" / "actions.npy", a)
    _assert_fails(src, tmp_path, r"ep1/actions.npy: non-finite values \(1, the first in row 5\)")


def test_unreadable_file(tmp_path):
    src = make_folder(tmp_path)
    (src / "ep1" / "third.mp4").write_bytes(b"not a video")
    _assert_fails(src, tmp_path, r"ep1/third.mp4: unreadable video")
    src2 = make_folder(tmp_path / "b")
    (src2 / "ep0" / "wrist" / "004.png").write_bytes(b"garbage")
    _assert_fails(src2, tmp_path, r"ep0/wrist/004.png: unreadable image")


def test_a_failure_while_writing_leaves_nothing(tmp_path, monkeypatch):
    src = make_folder(tmp_path)
    import hinflow.data.import_videos as importer

    calls = []

    def failing_write(path, data):
        calls.append(path)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(path, data)

    real = importer.write_episode
    monkeypatch.setattr(importer, "write_episode", failing_write)
    with pytest.raises(OSError, match="disk full"):
        import_videos(src, tmp_path / "data", "real/push-square", progress=False)
    assert not (tmp_path / "data").exists() and not (tmp_path / "data.partial").exists()


def test_episodes_with_different_objects(tmp_path):
    src = make_folder(tmp_path)
    (src / "ep1" / "masks" / "third" / "cube.png").rename(src / "ep1" / "masks" / "third" / "ball.png")
    _assert_fails(src, tmp_path, r"ep1: objects on view 'third' are \['ball'\], but ep0 has \['cube'\]")
