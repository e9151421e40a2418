"""Datasets in LeRobot's layout (LeRobotDataset v3.0), out and in.

LeRobot's package does not install beside this one (lerobot 0.4.4 asks for torch < 2.11; ours is pinned to 2.13),
so hinflow writes and reads the layout itself, with pyarrow; the tests load every export with LeRobot's own
`LeRobotDataset` and import datasets made by its own writer (`make interop`, scripts/interop/):

    meta/info.json                               codebase_version "v3.0", fps, features, totals, path templates
    meta/tasks.parquet                           task strings (the pandas index "task") -> task_index
    meta/episodes/chunk-000/file-000.parquet     one row per episode: length, tasks, where its frames and videos are
    meta/stats.json                              per-feature min / max / mean / std (LeRobot normalises with these)
    data/chunk-000/file-000.parquet              one row per frame: observation.state, action, timestamp, frame_index,
                                                 episode_index, index, task_index, and our flows (below)
    videos/observation.images.<view>/chunk-000/file-000.mp4   every episode's frames, one after another (H.264)

Our per-step flow labels ride along as extra frame features (`hinflow.<view>.points`, `.tracks`, `.vis`,
`.past`, `.past_vis`, `hinflow.third.seg`; the simulator's joint positions as `hinflow.robot_qpos`) and the
episode metadata LeRobot has no place for (seeds, kind, env id, point groups) in meta/hinflow.json, so ours ->
LeRobot -> ours keeps every array but the frames exactly; the frames pass through the video codec once (H.264,
crf 0, 4:4:4: at most a few levels of 255, the bound tests/test_lerobot.py checks). A LeRobot dataset from
elsewhere (two cameras) is imported through `import_videos`: its frames, actions and state become an episode
folder whose flows a video tracker (LK, CoTracker) labels.
"""
from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import imageio
import imageio.v3 as iio
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from hinflow.data.hdf5 import (DatasetError, EpisodeData, ViewData, check_new_folder, episode_files, read_episode,
                               write_episode)
from hinflow.data.import_videos import import_videos
from hinflow.errors import HinflowError

CODEBASE_VERSION = "v3.0"
FPS = 20  # both simulators step their controllers at 20 Hz
PIX_FMT = "yuv444p"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
VIEWS = ("third", "wrist")
FLOW_KEYS = ("points", "tracks", "vis", "past", "past_vis")


def video_key(view: str) -> str:
    return f"observation.images.{view}"


def _feature(dtype: str, shape) -> dict:
    return {"dtype": dtype, "shape": list(shape), "names": None}


def _column(arr: np.ndarray) -> pa.Array:
    """(T, ...) -> one list per row, nested as LeRobot's reader casts each feature: a 1-D feature is a `Sequence`
    of fixed length (a fixed-size list), an N-D one a `datasets.ArrayND`, whose storage is N nested lists."""
    arr = np.ascontiguousarray(arr)
    if arr.ndim == 2:
        return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])
    col = pa.array(arr.reshape(-1))
    for n in reversed(arr.shape[1:]):
        col = pa.ListArray.from_arrays(pa.array(np.arange(0, len(col) + 1, n, dtype=np.int32)), col)
    return col


def _stats(arr: np.ndarray) -> dict:
    a = np.asarray(arr, np.float64).reshape(len(arr), -1)
    return {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "mean": a.mean(0).tolist(), "std": a.std(0).tolist(),
            "count": [len(a)]}


