"""Does the policy get better at doing what the planner asks over an online run?

For every episode a run stored in its buffer (what the policy did, relabelled in hindsight), the frozen planner
is asked again at every step t, from that step's frame and the relabelled query points, where the points should
be k steps later, and compared with where they went. Per episode, over visible positions at step k (pixels at
128 px), for the gripper's points on the third-person view and the wrist grid: the planner-vs-achieved error,
the zero-motion error (how far the points went) and how far the planner asked them to go. The online phase
should shrink the first number; if it does and success does not rise, the planner's requests are what fails.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hinflow.data.datasets import resize
from hinflow.data.datasets import stack_frames
from hinflow.data.hdf5 import episode_files, read_episode
from hinflow.diagnose.output import check_out, write_result
from hinflow.diagnose.rollout_stats import rollout_files
from hinflow.errors import HinflowError
from hinflow.options import MaybePath
from hinflow.planner.checkpoint import load_planner

KEYS = ("planner_vs_achieved_px", "zero_motion_px", "requested_px")


@dataclass
class FlowFollowingConfig:
    runs: tuple[Path, ...]  # online run folders (holding buffer/), or episode folders (e.g. expert videos)
    planner: Path  # the planner the run acted on
    k: int = 8  # the future step compared (1..the planner's horizon)
    window: int = 10  # episodes averaged at the start and at the end of each run
    max_episodes: int = 20  # of an episode folder
    out: MaybePath = None  # JSON file to write (default: print only)


def episode_following(ep, planner, k: int) -> dict:
    out = {}
    for v, view in enumerate(("third", "wrist")):
        vd = ep.views[view]
        n = ep.point_groups[0][1] if view == "third" else vd.points.shape[1]  # gripper group / whole grid
        T = ep.num_steps - k  # steps whose k-th future position lies inside the episode
        if T < 1:
            continue
        size = planner.cfg.image_size
        frames = np.stack([resize(f, size) for f in vd.video[:T]]).transpose(0, 3, 1, 2)
        img = torch.from_numpy(stack_frames(frames, planner.cfg.frames).copy())
        with torch.no_grad():
            pred = planner.predict(img, torch.from_numpy(vd.points[:T]).float(), torch.full((T,), ep.task_id),
                                   torch.full((T,), v)).numpy()[:, k - 1, :n]  # (T, n, 2): position at t + k
        true, vis, start = vd.tracks[:T, k, :n], vd.vis[:T, k, :n], vd.tracks[:T, 0, :n]
        if not vis.any():
            continue
        out[view] = {"planner_vs_achieved_px": float(np.linalg.norm(pred - true, axis=-1)[vis].mean() * 128),
                     "zero_motion_px": float(np.linalg.norm(start - true, axis=-1)[vis].mean() * 128),
                     "requested_px": float(np.linalg.norm(pred - start, axis=-1)[vis].mean() * 128)}
    return out


def episode_list(run: Path, max_episodes: int) -> list[Path]:
    files = rollout_files(run) or (episode_files(run)[:max_episodes] if run.is_dir() else [])
    if not files:
        raise HinflowError(f"{run}: no buffer/rollout_*.h5 and no episode files")
    return files


def flow_following(cfg: FlowFollowingConfig) -> dict:
    if not cfg.runs:
        raise HinflowError("give at least one run or episode folder")
    if cfg.window < 1 or cfg.max_episodes < 1:
        raise HinflowError("--window and --max-episodes must be at least 1")
    check_out(cfg.out)
    planner = load_planner(cfg.planner).eval()
    if not 1 <= cfg.k <= planner.cfg.horizon:
        raise HinflowError(f"--k must be within 1..{planner.cfg.horizon} (the planner's horizon)")
    res = {}
    for run in cfg.runs:
        rows = [episode_following(read_episode(f), planner, cfg.k) for f in episode_list(run, cfg.max_episodes)]
        w = cfg.window

        def mean(sel, view, key):
            vals = [r[view][key] for r in sel if view in r]
            return float(np.mean(vals)) if vals else None

        res[str(run)] = {"episodes": len(rows), **{
            f"{part}_{view}": {key: mean(sel, view, key) for key in KEYS}
            for part, sel in (("first", rows[:w]), ("last", rows[-w:])) for view in ("third", "wrist")},
            "per_episode": rows}
    return write_result(cfg.out, "flow_following", {"planner": str(cfg.planner), "k": cfg.k, "window": cfg.window,
                                                     "runs": res})
