"""Datasets in ATM's layout (Large-Trajectory-Model/ATM), out and in.

ATM keeps one task per folder: `demo_<i>.hdf5` files, the frames again as PNGs under `images/demo_<i>/`, and
`train/` and `val/` folders of relative links to the files (what `scripts/split_libero_dataset.py` makes and its
training scripts glob). Each file holds, under `root/`:

    actions              (T, A) float32      zeros for action-free videos (attribute actions_recorded = False)
    task_emb_bert        (768,) float32      ATM's BERT sentence embedding of the task; here a stand-in (below)
    extra_states/<key>   (T, k) float32      proprio split into ATM's keys where the task's fields map to them
    <view>/video         (1, T, 3, H, W) uint8
    <view>/tracks        (1, T, N, 2) float32  one fixed set of N points followed through the whole video, (x, y)
                                               divided by the image size
    <view>/vis           (1, T, N) bool

ATM finds the views as every `root` key other than actions, task_emb_bert and extra_states, so nothing else may sit
at that level: what our format has beyond ATM's (the per-step query points and their 16-step tracks, segmentation,
the episode's task, kind and seed) goes into `root/<view>/hinflow/` and `root` attributes, which ATM ignores and
`import_atm` reads back, so ours -> ATM -> ours is exact. Views are named as in ATM's LIBERO sets: `agentview`
(our `third`) and `eye_in_hand` (our `wrist`).

Our files track different query points at every step (16 steps ahead); ATM needs one point set through the whole
video. An export therefore follows the query points of every 8th step forward and back through the episode with a
video tracker (LK by default, CoTracker with a checkpoint), adding those of any step where none is visible (ATM
samples its points among those visible at a window's first step), unless the episode came from ATM's layout,
whose fixed tracks it kept. `extra_states` holds `joint_states` and `gripper_states` (what ATM's BC configs read)
where the episode recorded the simulator's joint positions, `ee_pos`/`ee_ori` where its proprio has the TCP pose.
An import turns ATM's fixed tracks into our per-step labels exactly: step t's query points are the fixed points'
positions at t, their track is the next 16 positions (the last frame repeated past the end), `past` the one
before; the fixed tracks are kept too.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
from pathlib import Path

import h5py
import imageio.v3 as iio
import numpy as np
from tqdm import tqdm

from hinflow.data.hdf5 import (DatasetError, EpisodeData, ViewData, check_new_folder, episode_files, read_episode,
                               write_episode)
from hinflow.errors import HinflowError
from hinflow.tasks import TASKS, get_task, task_embedding, task_index
from hinflow.tracking import Clip, make_tracker
from hinflow.tracking.label import FLOW_HORIZON

ATM_VIEWS = {"third": "agentview", "wrist": "eye_in_hand"}
ATM_ROOT_KEYS = ("actions", "task_emb_bert", "extra_states")  # what ATM removes from root's keys to find the views
TASK_EMB_SIZE = 768  # ATM's language encoder input (bert-base-cased pooler output)
SEED_EVERY = 8  # an export's fixed tracks start from the query points of every this many steps (and go both ways)
# Our proprio fields (TaskSpec.proprio) -> ATM's extra_states keys, as slices of the field
EXTRA_STATES = {"tcp_pose": (("ee_pos", 0, 3), ("ee_ori", 3, 7)), "gripper_opening": (("gripper_states", 0, 1),),
                "joints": (("joint_states", 0, 7),), "gripper": (("gripper_states", 0, 2),)}
FIELD_SIZES = {"tcp_pose": 7, "gripper_opening": 1, "joints": 7, "gripper": 2}


def task_embedding_stand_in(task: str) -> np.ndarray:
    """A fixed unit vector of ATM's embedding size drawn from the task name: no language model runs here, so this
    stands in for ATM's BERT embedding (same size; one task, one vector; different tasks, different vectors)."""
    seed = int.from_bytes(hashlib.sha256(task.encode()).digest()[:8], "little")
    v = np.random.default_rng(seed).standard_normal(TASK_EMB_SIZE).astype(np.float32)
    return v / np.linalg.norm(v)


