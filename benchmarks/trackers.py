"""Video trackers against the simulator's ground truth, on recorded episodes (no simulator needed).

Each stored episode carries ground-truth flow labels: query points sampled at every step and their next 16
positions and visibility. A video tracker gets the same video and query points; we score its positions (mean
pixel error and share within 4 px, over positions the ground truth calls visible, at steps 4/8/16) and its
visibility (agreement with the ground truth over all positions), and time it (video frames labelled per second,
every step queried as in collection).
Usage: python benchmarks/trackers.py [--data runs/data/place-sphere/videos] [--episodes 10]
       -> benchmarks/results/trackers.json
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from _common import write


def score(tracks, vis, gt_tracks, gt_vis, size: int) -> dict:
    err = np.linalg.norm(tracks - gt_tracks, axis=-1) * size  # (T, H+1, N) pixels
    out = {}
    for k in (4, 8, 16):
        m = gt_vis[:, k]
        out[f"px_err_at_{k}"] = float(err[:, k][m].mean())
        out[f"within_4px_at_{k}"] = float((err[:, k][m] < 4).mean())
        both = m & vis[:, k]  # where the tracker, too, says it sees the point
        out[f"px_err_marked_visible_at_{k}"] = float(err[:, k][both].mean()) if both.any() else None
    g, m = gt_vis[:, 1:], vis[:, 1:]
    out["visible_recall"] = float((g & m).sum() / max(g.sum(), 1))  # of the positions the ground truth sees
    out["visible_precision"] = float((g & m).sum() / max(m.sum(), 1))
    out["visibility_accuracy"] = float((m == g).mean())
    out["gt_visible_share"] = float(g.mean())
    return out


def main() -> None:
    from hinflow.data.hdf5 import episode_files, read_episode
    from hinflow.errors import HinflowError
    from hinflow.tracking import Clip, make_tracker

    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=Path("runs/data/place-sphere/videos"))
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--trackers", nargs="*", default=["lk", "cotracker"])
    p.add_argument("--cotracker-checkpoint", type=Path, default=None)
    args = p.parse_args()
    from hinflow.tracking.lk import LucasKanadeTracker

    # the LK settings measured beside the default: dropping a point for good at its first failed check (the
    # earlier rule), and keeping lost points but letting them be seen again without comparing their look
    variants = {"lk_drop_lost": dict(win_size=15, keep_lost=False), "lk_relock_unchecked": dict(relock_patch_diff=np.inf)}
    files = episode_files(args.data)[-args.episodes:]  # the last episodes: held out from planner training
    results = {}
    for name in [*args.trackers, *(variants if "lk" in args.trackers else ())]:
        try:
            tracker = LucasKanadeTracker(**variants[name]) if name in variants else make_tracker(name, args.cotracker_checkpoint)
        except HinflowError as e:
            results[name] = {"available": False, "reason": str(e)}
            continue
        per_view: dict[str, list] = {}
        frames, seconds = 0, 0.0
        for f in files:
            ep = read_episode(f)
            for view, v in ep.views.items():
                size = v.video.shape[1]
                T, K = v.tracks.shape[:2]
                t = time.perf_counter()
                tracks, vis = tracker.track(Clip(rgb=v.video), np.arange(T), v.points * size, K - 1)
                seconds += time.perf_counter() - t
                frames += T
                per_view.setdefault(view, []).append(score(tracks / size, vis, v.tracks, v.vis, size))
        results[name] = {"available": True, "frames_per_s": frames / seconds,
                         "settings": {k: v if not isinstance(v, float) or np.isfinite(v) else "inf"
                                      for k, v in vars(tracker).items()} if name.startswith("lk") else None,
                         **{view: {k: float(np.mean([s[k] for s in rows])) for k in rows[0]} for view, rows in per_view.items()}}
    write("trackers", {"data": str(args.data), "episodes": len(files),
                       "note": "mean over episodes; pixel errors at the video's resolution (128 px), over positions the "
                               "ground truth marks visible (px_err_marked_visible: those the tracker marks visible too); "
                               "visible_recall: share of the ground-truth-visible positions (steps 1-16) the tracker "
                               "marks visible; frames_per_s counts video frames labelled at every step, both views",
                       **results})


if __name__ == "__main__":
    main()
