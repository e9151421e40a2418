"""What an online run's rollouts did, read from its episode files (no simulator needed): HinFlow's relabelled
buffer (<run>/buffer/) or Online VPT's rollouts (<run>/rollouts/).

Per run: episodes, how often the policy commanded a closed gripper (action[-1] < 0; overall, in the first and
in the last 10 episodes), the lowest TCP height reached, and in how many episodes the target's (second point
group's) points moved more than 5 px within 16 steps (None for rollouts that track no points: Online VPT's).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hinflow.data.hdf5 import read_episode
from hinflow.diagnose.output import check_out, write_result
from hinflow.errors import HinflowError
from hinflow.options import MaybePath
from hinflow.tasks import TASKS, recorded_task


@dataclass
class RolloutStatsConfig:
    runs: tuple[Path, ...]  # online run folders (holding buffer/ or rollouts/), or their parents (online/...)
    out: MaybePath = None  # JSON file to write (default: print only)


def rollout_files(run: Path) -> list[Path]:
    """An online run's episodes in order: <run>/buffer/ (HinFlow) or <run>/rollouts/ (Online VPT), or the same
    under <run>/online/ given the run's parent."""
    buf = next((b for b in (run / d for d in ("buffer", "rollouts", "online/buffer", "online/rollouts"))
                if b.is_dir()), None)
    return sorted(buf.glob("rollout_*.h5")) if buf else []


def buffer_files(run: Path) -> list[Path]:
    files = rollout_files(run)
    if not files:
        raise HinflowError(f"{run}: no buffer/rollout_*.h5 or rollouts/rollout_*.h5 (give an online run folder)")
    return files


def tcp_first(ep) -> bool:
    """Whether the episode's proprio starts with the TCP position (the ManiSkill tasks; LIBERO reads joints)."""
    name = recorded_task(ep.task, ep.env_id)
    return name in TASKS and TASKS[name].proprio[:1] == ("tcp_pose",)


def run_stats(run: Path) -> dict:
    closed, lowest, moved = [], [], 0
    files = buffer_files(run)
    tracked = True  # whether every episode tracks a target's points (Online VPT's rollouts track none)
    for f in files:
        ep = read_episode(f)
        v = ep.views["third"]
        counts = [c for _, c in ep.point_groups]
        tracked = tracked and len(counts) >= 2
        if tracked:
            target = slice(counts[0], counts[0] + counts[1])
            k = min(16, v.tracks.shape[1] - 1)
            d = np.linalg.norm(v.tracks[:, k, target] - v.tracks[:, 0, target], axis=-1) * 128
            ok = v.vis[:, k, target] & v.vis[:, 0, target]
            moved += bool((np.where(ok, d, 0) > 5).any())
        closed.append(float((ep.actions[:, -1] < 0).mean()))
        if tcp_first(ep):
            lowest.append(float(ep.proprio[:, 2].min()))
    return {"episodes": len(files), "closed_gripper_share": float(np.mean(closed)),
            "closed_gripper_share_first10": float(np.mean(closed[:10])),
            "closed_gripper_share_last10": float(np.mean(closed[-10:])),
            "lowest_tcp_z_median_m": float(np.median(lowest)) if lowest else None,  # None: proprio has no TCP pose
            "episodes_target_moved_5px": moved if tracked else None}


def rollout_stats(cfg: RolloutStatsConfig) -> dict:
    if not cfg.runs:
        raise HinflowError("give at least one run folder")
    check_out(cfg.out)
    return write_result(cfg.out, "rollout_stats", {"runs": {str(r): run_stats(r) for r in cfg.runs}})