def extra_states(ep: EpisodeData) -> dict[str, np.ndarray]:
    """ATM's extra_states keys, plus our proprio whole as `proprio`: joint_states (7) and gripper_states (2, the
    finger joints, as in ATM's LIBERO files and its BC configs' extra_state_keys) from the simulator's joint
    positions where the episode recorded them, else from the proprio fields that map to ATM's keys."""
    out = {"proprio": ep.proprio.astype(np.float32)}
    if ep.task in TASKS:
        lo = 0
        for name in get_task(ep.task).proprio:
            for key, a, b in EXTRA_STATES.get(name, ()):
                out[key] = ep.proprio[:, lo + a: lo + b].astype(np.float32)
            lo += FIELD_SIZES.get(name, 0)
    if ep.robot_qpos is not None:
        out["joint_states"] = ep.robot_qpos[:, :7].astype(np.float32)
        out["gripper_states"] = ep.robot_qpos[:, 7:9].astype(np.float32)
    return out


def _track_seeds(v: ViewData, tracker, clip: Clip, seeds: list[int], size: int) -> tuple[np.ndarray, np.ndarray]:
    """The first query set of each step in `seeds`, followed forward and back through the whole video:
    (T, len(seeds) * N, 2) in [0, 1] and (T, len(seeds) * N). A point hidden at its own step (the recorded
    visibility says so) stays invisible throughout: it was never seen."""
    T = len(v.video)
    sets = np.stack([v.points[s, v.point_set(0)] for s in seeds]) * size  # (S, N, 2)
    seen = np.stack([v.vis[s, 0, v.point_set(0)] for s in seeds])  # (S, N)
    seen[~seen.any(1)] = True  # a step whose every query point is hidden: take them as they are
    offsets = np.arange(-(T - 1), T)
    out, vis = tracker.track(clip, np.asarray(seeds), sets, T - 1, offsets=offsets)  # (S, 2T-1, N, ...)
    frame = np.arange(T)[None] - np.asarray(seeds)[:, None] + T - 1  # (S, T): frame t of the seed at s
    tracks = np.take_along_axis(out, frame[:, :, None, None], 1)
    vis = np.take_along_axis(vis, frame[:, :, None], 1) & seen[:, None]
    return (tracks.transpose(1, 0, 2, 3).reshape(T, -1, 2) / size).astype(np.float32), vis.transpose(1, 0, 2).reshape(T, -1)


def _fixed_tracks(v: ViewData, tracker, size: int) -> tuple[np.ndarray, np.ndarray]:
    """One point set through the whole video: kept from an ATM import, else the query points of every
    SEED_EVERY-th step, each followed forward and back (ATM too follows ~1,000 points seeded at random frames),
    plus those of any step where none of them is visible: ATM samples the points visible at a window's first
    step, so a step without one stops its dataloader."""
    if v.fixed_tracks is not None:
        return v.fixed_tracks, v.fixed_vis
    T = len(v.video)
    clip = Clip(rgb=v.video)
    seeds = list(range(0, T, SEED_EVERY))
    tracks, vis = _track_seeds(v, tracker, clip, seeds, size)
    while True:  # seeding a step makes its points (those inside the image) visible there
        empty = [t for t in np.nonzero(~vis.any(1))[0] if t not in seeds]
        if not empty:
            return tracks, vis
        seeds.append(int(empty[0]))
        more, more_vis = _track_seeds(v, tracker, clip, seeds[-1:], size)
        tracks, vis = np.concatenate([tracks, more], 1), np.concatenate([vis, more_vis], 1)


