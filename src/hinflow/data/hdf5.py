"""Write and read episode files (schema in hinflow.data.schema) safely.

Writes go to a temporary file in the same folder and are renamed into place only when complete, so a killed
collection never leaves a half-written episode under a final name. Reads check the schema and name the file and
the missing or malformed key.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from hinflow.data.schema import KINDS, REQUIRED_ROOT_ATTRS, SCHEMA_VERSION, VIEW_KEYS
from hinflow.errors import HinflowError
from hinflow.tasks import TASKS, get_task, recorded_task

TMP_SUFFIX = ".tmp.h5"


class DatasetError(HinflowError):
    pass


@dataclass
class ViewData:
    video: np.ndarray  # (T, H, W, 3) uint8 in memory (stored channels-first)
    points: np.ndarray  # (T, N, 2) [0, 1]
    tracks: np.ndarray  # (T, H_f + 1, N, 2) [0, 1]
    vis: np.ndarray  # (T, H_f + 1, N) bool
    seg: np.ndarray | None = None  # (T, H, W)
    past: np.ndarray | None = None  # (T, N, 2) [0, 1]: positions at t - 1 of the points queried at t
    past_vis: np.ndarray | None = None  # (T, N) bool
    point_sets: int = 1  # N = point_sets x points per set, side by side (hinflow.tracking.label.label_clip)
    fixed_tracks: np.ndarray | None = None  # (T, M, 2) [0, 1]: one point set through the whole video (ATM imports)
    fixed_vis: np.ndarray | None = None  # (T, M) bool

    def point_set(self, r: int) -> slice:
        """The columns (N axis) of query-point set r."""
        n = self.points.shape[1] // self.point_sets
        return slice(r * n, (r + 1) * n)


@dataclass
class EpisodeData:
    task: str
    kind: str
    seed: int
    proprio: np.ndarray
    success: np.ndarray
    views: dict[str, ViewData]
    actions: np.ndarray | None = None
    task_id: int = 0
    task_emb: np.ndarray | None = None
    point_groups: list = field(default_factory=list)
    body_names: list = field(default_factory=list)
    flow_horizon: int = 16
    recorded_image_size: int | None = None  # the camera resolution at collection (videos may be resized since)
    success_recorded: bool = True  # False: `success` is all False because nobody knows (imports, relabelled rollouts)
    env_id: str = ""  # the simulator env (task variant) it was recorded on; "" for imports of unregistered tasks
    robot_qpos: np.ndarray | None = None  # (T, 9): 7 arm joints, 2 fingers, from the simulator (None: not recorded)

    def __post_init__(self):
        if not self.env_id and self.task in TASKS:  # made in memory: the registry's current meaning of the name
            self.env_id = TASKS[self.task].env_id
        if self.recorded_image_size is None:
            self.recorded_image_size = self.image_size

    @property
    def num_steps(self) -> int:
        return len(self.proprio)

    @property
    def image_size(self) -> int:
        return int(next(iter(self.views.values())).video.shape[1])


def non_finite(arr) -> tuple[int, int] | None:
    """(how many, first row) of the NaN or infinite entries of a float array; None if it has none (or is not float)."""
    if arr is None or np.asarray(arr).dtype.kind != "f":
        return None
    bad = ~np.isfinite(arr)
    return (int(bad.sum()), int(np.argwhere(bad)[0][0])) if bad.any() else None


def check_finite(ep: EpisodeData, where: str | Path) -> None:
    """Refuse NaN or infinite numbers, naming the file and key: one would silently train a NaN model."""
    arrays = {"actions": ep.actions, "proprio": ep.proprio, "task_emb": ep.task_emb, "robot_qpos": ep.robot_qpos}
    for view, v in ep.views.items():
        arrays.update({f"{view}/points": v.points, f"{view}/tracks": v.tracks, f"{view}/past": v.past})
    for key, arr in arrays.items():
        found = non_finite(arr)
        if found:
            raise DatasetError(f"{where}: non-finite values in '{key}' ({found[0]} of {np.size(arr)}, the first at "
                               f"step {found[1]})")


def write_episode(path: str | Path, ep: EpisodeData) -> Path:
    path = Path(path)
    if ep.kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {ep.kind!r}")
    if ep.kind != "videos" and ep.actions is None:
        raise ValueError(f"a {ep.kind} episode needs actions")
    check_finite(ep, path)
    tmp = path.with_name(path.name.removesuffix(".h5") + TMP_SUFFIX)
    comp = dict(compression="gzip", compression_opts=4)
    with h5py.File(tmp, "w") as f:
        root = f.create_group("root")
        attrs = dict(schema_version=SCHEMA_VERSION, task=ep.task, env_id=ep.env_id, task_id=ep.task_id, kind=ep.kind, seed=ep.seed,
                     num_steps=ep.num_steps, image_size=ep.recorded_image_size, flow_horizon=ep.flow_horizon,
                     success=bool(np.any(ep.success)), success_recorded=bool(ep.success_recorded),
                     point_groups=json.dumps(ep.point_groups), body_names=json.dumps(ep.body_names))
        root.attrs.update(attrs)
        if ep.kind != "videos":
            root.create_dataset("actions", data=np.asarray(ep.actions, np.float32))
        root.create_dataset("proprio", data=np.asarray(ep.proprio, np.float32))
        root.create_dataset("success", data=np.asarray(ep.success, bool))
        if ep.task_emb is not None:
            root.create_dataset("task_emb", data=np.asarray(ep.task_emb, np.float32))
        if ep.robot_qpos is not None:
            root.create_dataset("robot_qpos", data=np.asarray(ep.robot_qpos, np.float32))
        for view, v in ep.views.items():
            g = root.create_group(view)
            g.attrs["point_sets"] = int(v.point_sets)
            g.create_dataset("video", data=np.ascontiguousarray(v.video.transpose(0, 3, 1, 2)), chunks=(1, 3) + v.video.shape[1:3], **comp)
            g.create_dataset("points", data=np.asarray(v.points, np.float32), **comp)
            g.create_dataset("tracks", data=np.asarray(v.tracks, np.float32), **comp)
            g.create_dataset("vis", data=np.asarray(v.vis, bool), **comp)
            if v.seg is not None:
                g.create_dataset("seg", data=np.asarray(v.seg, np.uint8), **comp)
            if v.past is not None:
                g.create_dataset("past", data=np.asarray(v.past, np.float32), **comp)
                g.create_dataset("past_vis", data=np.asarray(v.past_vis, bool), **comp)
            if v.fixed_tracks is not None:
                g.create_dataset("fixed_tracks", data=np.asarray(v.fixed_tracks, np.float32), **comp)
                g.create_dataset("fixed_vis", data=np.asarray(v.fixed_vis, bool), **comp)
    os.replace(tmp, path)
    return path


def _need(group, key, path):
    if key not in group:
        raise DatasetError(f"{path}: missing key '{group.name.rstrip('/')}/{key}' (not a hinflow episode, or truncated)")
    return group[key]


def open_episode(path: str | Path) -> h5py.File:
    """Open and validate an episode file; the caller reads lazily (datasets) or fully (read_episode)."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not a readable HDF5 file ({e}); it may be truncated or still being written") from None
    try:
        root = _need(f, "root", path)
        for a in REQUIRED_ROOT_ATTRS:
            if a not in root.attrs:
                raise DatasetError(f"{path}: missing attribute 'root.{a}'")
        if int(root.attrs["schema_version"]) > SCHEMA_VERSION:
            raise DatasetError(f"{path}: schema version {root.attrs['schema_version']} is newer than this hinflow ({SCHEMA_VERSION})")
        T = int(root.attrs["num_steps"])
        if root.attrs["kind"] != "videos":
            _need(root, "actions", path)
        for key in ("proprio", "success"):
            _need(root, key, path)
        views = [k for k in ("third", "wrist") if k in root]
        if not views:
            raise DatasetError(f"{path}: missing key '/root/third' (no camera views)")
        for view in views:
            for key in VIEW_KEYS:
                d = _need(root[view], key, path)
                if d.shape[0] != T:
                    raise DatasetError(f"{path}: '/root/{view}/{key}' has {d.shape[0]} steps, expected {T}")
    except Exception:
        f.close()
        raise
    return f