def _tasks_table(tasks: list[str]) -> pa.Table:
    """tasks.parquet as pandas writes it: the task strings are the index (LeRobot's load_tasks reads them so)."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    pandas_meta = {"index_columns": ["task"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.0"}
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def export_lerobot(src: Path, out: Path, robot_type: str = "panda", progress: bool = True) -> dict:
    """Our episode folder `src` -> a LeRobot v3.0 dataset folder `out` (new)."""
    src, out = Path(src), Path(out)
    files = episode_files(src)
    if not files:
        raise DatasetError(f"{src}: no episode files")
    check_new_folder(out)
    episodes = [read_episode(p) for p in tqdm(files, desc="read episodes", disable=not progress)]
    first = episodes[0]
    views = [v for v in VIEWS if v in first.views]
    has_actions = first.actions is not None
    has_qpos = all(ep.robot_qpos is not None for ep in episodes)
    tasks = sorted({ep.task for ep in episodes})
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        columns: dict[str, list] = {}
        episode_rows, offset = [], 0
        for e, ep in enumerate(episodes):
            T = ep.num_steps
            cols = {"observation.state": ep.proprio.astype(np.float32)}
            if has_actions:
                cols["action"] = ep.actions.astype(np.float32)
            if has_qpos:
                cols["hinflow.robot_qpos"] = ep.robot_qpos.astype(np.float32)
            for view in views:
                v = ep.views[view]
                for key in FLOW_KEYS:
                    if getattr(v, key) is not None:
                        cols[f"hinflow.{view}.{key}"] = getattr(v, key)
                if v.seg is not None:
                    cols[f"hinflow.{view}.seg"] = v.seg
            scalar = {"timestamp": (np.arange(T) / FPS).astype(np.float32), "frame_index": np.arange(T),
                      "episode_index": np.full(T, e), "index": offset + np.arange(T),
                      "task_index": np.full(T, tasks.index(ep.task))}
            for k, arr in {**cols, **scalar}.items():
                columns.setdefault(k, []).append(arr)
            row = {"episode_index": e, "tasks": [ep.task], "length": T, "data/chunk_index": 0, "data/file_index": 0,
                   "dataset_from_index": offset, "dataset_to_index": offset + T,
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
            for view in views:
                row.update({f"videos/{video_key(view)}/chunk_index": 0, f"videos/{video_key(view)}/file_index": 0,
                            f"videos/{video_key(view)}/from_timestamp": offset / FPS,
                            f"videos/{video_key(view)}/to_timestamp": (offset + T) / FPS})
            episode_rows.append(row)
            offset += T
        arrays = {k: np.concatenate(v) for k, v in columns.items()}
        data = {k: (_column(a) if a.ndim > 1 else pa.array(a)) for k, a in arrays.items()}
        path = tmp / DATA_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True)
        pq.write_table(pa.table(data), path)
        size = first.image_size
        for view in views:  # one file per camera, the episodes one after another
            path = tmp / VIDEO_PATH.format(video_key=video_key(view), chunk_index=0, file_index=0)
            path.parent.mkdir(parents=True)
            # H.264 at crf 0 in 4:4:4: near-lossless (the RGB <-> YUV rounding only); 4:2:0, LeRobot's default,
            # halves the colour resolution, which costs small images several levels per pixel
            with imageio.get_writer(path, fps=FPS, codec="libx264", pixelformat=PIX_FMT, macro_block_size=1,
                                    ffmpeg_params=["-crf", "0"]) as w:
                for ep in tqdm(episodes, desc=f"encode {view}", disable=not progress):
                    for frame in ep.views[view].video:
                        w.append_data(frame)
        ep_table = pa.Table.from_pylist(episode_rows)
        (tmp / EPISODES_PATH).parent.mkdir(parents=True)
        pq.write_table(ep_table, tmp / EPISODES_PATH)
        pq.write_table(_tasks_table(tasks), tmp / "meta" / "tasks.parquet")
        features = {k: _feature(str(a.dtype), a.shape[1:] or (1,)) for k, a in arrays.items()}
        for view in views:
            features[video_key(view)] = {
                "dtype": "video", "shape": [size, size, 3], "names": ["height", "width", "channels"],
                "info": {"video.height": size, "video.width": size, "video.codec": "h264", "video.pix_fmt": PIX_FMT,
                         "video.is_depth_map": False, "video.fps": FPS, "video.channels": 3, "has_audio": False}}
        info = {"codebase_version": CODEBASE_VERSION, "robot_type": robot_type, "total_episodes": len(episodes),
                "total_frames": offset, "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
                "video_files_size_in_mb": 200, "fps": FPS, "splits": {"train": f"0:{len(episodes)}"},
                "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features}
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n")
        stats = {k: _stats(a) for k, a in arrays.items() if k in ("observation.state", "action")}
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=4) + "\n")
        (tmp / "meta" / "hinflow.json").write_text(json.dumps({"schema_version": 1, "views": views, "episodes": [
            {"task": ep.task, "env_id": ep.env_id, "kind": ep.kind, "seed": ep.seed, "task_id": ep.task_id,
             "task_emb": None if ep.task_emb is None else ep.task_emb.tolist(), "point_groups": ep.point_groups,
             "body_names": ep.body_names, "flow_horizon": ep.flow_horizon, "image_size": ep.recorded_image_size,
             "success": np.asarray(ep.success, bool).tolist(), "success_recorded": ep.success_recorded,
             "point_sets": {v: ep.views[v].point_sets for v in views}} for ep in episodes]}) + "\n")
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "episodes": len(episodes), "frames": offset, "views": views}


def read_lerobot(root: Path) -> tuple[dict, list[dict], pa.Table]:
    """(info.json, episode rows, the frames table) of a LeRobot v3.0 dataset folder."""
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.exists():
        raise DatasetError(f"{root}: no meta/info.json (not a LeRobot dataset folder)")
    info = json.loads(info_path.read_text())
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise DatasetError(f"{root}: LeRobot dataset version {info.get('codebase_version')}, this reads {CODEBASE_VERSION} "
                           f"(LeRobot converts older ones: lerobot/datasets/v30/convert_dataset_v21_to_v30.py)")
    episode_files_ = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not episode_files_:
        raise DatasetError(f"{root}: no meta/episodes/chunk-*/file-*.parquet")
    rows = [r for p in episode_files_ for r in pq.read_table(p).to_pylist()]
    data_files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not data_files:
        raise DatasetError(f"{root}: no data/chunk-*/file-*.parquet")
    table = pa.concat_tables([pq.read_table(p) for p in data_files])
    return info, sorted(rows, key=lambda r: r["episode_index"]), table


def _frames(root: Path, info: dict, row: dict, key: str, cache: dict) -> np.ndarray:
    path = root / info["video_path"].format(video_key=key, chunk_index=row[f"videos/{key}/chunk_index"],
                                            file_index=row[f"videos/{key}/file_index"])
    if path not in cache:
        if not path.exists():
            raise DatasetError(f"{path}: missing video file")
        cache.clear()  # one decoded file at a time
        cache[path] = iio.imread(path)
    lo = int(round(row[f"videos/{key}/from_timestamp"] * info["fps"]))
    return cache[path][lo: lo + int(row["length"])]


def _array(table: pa.Table, key: str, lo: int, hi: int, shape) -> np.ndarray:
    col = table.column(key).slice(lo, hi - lo).combine_chunks()
    if not pa.types.is_list(col.type) and not pa.types.is_fixed_size_list(col.type):
        return col.to_numpy(zero_copy_only=False)
    while pa.types.is_list(col.type) or pa.types.is_fixed_size_list(col.type):
        col = col.flatten()  # the values of every row, one level less nested
    return col.to_numpy(zero_copy_only=False).reshape(hi - lo, *shape)


def import_lerobot(src: Path, out: Path, task: str | None = None, cameras: tuple[str, str] | None = None,
                   kind: str | None = None, tracker_name: str = "lk", tracker_checkpoint: Path | None = None,
                   image_size: int = 128, progress: bool = True) -> dict:
    """A LeRobot v3.0 dataset `src` -> our episode folder `out` (new). Our own exports come back with their flows;
    any other dataset is labelled by `tracker_name` through import_videos, from its `cameras` (two video
    features, the third-person one first; default: its first two)."""
    src, out = Path(src), Path(out)
    info, rows, table = read_lerobot(src)
    check_new_folder(out)
    features = info["features"]
    ours = json.loads((src / "meta" / "hinflow.json").read_text()) if (src / "meta" / "hinflow.json").exists() else None
    videos = [k for k, f in features.items() if f.get("dtype") == "video"]
    if cameras is None:
        cameras = tuple(video_key(v) for v in ours["views"]) if ours else tuple(videos[:2])
    if len(cameras) != 2 or any(c not in videos for c in cameras):
        raise HinflowError(f"{src}: needs two cameras; its video features are {videos}, asked for {list(cameras)}")
    if ours is None and task is None:
        raise HinflowError(f"{src}: a LeRobot dataset from elsewhere does not name a hinflow task: pass --task")
    cache: dict = {}
    if ours is not None:
        return _import_ours(src, out, info, rows, table, ours, cameras, kind, cache, progress)
    with tempfile.TemporaryDirectory(prefix="lerobot-import-") as tmp:  # import_videos' folder layout
        for row in tqdm(rows, desc="decode episodes", disable=not progress):
            e, lo, hi = row["episode_index"], row["dataset_from_index"], row["dataset_to_index"]
            folder = Path(tmp) / f"episode_{e:06d}"
            for cam, view in zip(cameras, VIEWS):
                (folder / view).mkdir(parents=True)
                for t, frame in enumerate(_frames(src, info, row, cam, cache)):
                    iio.imwrite(folder / view / f"{t:06d}.png", frame)
            if "action" in features and kind != "videos":
                np.save(folder / "actions.npy", _array(table, "action", lo, hi, features["action"]["shape"]))
            if "observation.state" in features:
                np.save(folder / "proprio.npy", _array(table, "observation.state", lo, hi,
                                                       features["observation.state"]["shape"]))
        r = import_videos(Path(tmp), out, task, VIEWS, tracker_name, tracker_checkpoint, image_size, progress=progress)
    return {"out": r["out"], "episodes": r["episodes"], "kind": r["kind"], "steps": r["steps"], "flows": r["tracker"]}


def _import_ours(src, out, info, rows, table, ours, cameras, kind, cache, progress) -> dict:
    features = info["features"]
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        steps = 0
        for row, meta in tqdm(list(zip(rows, ours["episodes"])), desc="import", disable=not progress):
            lo, hi = row["dataset_from_index"], row["dataset_to_index"]

            def get(key):
                return _array(table, key, lo, hi, features[key]["shape"]) if key in features else None

            views = {}
            for cam, view in zip(cameras, ours["views"]):
                fields = {k: get(f"hinflow.{view}.{k}") for k in (*FLOW_KEYS, "seg")}
                views[view] = ViewData(video=_frames(src, info, row, cam, cache), point_sets=meta["point_sets"][view],
                                       **fields)
            actions = get("action") if kind != "videos" else None
            T = hi - lo
            write_episode(tmp / f"episode_{row['episode_index']:05d}.h5", EpisodeData(
                task=meta["task"], env_id=meta["env_id"], kind="videos" if kind == "videos" else meta["kind"],
                seed=meta["seed"], proprio=get("observation.state"), success=np.asarray(meta["success"], bool),
                views=views, actions=actions, task_id=meta["task_id"],
                task_emb=None if meta["task_emb"] is None else np.asarray(meta["task_emb"], np.float32),
                point_groups=meta["point_groups"], body_names=meta["body_names"], flow_horizon=meta["flow_horizon"],
                recorded_image_size=meta["image_size"], success_recorded=meta["success_recorded"],
                robot_qpos=get("hinflow.robot_qpos")))
            steps += T
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "episodes": len(rows), "kind": "videos" if kind == "videos" else ours["episodes"][0]["kind"],
            "steps": steps, "flows": "kept"}