def export_atm(src: Path, out: Path, tracker_name: str = "lk", tracker_checkpoint: Path | None = None,
               val_fraction: float = 0.1, progress: bool = True) -> dict:
    """Our episode folder `src` -> an ATM task folder `out` (new): demo_<i>.hdf5, images/, train/, val/."""
    src, out = Path(src), Path(out)
    files = episode_files(src)
    if not files:
        raise DatasetError(f"{src}: no episode files")
    check_new_folder(out)
    if not 0 <= val_fraction < 1:
        raise HinflowError(f"--val-fraction must be in [0, 1), got {val_fraction}")
    if tracker_name == "gt":
        raise HinflowError("an export tracks the videos again: use --tracker lk or cotracker (the simulator is gone)")
    tracker = make_tracker(tracker_name, tracker_checkpoint)
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        names = []
        for i, path in enumerate(tqdm(files, desc="export atm", unit="ep", disable=not progress)):
            ep = read_episode(path)
            names.append(f"demo_{i}")
            _write_atm_episode(tmp / f"demo_{i}.hdf5", tmp / "images" / f"demo_{i}", ep, tracker)
        n_val = math.ceil(len(names) * val_fraction) if len(names) > 1 else 0
        for split, part in (("train", names[: len(names) - n_val]), ("val", names[len(names) - n_val:])):
            (tmp / split).mkdir()
            for name in part:  # relative links, as ATM's split script makes them
                os.symlink(Path("..") / f"{name}.hdf5", tmp / split / f"{name}.hdf5")
        (tmp / "hinflow_export.json").write_text(json.dumps(
            {"source": str(src), "episodes": len(names), "tracker": tracker.name, "train": len(names) - n_val,
             "val": n_val, "views": ATM_VIEWS, "task_emb_bert": "stand-in (hinflow.data.atm.task_embedding_stand_in)"},
            indent=2) + "\n")
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "episodes": len(names), "train": len(names) - n_val, "val": n_val,
            "tracker": tracker.name}


def _write_atm_episode(path: Path, image_dir: Path, ep: EpisodeData, tracker) -> None:
    T = ep.num_steps
    size = ep.image_size
    with h5py.File(path, "w") as f:
        root = f.create_group("root")
        root.attrs.update(hinflow_schema=1, task=ep.task, env_id=ep.env_id, kind=ep.kind, seed=ep.seed,
                          task_id=ep.task_id, flow_horizon=ep.flow_horizon, image_size=ep.recorded_image_size,
                          success_recorded=bool(ep.success_recorded), actions_recorded=ep.actions is not None,
                          point_groups=json.dumps(ep.point_groups), body_names=json.dumps(ep.body_names))
        actions = ep.actions if ep.actions is not None else np.zeros((T, 7), np.float32)
        root.create_dataset("actions", data=np.asarray(actions, np.float32))
        root.create_dataset("task_emb_bert", data=task_embedding_stand_in(ep.task))
        es = root.create_group("extra_states")
        for key, arr in extra_states(ep).items():
            es.create_dataset(key, data=arr)
        for view, v in ep.views.items():
            g = root.create_group(ATM_VIEWS[view])
            fixed, fixed_vis = _fixed_tracks(v, tracker, size)
            g.create_dataset("video", data=np.ascontiguousarray(v.video.transpose(0, 3, 1, 2))[None],
                             compression="gzip", compression_opts=4)
            g.create_dataset("tracks", data=fixed[None].astype(np.float32))
            g.create_dataset("vis", data=fixed_vis[None].astype(bool))
            h = g.create_group("hinflow")
            h.attrs["point_sets"] = int(v.point_sets)
            h.attrs["tracks_from"] = "atm" if v.fixed_tracks is not None else tracker.name
            for key in ("points", "tracks", "vis", "seg", "past", "past_vis"):
                if getattr(v, key) is not None:
                    h.create_dataset(key, data=getattr(v, key), compression="gzip", compression_opts=4)
            if view == "third":  # episode-level extras: a new root key would be taken for a view by ATM
                h.create_dataset("proprio", data=np.asarray(ep.proprio, np.float32))
                h.create_dataset("success", data=np.asarray(ep.success, bool))
                if ep.robot_qpos is not None:
                    h.create_dataset("robot_qpos", data=np.asarray(ep.robot_qpos, np.float32))
                if ep.task_emb is not None:
                    h.create_dataset("task_emb", data=np.asarray(ep.task_emb, np.float32))
            image_dir.mkdir(parents=True, exist_ok=True)
            for t in range(T):  # the frames ATM's planner config (cache_image: false) reads from disk
                iio.imwrite(image_dir / f"{ATM_VIEWS[view]}_{t}.png", v.video[t])


