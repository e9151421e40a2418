"""Your own videos (and demos) -> the project's HDF5 episodes, with flow labels from a video tracker.

Input: a folder with one sub-folder per episode, each holding

    <view>.mp4 or <view>/ (PNG frames, sorted by name)   one per view (default views: third, wrist)
    actions.npy | actions.csv   optional (T, A), one action per frame: makes the episode a demo
    proprio.npy | proprio.csv   optional (T, P) robot state (zeros when absent: the planner does not read it)
    masks/<view>/<object>.png   optional, first frame: non-zero pixels belong to <object>
    points.json                 optional, first frame: {"<view>": {"<object>": [[x, y], ...]}} clicked pixels

Query points per frame, as in simulation: on a view with masks or clicked points, `points_per_object` points
per object are drawn on the first frame, followed through the clip by the tracker, and the positions they
reached at step t (lost points are replaced by surviving points of the same object) are that step's queries;
a view without either uses the fixed grid (the paper's choice for the wrist camera). Then every step's queries
are tracked 16 frames ahead, exactly as collection does.

Everything is read and checked before anything is written, episodes go to a temporary folder that is renamed
to `out` only when all succeeded, so bad input leaves no partial dataset behind.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np
from tqdm import tqdm

from hinflow.data.hdf5 import EpisodeData, ViewData, check_new_folder, non_finite, write_episode
from hinflow.errors import HinflowError
from hinflow.tasks import TASKS, get_task, task_embedding, task_index
from hinflow.tracking import Clip, GridSampler, make_tracker
from hinflow.tracking.label import FLOW_HORIZON

VIDEO_EXTS = (".mp4", ".avi", ".mov", ".mkv")


class VideoImportError(HinflowError, ValueError):
    """Bad input to import-videos; the message names the file and the problem."""


@dataclass
class RawEpisode:
    name: str
    frames: dict[str, np.ndarray]  # view -> (T, S, S, 3) uint8, resized
    actions: np.ndarray | None
    proprio: np.ndarray | None
    objects: dict[str, dict[str, np.ndarray]]  # view -> object -> (M, 2) candidate first-frame pixels


def _read_video(path: Path, size: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Frames resized to size x size, and the recorded (height, width) (clicked points are in its pixels)."""
    try:
        if path.is_dir():
            files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".png")
            if not files:
                raise VideoImportError(f"{path}: no PNG frames in this folder")
            frames = []
            for f in files:
                try:
                    frames.append(iio.imread(f))
                except Exception as e:
                    raise VideoImportError(f"{f}: unreadable image ({e})") from None
        else:
            frames = list(iio.imread(path))
    except VideoImportError:
        raise
    except Exception as e:
        raise VideoImportError(f"{path}: unreadable video ({e})") from None
    if not frames:
        raise VideoImportError(f"{path}: the video has no frames")
    out = []
    for f in frames:
        f = np.asarray(f)
        if f.ndim == 2:
            f = np.repeat(f[..., None], 3, -1)
        if f.ndim != 3 or f.shape[-1] not in (3, 4):
            raise VideoImportError(f"{path}: frames must be RGB images, got shape {f.shape}")
        out.append(cv2.resize(f[..., :3].astype(np.uint8), (size, size), interpolation=cv2.INTER_AREA))
    return np.stack(out), np.asarray(frames[0]).shape[:2]


def _read_array(folder: Path, stem: str) -> tuple[np.ndarray | None, Path | None]:
    for path in (folder / f"{stem}.npy", folder / f"{stem}.csv"):
        if path.exists():
            try:
                a = np.load(path) if path.suffix == ".npy" else np.loadtxt(path, delimiter=",", ndmin=2)
            except Exception as e:
                raise VideoImportError(f"{path}: unreadable {stem} array ({e})") from None
            a = np.asarray(a, np.float32)
            if a.ndim != 2:
                raise VideoImportError(f"{path}: {stem} must be a (T, D) array, got shape {a.shape}")
            return a, path
    return None, None