def _opt(group, key):
    return group[key][()] if key in group else None


def read_episode(path: str | Path) -> EpisodeData:
    with open_episode(path) as f:
        root = f["root"]
        a = root.attrs
        views = {}
        for view in ("third", "wrist"):
            if view not in root:
                continue
            g = root[view]
            try:
                views[view] = ViewData(video=g["video"][()].transpose(0, 2, 3, 1), points=g["points"][()],
                                       tracks=g["tracks"][()], vis=g["vis"][()], seg=_opt(g, "seg"),
                                       past=_opt(g, "past"), past_vis=_opt(g, "past_vis"),
                                       point_sets=int(g.attrs.get("point_sets", 1)),
                                       fixed_tracks=_opt(g, "fixed_tracks"), fixed_vis=_opt(g, "fixed_vis"))
            except OSError as e:  # a chunk that cannot be decompressed: truncated or damaged file
                raise DatasetError(f"{path}: cannot read '/root/{view}' ({e}); the file is damaged") from None
        task = recorded_task(str(a["task"]), str(a["env_id"]) if "env_id" in a else None, str(path))
        ep = EpisodeData(
            task=task, env_id=get_task(task).env_id if task in TASKS else str(a.get("env_id", "")), kind=str(a["kind"]), seed=int(a.get("seed", -1)), proprio=root["proprio"][()],
            success=root["success"][()], views=views, actions=root["actions"][()] if "actions" in root else None,
            task_id=int(a.get("task_id", 0)), task_emb=root["task_emb"][()] if "task_emb" in root else None,
            point_groups=json.loads(a.get("point_groups", "[]")), body_names=json.loads(a.get("body_names", "[]")),
            flow_horizon=int(a["flow_horizon"]), recorded_image_size=int(a["image_size"]),
            success_recorded=bool(a.get("success_recorded", True)), robot_qpos=_opt(root, "robot_qpos"),
        )
    check_finite(ep, path)
    return ep


def check_new_folder(out: str | Path, error: type[HinflowError] = HinflowError) -> None:
    """Exporters and importers write a new folder: one that exists stops them before anything is written."""
    if Path(out).exists():
        raise error(f"{out} already exists; choose another --out (nothing was written)")


def episode_files(folder: str | Path) -> list[Path]:
    """Finished episode files of a dataset folder, in collection order (temporary files are not episodes)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: no such dataset folder")
    return sorted(p for p in folder.glob("*.h5") if not p.name.endswith(TMP_SUFFIX))