def _views_of(root: h5py.Group, path: Path) -> dict[str, str]:
    """ATM view key -> our view name, found the way ATM finds them."""
    keys = sorted(k for k in root.keys() if k not in ATM_ROOT_KEYS)
    if len(keys) != 2:
        raise DatasetError(f"{path}: expected 2 camera views under root (besides {', '.join(ATM_ROOT_KEYS)}), "
                           f"found {keys}")
    named = {atm: ours for ours, atm in ATM_VIEWS.items()}
    if set(keys) == set(named):
        return {k: named[k] for k in keys}
    return dict(zip(keys, ("third", "wrist")))  # ATM sorts its views; the first is taken as the third-person one


def _per_step(fixed: np.ndarray, vis: np.ndarray, horizon: int):
    """Fixed tracks (T, N, 2) -> our per-step labels: points (T, N, 2), tracks (T, H + 1, N, 2), vis, past."""
    T = len(fixed)
    idx = np.minimum(np.arange(T)[:, None] + np.arange(horizon + 1)[None], T - 1)
    prev = np.maximum(np.arange(T) - 1, 0)
    return fixed, fixed[idx], vis[idx], fixed[prev], vis[prev]


def read_atm_episode(path: Path, task: str | None = None, max_points: int | None = None,
                     rng: np.random.Generator | None = None) -> EpisodeData:
    """One ATM-layout file as our episode: exact for files exported from ours, else labelled from its fixed tracks.
    `task` names the task of files that do not say (ATM's own); `max_points` keeps that many of each view's points
    (drawn with `rng`, visible-at-the-start first) for files with very many (ATM's LIBERO sets hold ~1,100)."""
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not a readable HDF5 file ({e})") from None
    with f:
        if "root" not in f:
            raise DatasetError(f"{path}: missing key 'root' (not an ATM-layout file)")
        root = f["root"]
        views = _views_of(root, path)
        a = root.attrs
        ours = "hinflow_schema" in a
        if not ours and task is None:
            raise HinflowError(f"{path}: an ATM file does not name its task: pass --task")
        name = str(a["task"]) if ours else task
        vdata = {}
        for atm_view, view in views.items():
            g = root[atm_view]
            for key in ("video", "tracks", "vis"):
                if key not in g:
                    raise DatasetError(f"{path}: missing key 'root/{atm_view}/{key}'")
            video = g["video"][()]
            if video.ndim != 5 or video.shape[0] != 1 or video.shape[2] != 3:
                raise DatasetError(f"{path}: 'root/{atm_view}/video' has shape {video.shape}, expected (1, T, 3, H, W)")
            video = video[0].transpose(0, 2, 3, 1)
            fixed, fixed_vis = g["tracks"][()][0].astype(np.float32), g["vis"][()][0].astype(bool)
            if fixed.shape[0] != len(video) or fixed_vis.shape != fixed.shape[:2]:
                raise DatasetError(f"{path}: 'root/{atm_view}/tracks' {fixed.shape} and vis {fixed_vis.shape} do not "
                                   f"match {len(video)} frames")
            if ours:
                h = g["hinflow"]
                opt = {k: h[k][()] if k in h else None for k in ("seg", "past", "past_vis")}
                from_atm = h.attrs.get("tracks_from") == "atm"
                vdata[view] = ViewData(video=video, points=h["points"][()], tracks=h["tracks"][()], vis=h["vis"][()],
                                       point_sets=int(h.attrs.get("point_sets", 1)),
                                       fixed_tracks=fixed if from_atm else None,
                                       fixed_vis=fixed_vis if from_atm else None, **opt)
            else:
                if max_points is not None and fixed.shape[1] > max_points:
                    r = (rng or np.random.default_rng(0)).random(fixed.shape[1]) - fixed_vis[0]  # visible first
                    keep = np.sort(np.argsort(r)[:max_points])
                    fixed, fixed_vis = fixed[:, keep], fixed_vis[:, keep]
                points, tracks, vis, past, past_vis = _per_step(fixed, fixed_vis, FLOW_HORIZON)
                vdata[view] = ViewData(video=video, points=points, tracks=tracks, vis=vis, past=past,
                                       past_vis=past_vis, fixed_tracks=fixed, fixed_vis=fixed_vis)
        T = len(next(iter(vdata.values())).video)
        actions = root["actions"][()].astype(np.float32)
        actions = actions[0] if actions.ndim == 3 else actions
        if ours:
            h = root[ATM_VIEWS["third"]]["hinflow"]
            return EpisodeData(
                task=name, env_id=str(a["env_id"]), kind=str(a["kind"]), seed=int(a["seed"]), proprio=h["proprio"][()],
                success=h["success"][()], views=vdata, actions=actions if a["actions_recorded"] else None,
                task_id=int(a["task_id"]), task_emb=h["task_emb"][()] if "task_emb" in h else None,
                point_groups=json.loads(a["point_groups"]), body_names=json.loads(a["body_names"]),
                flow_horizon=int(a["flow_horizon"]), recorded_image_size=int(a["image_size"]),
                success_recorded=bool(a["success_recorded"]),
                robot_qpos=h["robot_qpos"][()] if "robot_qpos" in h else None)
        es = root["extra_states"] if "extra_states" in root else {}
        keys = ["proprio"] if "proprio" in es else sorted(es.keys())
        proprio = (np.concatenate([np.asarray(es[k][()], np.float32).reshape(T, -1) for k in keys], 1) if keys
                   else np.zeros((T, 1), np.float32))
        registered = name in TASKS
        return EpisodeData(
            task=name, kind="demos", seed=-1, proprio=proprio, success=np.zeros(T, bool), success_recorded=False,
            views=vdata, actions=actions, task_id=task_index(name) if registered else 0,
            task_emb=task_embedding(name) if registered else np.zeros(len(TASKS), np.float32),
            flow_horizon=FLOW_HORIZON)