def _find_view(folder: Path, view: str) -> Path:
    for ext in VIDEO_EXTS:
        if (folder / f"{view}{ext}").exists():
            return folder / f"{view}{ext}"
    if (folder / view).is_dir():
        return folder / view
    raise VideoImportError(f"{folder}: missing view {view!r} (expected {view}.mp4 or a {view}/ folder of PNG frames)")


def _objects(folder: Path, view: str, orig_hw: tuple[int, int], size: int) -> dict[str, np.ndarray]:
    """Candidate first-frame pixels (at `size`) per object, from masks or clicked points."""
    objs: dict[str, np.ndarray] = {}
    mask_dir = folder / "masks" / view
    if mask_dir.is_dir():
        for p in sorted(mask_dir.glob("*.png")):
            try:
                m = np.asarray(iio.imread(p))
            except Exception as e:
                raise VideoImportError(f"{p}: unreadable mask ({e})") from None
            m = m.max(-1) if m.ndim == 3 else m
            rows, cols = np.nonzero(m)
            if len(rows) == 0:
                raise VideoImportError(f"{p}: the mask of {p.stem!r} is empty")
            scale = np.array([size / m.shape[1], size / m.shape[0]])
            objs[p.stem] = (np.stack([cols, rows], 1) + 0.5) * scale
    pj = folder / "points.json"
    if pj.exists():
        try:
            clicked = json.loads(pj.read_text()).get(view, {})
            for name, pts in clicked.items():
                pts = np.asarray(pts, np.float64).reshape(-1, 2)
                h, w = orig_hw
                objs[name] = pts * np.array([size / w, size / h])
        except (ValueError, AttributeError) as e:
            raise VideoImportError(f"{pj}: expected {{\"<view>\": {{\"<object>\": [[x, y], ...]}}}} ({e})") from None
    return objs


def read_raw_episode(folder: Path, views: tuple[str, ...], size: int) -> RawEpisode:
    frames, objects = {}, {}
    for view in views:
        path = _find_view(folder, view)
        frames[view], orig_hw = _read_video(path, size)
        objects[view] = _objects(folder, view, orig_hw, size)
    lengths = {v: len(f) for v, f in frames.items()}
    if len(set(lengths.values())) > 1:
        raise VideoImportError(f"{folder}: views have unequal lengths {lengths}")
    T = next(iter(lengths.values()))
    if T < 2:
        raise VideoImportError(f"{folder}: an episode needs at least 2 frames, got {T}")
    actions, apath = _read_array(folder, "actions")
    if actions is not None and len(actions) != T:
        raise VideoImportError(f"{apath}: {len(actions)} actions for {T} video frames (one action per frame needed)")
    proprio, ppath = _read_array(folder, "proprio")
    if proprio is not None and len(proprio) != T:
        raise VideoImportError(f"{ppath}: {len(proprio)} rows for {T} video frames")

    for arr, path in ((actions, apath), (proprio, ppath)):
        found = non_finite(arr)
        if found:
            raise VideoImportError(f"{path}: non-finite values ({found[0]}, the first in row {found[1]})")
    return RawEpisode(folder.name, frames, actions, proprio, objects)


def _query_points(frames, objects, counts, tracker, rng):
    """Per-step queries on the objects: first-frame samples followed through the clip (see module doc)."""
    T = len(frames)
    starts, groups = [], []
    for name, cand in objects.items():
        n = counts(name)
        starts.append(cand[rng.choice(len(cand), n, replace=len(cand) < n)])
        groups.append((name, n))
    start = np.concatenate(starts)
    tracks, vis = tracker.track(Clip(rgb=frames), np.array([0]), start[None], T - 1)
    tracks, vis = tracks[0], vis[0]  # (T, N, 2), (T, N)
    points = tracks.copy()
    lo = 0
    for _, n in groups:  # a lost point is re-drawn from the surviving points of its object
        sl = slice(lo, lo + n)
        for t in range(T):
            alive = np.nonzero(vis[t, sl])[0]
            lost = np.nonzero(~vis[t, sl])[0]
            if len(lost) and len(alive):
                points[t, lo + lost] = tracks[t, lo + rng.choice(alive, len(lost))]
        lo += n
    return points, [[name, n] for name, n in groups]


