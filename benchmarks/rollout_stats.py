"""What the online rollouts did, read from a run's relabelled buffer files (no simulator needed).

Per run: episodes, how often the policy commanded a closed gripper (action[-1] < 0; overall, first and last 10
episodes), the lowest TCP height reached, and in how many episodes the target's (second group's) points moved
by more than 5 px within 16 steps. Usage:
  python benchmarks/rollout_stats.py runs/online/place-sphere/hinflow_seed0 [...]  -> benchmarks/results/rollout_stats.json
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from _common import write


def stats(run: Path) -> dict:
    from hinflow.data.hdf5 import read_episode

    files = sorted((run / "buffer").glob("*.h5"))
    closed, lowest, moved = [], [], 0
    for f in files:
        ep = read_episode(f)
        v = ep.views["third"]
        counts = [c for _, c in ep.point_groups]
        target = slice(counts[0], counts[0] + counts[1])
        d = np.linalg.norm(v.tracks[:, 16, target] - v.tracks[:, 0, target], axis=-1) * 128
        ok = v.vis[:, 16, target] & v.vis[:, 0, target]
        moved += bool((np.where(ok, d, 0) > 5).any())
        closed.append(float((ep.actions[:, -1] < 0).mean()))
        lowest.append(float(ep.proprio[:, 2].min()))
    return {"episodes": len(files), "closed_gripper_share": float(np.mean(closed)),
            "closed_gripper_share_first10": float(np.mean(closed[:10])), "closed_gripper_share_last10": float(np.mean(closed[-10:])),
            "lowest_tcp_z_median_m": float(np.median(lowest)), "episodes_target_moved_5px": moved}


def main() -> None:
    runs = [Path(a) for a in sys.argv[1:]]
    write("rollout_stats", {str(r): stats(r) for r in runs})


if __name__ == "__main__":
    main()
