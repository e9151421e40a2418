"""Episode folders to and from LeRobot's dataset layout v3.0 (hinflow.data.lerobot), checked with LeRobot's own
reader and writer (lerobot 0.4.4 from the package index, installed beside the tests by `make interop`)."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from conftest import TINY_PLANNER, TINY_POLICY
from hinflow.data.hdf5 import episode_files, read_episode
from hinflow.data.lerobot import export_lerobot, import_lerobot

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts" / "interop"))
from real import run_real  # noqa: E402

pytestmark = pytest.mark.sim

# |frame difference| in 0..255 levels after one H.264 pass at crf 0 in 4:4:4 (measured at 64 px: mean 0.36, max 2)
CODEC_MEAN_ABS, CODEC_MAX_ABS = 1.0, 3
# after LeRobot's own writer (AV1, crf 30, 4:2:0: a lossy recording, as a LeRobot user's dataset arrives)
RECORDED_MEAN_ABS = 8.0
HINFLOW = [sys.executable, "-m", "hinflow.cli"]


def assert_lerobot_loads(dataset, episodes):
    """LeRobot's LeRobotDataset opens `dataset` and holds exactly what `episodes` hold, frames within the codec."""
    r = run_real("lerobot_load.py", "--dataset", dataset, "--episodes", episodes)
    assert (r["frames"], r["episodes"]) == (r["expected_frames"], r["expected_episodes"]), r
    assert r["mismatched_rows"] and not any(r["mismatched_rows"].values()), r["mismatched_rows"]
    assert r["item_mismatches"] == 0
    assert r["video_abs_err_mean"] < CODEC_MEAN_ABS and r["video_abs_err_max"] <= CODEC_MAX_ABS, r
    return r


def test_place_sphere_demos_load_in_lerobots_reader_and_round_trip(tiny_pipeline, tmp_path):
    demos = tiny_pipeline["demos"]
    export_lerobot(demos, tmp_path / "lr", progress=False)
    r = assert_lerobot_loads(tmp_path / "lr", demos)
    assert {f"hinflow.{v}.{k}" for v in ("third", "wrist") for k in ("points", "tracks", "vis", "past", "past_vis")} \
        | {"hinflow.third.seg", "action", "observation.state"} <= set(r["features_compared"])

    back = import_lerobot(tmp_path / "lr", tmp_path / "back", progress=False)
    assert back["flows"] == "kept" and back["kind"] == "demos"
    ours = [read_episode(p) for p in episode_files(demos)]
    for a, b in zip(ours, [read_episode(p) for p in episode_files(tmp_path / "back")]):
        assert (a.task, a.kind, a.seed, a.env_id, a.task_id, a.point_groups, a.body_names, a.point_groups) == \
               (b.task, b.kind, b.seed, b.env_id, b.task_id, b.point_groups, b.body_names, b.point_groups)
        for key in ("actions", "proprio", "success", "task_emb", "robot_qpos"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        for view in ("third", "wrist"):
            for key in ("points", "tracks", "vis", "seg", "past", "past_vis"):
                x, y = getattr(a.views[view], key), getattr(b.views[view], key)
                assert (x is None) == (y is None), key
                if x is not None:
                    np.testing.assert_array_equal(x, y)
            diff = np.abs(a.views[view].video.astype(int) - b.views[view].video.astype(int))
            assert diff.mean() < CODEC_MEAN_ABS and diff.max() <= CODEC_MAX_ABS, (view, diff.mean(), diff.max())


def _ok(*args, timeout=600):
    r = subprocess.run([*HINFLOW, *map(str, args)], capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    return r


def test_a_dataset_recorded_by_lerobots_writer_imports_and_every_command_works_on_it(tiny_pipeline, tmp_path):
    demos = tiny_pipeline["demos"]
    rec = run_real("lerobot_write.py", "--episodes", demos, "--out", tmp_path / "rec")
    assert rec["video"]["observation.images.front"]["video.codec"] == "av1"
    r = subprocess.run([*HINFLOW, "import", str(tmp_path / "rec"), "--format", "lerobot", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "pass --task" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    data = tmp_path / "imported"
    _ok("import", tmp_path / "rec", "--format", "lerobot", "--out", data, "--task", "real/lerobot-sphere",
        "--image-size", "64", "--no-progress")
    ours, eps = [read_episode(p) for p in episode_files(demos)], [read_episode(p) for p in episode_files(data)]
    assert len(eps) == len(ours) and all(e.kind == "demos" for e in eps)
    for a, b in zip(ours, eps):
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.proprio, b.proprio)
        assert np.abs(a.views["third"].video.astype(int) - b.views["third"].video.astype(int)).mean() < RECORDED_MEAN_ABS
        v = b.views["wrist"]
        assert v.tracks.shape[1:] == (17, 32, 2) and v.vis.any()  # the wrist grid, followed by LK

    info = _ok("dataset-info", data, "--out", tmp_path / "info.png").stdout
    assert "2 episodes" in info and (tmp_path / "info.png").exists()
    _ok("train-planner", "--data", data, "--out", tmp_path / "planner", "--steps", "2", "--batch-size", "4",
        "--threads", "1", "--no-progress", *TINY_PLANNER)
    _ok("pretrain", "--demos", data, "--out", tmp_path / "policy", "--steps", "2", "--batch-size", "4",
        "--threads", "1", "--precision", "fp32", "--no-progress", *TINY_POLICY)
    assert (tmp_path / "planner" / "planner.pt").exists() and (tmp_path / "policy" / "policy.pt").exists()
    _ok("export", data, "--format", "atm", "--out", tmp_path / "atm", "--no-progress")
    _ok("export", data, "--format", "lerobot", "--out", tmp_path / "lr", "--no-progress")
    assert_lerobot_loads(tmp_path / "lr", data)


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
