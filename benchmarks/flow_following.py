"""Does the policy get better at doing what the planner asks, over the online phase?

For every episode an online run stored in its buffer (what the policy did, relabelled in hindsight), re-ask the
frozen planner at every step t, from that step's frame and the relabelled query points, where the points should
be k steps later, and compare with where they went. Per episode, over visible positions at step k (pixels at
128 px), for the gripper's points on the third-person view and the wrist grid: the planner-vs-achieved error,
the zero-motion error (= how far the points went) and how far the planner asked them to go. HinFlow's online phase should shrink the
first number; if it does and success does not rise, the planner's requests, not the policy, are what fails.
Usage: python benchmarks/flow_following.py RUN_DIR [RUN_DIR ...] --planner P [--k 8] [--name flow_following]
       -> benchmarks/results/<name>.json
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from _common import write


def episode_following(ep, planner, k: int) -> dict:
    from hinflow.algos.actor import resize  # the actor's own resizing, so the planner sees what it saw acting

    out = {}
    for v, view in enumerate(("third", "wrist")):
        vd = ep.views[view]
        n = ep.point_groups[0][1] if view == "third" else vd.points.shape[1]  # gripper group / whole grid
        T = ep.num_steps - k  # steps whose k-th future position lies inside the episode
        size = planner.cfg.image_size
        img = torch.from_numpy(np.stack([resize(f, size) for f in vd.video[:T]]).transpose(0, 3, 1, 2).copy())
        with torch.no_grad():
            pred = planner.predict(img, torch.from_numpy(vd.points[:T]).float(), torch.full((T,), ep.task_id),
                                   torch.full((T,), v)).numpy()[:, k - 1, :n]  # (T, n, 2): position at t + k
        true, vis = vd.tracks[:T, k, :n], vd.vis[:T, k, :n]
        start = vd.tracks[:T, 0, :n]
        err = np.linalg.norm(pred - true, axis=-1)[vis] * 128
        zero = np.linalg.norm(start - true, axis=-1)[vis] * 128  # = how far the points really went
        asked = np.linalg.norm(pred - start, axis=-1)[vis] * 128
        out[view] = {"planner_vs_achieved_px": float(err.mean()), "zero_motion_px": float(zero.mean()),
                     "requested_px": float(asked.mean())}
    return out


def main() -> None:
    from hinflow.data.hdf5 import episode_files, read_episode
    from hinflow.planner.train import load_planner

    p = argparse.ArgumentParser()
    p.add_argument("runs", type=Path, nargs="+", help="online run folders (with buffer/), or episode folders "
                                                        "(e.g. expert videos, for reference)")
    p.add_argument("--max-episodes", type=int, default=20, help="of an episode folder")
    p.add_argument("--planner", type=Path, required=True)
    p.add_argument("--k", type=int, default=8)
    p.add_argument("--window", type=int, default=10, help="episodes averaged at the start and at the end")
    p.add_argument("--name", default="flow_following")
    args = p.parse_args()
    torch.set_num_threads(1)
    planner = load_planner(args.planner).eval()
    res = {}
    for run in args.runs:
        buf = next((b for b in (run / "buffer", run / "online" / "buffer") if b.is_dir()), None)
        files = sorted(buf.glob("rollout_*.h5")) if buf else episode_files(run)[: args.max_episodes]
        if not files:
            raise SystemExit(f"{run}: no buffer/rollout_*.h5 and no episode files")
        rows = [episode_following(read_episode(f), planner, args.k) for f in files]
        w = args.window

        def mean(sel, view, key):
            return float(np.mean([r[view][key] for r in sel]))

        res[str(run)] = {"episodes": len(rows), **{
            f"{part}_{view}": {key: mean(sel, view, key) for key in ("planner_vs_achieved_px", "zero_motion_px", "requested_px")}
            for part, sel in (("first", rows[:w]), ("last", rows[-w:])) for view in ("third", "wrist")},
            "per_episode": rows}
        print(run, {k: v for k, v in res[str(run)].items() if k.startswith(("first", "last"))})
    write(args.name, {"planner": str(args.planner), "k": args.k, "window": args.window, **res,
                      "note": "pixels at 128 px; third = the gripper's points, wrist = the 32-point grid; the buffer "
                              "holds the online episodes in order (rollout_00000 is the first)"})


if __name__ == "__main__":
    main()
