"""Episode folders to and from LeRobot's dataset layout v3.0 (hinflow.data.lerobot), checked with a reader that
follows LeRobot's documented layout and reader code (lerobot/datasets/utils.py, io_utils.py, dataset_metadata.py)."""
import json
import shutil
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hinflow.data.hdf5 import episode_files, read_episode
from hinflow.data.lerobot import export_lerobot, import_lerobot

pytestmark = pytest.mark.sim

# |frame difference| in 0..255 levels after one H.264 pass at crf 0 in 4:4:4 (measured at 64 px: mean 0.36, max 2)
CODEC_MEAN_ABS, CODEC_MAX_ABS = 1.0, 3


def lerobot_like_read(root):
    """What LeRobot's metadata and dataset classes read: info.json's templates and features, the tasks (index
    "task"), the episode rows, the frame table, and each episode's frames cut from its camera file by timestamp."""
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] > 0
    tasks = pq.read_table(root / "meta" / "tasks.parquet")
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]  # pandas reads tasks as its index
    rows = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    frames = pq.read_table(root / info["data_path"].format(chunk_index=0, file_index=0))
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert key in frames.column_names and key in info["features"]
    assert len(frames) == info["total_frames"] == rows[-1]["dataset_to_index"]
    videos = {}
    for key, ft in info["features"].items():
        if ft["dtype"] != "video":
            assert key in frames.column_names, key
            continue
        path = root / info["video_path"].format(video_key=key, chunk_index=0, file_index=0)
        video = iio.imread(path)
        assert len(video) == info["total_frames"] and list(video.shape[1:]) == ft["shape"]
        videos[key] = [video[int(round(r[f"videos/{key}/from_timestamp"] * info["fps"])):
                             int(round(r[f"videos/{key}/to_timestamp"] * info["fps"]))] for r in rows]
    for e, r in enumerate(rows):
        assert r["episode_index"] == e and r["dataset_to_index"] - r["dataset_from_index"] == r["length"]
        ep = frames.slice(r["dataset_from_index"], r["length"])
        assert ep.column("episode_index").to_pylist() == [e] * r["length"]
        assert ep.column("frame_index").to_pylist() == list(range(r["length"]))
    return info, rows, frames, videos


def test_place_sphere_demos_round_trip_through_lerobot(tiny_pipeline, tmp_path):
    demos = tiny_pipeline["demos"]
    r = export_lerobot(demos, tmp_path / "lr", progress=False)
    info, rows, frames, videos = lerobot_like_read(tmp_path / "lr")
    ours = [read_episode(p) for p in episode_files(demos)]
    assert r["episodes"] == len(rows) == 2 and set(videos) == {"observation.images.third", "observation.images.wrist"}
    state = frames.column("observation.state").combine_chunks().flatten().to_numpy().reshape(len(frames), -1)
    np.testing.assert_array_equal(state[: ours[0].num_steps], ours[0].proprio)
    for e, ep in enumerate(ours):
        err = np.abs(videos["observation.images.third"][e].astype(int) - ep.views["third"].video.astype(int))
        assert err.mean() < CODEC_MEAN_ABS and err.max() <= CODEC_MAX_ABS, (err.mean(), err.max())

    back = import_lerobot(tmp_path / "lr", tmp_path / "back", progress=False)
    assert back["flows"] == "kept" and back["kind"] == "demos"
    for a, b in zip(ours, [read_episode(p) for p in episode_files(tmp_path / "back")]):
        assert (a.task, a.kind, a.seed, a.env_id, a.task_id, a.point_groups, a.body_names, a.point_groups) == \
               (b.task, b.kind, b.seed, b.env_id, b.task_id, b.point_groups, b.body_names, b.point_groups)
        for key in ("actions", "proprio", "success", "task_emb"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        for view in ("third", "wrist"):
            for key in ("points", "tracks", "vis", "seg", "past", "past_vis"):
                x, y = getattr(a.views[view], key), getattr(b.views[view], key)
                assert (x is None) == (y is None), key
                if x is not None:
                    np.testing.assert_array_equal(x, y)
            diff = np.abs(a.views[view].video.astype(int) - b.views[view].video.astype(int))
            assert diff.mean() < CODEC_MEAN_ABS and diff.max() <= CODEC_MAX_ABS, (view, diff.mean(), diff.max())


def test_a_lerobot_dataset_from_elsewhere_is_labelled_by_a_tracker_and_trains_a_planner(tiny_pipeline, tmp_path):
    export_lerobot(tiny_pipeline["demos"], tmp_path / "lr", progress=False)
    # strip what only hinflow writes: what is left is any two-camera LeRobot dataset
    (tmp_path / "lr" / "meta" / "hinflow.json").unlink()
    data = tmp_path / "lr" / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    pq.write_table(table.select([c for c in table.column_names if not c.startswith("hinflow.")]), data)
    info = json.loads((tmp_path / "lr" / "meta" / "info.json").read_text())
    info["features"] = {k: v for k, v in info["features"].items() if not k.startswith("hinflow.")}
    (tmp_path / "lr" / "meta" / "info.json").write_text(json.dumps(info))

    hinflow = [sys.executable, "-m", "hinflow.cli"]
    r = subprocess.run([*hinflow, "import", str(tmp_path / "lr"), "--format", "lerobot", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "pass --task" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    r = subprocess.run([*hinflow, "import", str(tmp_path / "lr"), "--format", "lerobot", "--out", str(tmp_path / "videos"),
                        "--task", "real/lerobot-sphere", "--kind", "videos", "--image-size", "64", "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    eps = [read_episode(p) for p in episode_files(tmp_path / "videos")]
    assert len(eps) == 2 and all(e.kind == "videos" and e.actions is None for e in eps)
    v = eps[0].views["wrist"]
    assert v.tracks.shape[1:] == (17, 32, 2) and v.vis.any()  # the wrist grid, followed by LK
    r = subprocess.run([*hinflow, "train-planner", "--data", str(tmp_path / "videos"), "--out", str(tmp_path / "planner"),
                        "--steps", "2", "--batch-size", "4", "--image-size", "32", "--patch-size", "16", "--dim", "32",
                        "--depth", "1", "--heads", "2", "--threads", "1", "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "planner" / "planner.pt").exists()


def test_other_versions_and_missing_cameras_are_one_line(tmp_path, tiny_pipeline):
    export_lerobot(tiny_pipeline["demos"], tmp_path / "lr", progress=False)
    old = tmp_path / "old"
    shutil.copytree(tmp_path / "lr", old)
    info = json.loads((old / "meta" / "info.json").read_text())
    (old / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    hinflow = [sys.executable, "-m", "hinflow.cli", "import", "--format", "lerobot"]
    r = subprocess.run([*hinflow, str(old), "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and "version v2.1" in r.stderr and not (tmp_path / "o").exists(), r.stderr
    r = subprocess.run([*hinflow, str(tmp_path / "lr"), "--out", str(tmp_path / "o"), "--cameras", "a", "b"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "needs two cameras" in r.stderr, r.stderr
    assert pa.__version__  # parquet support is installed with hinflow (requirements.lock)