def atm_files(src: Path) -> list[Path]:
    """An ATM task folder's episode files, in ATM's (natural) order: demo_2 before demo_10."""
    src = Path(src)
    if not src.is_dir():
        raise DatasetError(f"{src}: no such folder")
    files = [p for p in src.glob("*.hdf5")]
    if not files:
        raise DatasetError(f"{src}: no *.hdf5 files (an ATM task folder holds demo_<i>.hdf5)")

    def natural(p: Path):
        return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.name)]

    return sorted(files, key=natural)


def import_atm(src: Path, out: Path, task: str | None = None, kind: str | None = None, max_points: int | None = None,
               seed: int = 0, progress: bool = True) -> dict:
    """An ATM task folder -> our episode folder `out` (new). `kind` (videos|demos) overrides what ATM files do
    not say: their actions make them demos, unless `videos` is asked (the actions are then dropped)."""
    src, out = Path(src), Path(out)
    files = atm_files(src)
    check_new_folder(out)
    rng = np.random.default_rng(seed)
    episodes = [read_atm_episode(p, task, max_points, rng) for p in tqdm(files, desc="read atm", disable=not progress)]
    if kind == "videos":
        for ep in episodes:
            ep.actions, ep.kind = None, "videos"
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        for i, ep in enumerate(episodes):
            write_episode(tmp / f"episode_{i:05d}.h5", ep)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"out": str(out), "episodes": len(episodes), "kind": episodes[0].kind,
            "steps": sum(e.num_steps for e in episodes)}