def import_videos(src: Path, out: Path, task: str, views: tuple[str, ...] = ("third", "wrist"),
                  tracker_name: str = "lk", tracker_checkpoint: Path | None = None, image_size: int = 128,
                  points_per_object: int | None = None, seed: int = 0, progress: bool = True) -> dict:
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise VideoImportError(f"{src}: no such folder")
    check_new_folder(out, VideoImportError)
    if tracker_name == "gt":
        raise VideoImportError("the ground-truth tracker needs simulator state; imported videos use --tracker lk or cotracker")
    folders = sorted(p for p in src.iterdir() if p.is_dir())
    if not folders:
        raise VideoImportError(f"{src}: no episode folders inside (expected one sub-folder per episode)")
    tracker = make_tracker(tracker_name, tracker_checkpoint)
    try:  # a registered task lends its point counts and task id; any other name is a new (real-robot) task
        spec = get_task(task)
    except HinflowError:
        spec = None
    spec_counts = {b.name: b.count for b in spec.bodies} if spec else {}

    def counts(name: str) -> int:
        return points_per_object or spec_counts.get(name, 10)

    raws = [read_raw_episode(f, views, image_size) for f in tqdm(folders, desc="check input", disable=not progress)]
    kinds = {r.actions is not None for r in raws}
    if len(kinds) > 1:
        missing = [r.name for r in raws if r.actions is None]
        raise VideoImportError(f"{src}: some episodes have actions and some do not (none in {missing[:5]}); "
                           "import demos and videos into separate datasets")
    kind = "demos" if kinds == {True} else "videos"
    layout = {v: sorted(raws[0].objects[v]) for v in views}  # every episode must give the same query points
    for r in raws[1:]:
        for v in views:
            if sorted(r.objects[v]) != layout[v]:
                raise VideoImportError(f"{src / r.name}: objects on view {v!r} are {sorted(r.objects[v])}, but "
                                       f"{raws[0].name} has {layout[v]}; every episode needs the same masks/points")
    rng = np.random.default_rng(seed)
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        for i, raw in enumerate(tqdm(raws, desc=f"label flows ({tracker.name})", disable=not progress)):
            T = len(raw.frames[views[0]])
            vdata, groups = {}, []
            for view in views:
                frames = raw.frames[view]
                if raw.objects[view]:
                    points, g = _query_points(frames, raw.objects[view], counts, tracker, rng)
                    if view == views[0]:
                        groups = g
                else:
                    grid = GridSampler(image_size).sample(None, rng)
                    points = np.repeat(grid[None], T, 0)
                clip = Clip(rgb=frames)
                tracks, vis = tracker.track(clip, np.arange(T), points, FLOW_HORIZON)
                past, past_vis = tracker.track(clip, np.arange(T), points, 1, offsets=np.array([-1]))
                vdata[view] = ViewData(video=frames, points=points / image_size, tracks=tracks / image_size, vis=vis,
                                       past=past[:, 0] / image_size, past_vis=past_vis[:, 0])
            name = spec.name if spec else task
            write_episode(tmp / f"{i:05d}_{raw.name}.h5", EpisodeData(
                task=name, kind=kind, seed=i, proprio=raw.proprio if raw.proprio is not None else np.zeros((T, 8), np.float32),
                success=np.zeros(T, bool), success_recorded=False, views=vdata, actions=raw.actions,
                task_id=task_index(name) if spec else 0,
                task_emb=task_embedding(name) if spec else np.zeros(len(TASKS), np.float32),
                point_groups=groups, body_names=[], flow_horizon=FLOW_HORIZON, recorded_image_size=image_size))
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"episodes": len(raws), "kind": kind, "steps": sum(len(r.frames[views[0]]) for r in raws), "out": str(out),
            "tracker": tracker.name}
