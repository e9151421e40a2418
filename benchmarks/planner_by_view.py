"""A trained planner's held-out accuracy per camera, beside zero motion and constant velocity (hinflow.planner.evaluate),
over all plans and over plans from each video's first frames: on the held-out split `hinflow train-planner` made of
the same video folder (same seed and fraction).

  python benchmarks/planner_by_view.py --planner models/planners/place-sphere --videos runs/data/place-sphere/videos \
      [--val-fraction 0.1] [--seed 0] [--name place-sphere]   # -> benchmarks/results/planner_by_view.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from _common import RESULTS, save_json, stamp

from hinflow.data.datasets import PlannerDataset, load_episodes
from hinflow.data.hdf5 import episode_files
from hinflow.planner.checkpoint import load_planner
from hinflow.planner.evaluate import evaluate_planner
from hinflow.planner.folder import WEIGHTS_FILE, is_planner_folder, sha256
from hinflow.train.planner import split_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--planner", required=True)
    ap.add_argument("--videos", required=True)
    ap.add_argument("--val-fraction", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", required=True)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    planner = load_planner(args.planner)
    weights = Path(args.planner) / WEIGHTS_FILE if is_planner_folder(args.planner) else Path(args.planner)
    _, val = split_episodes(episode_files(args.videos), args.val_fraction, args.seed)
    ds = PlannerDataset(load_episodes(val, planner.cfg.image_size), frames=planner.cfg.frames)
    result = evaluate_planner(planner, ds)
    path = RESULTS / "planner_by_view.json"
    table = json.loads(path.read_text()) if path.exists() else {"planners": {}}
    table["planners"][args.name] = {**stamp(), "planner_path": args.planner, "sha256": sha256(weights),
                                    "videos": args.videos, "val_episodes": len(val), **result}
    save_json(path, table)
    for view, refs in result["by_view"].items():
        print(view, {k: [round(v[f"px_err_at_{s}"], 2) for s in (4, 8, 16)] for k, v in refs.items()})
    for view, refs in ((v, r) for v, r in result["first_steps"].items() if isinstance(r, dict)):
        print(f"{view}, plans from the first {result['first_steps']['frames']} frames",
              {k: [round(v[f"px_err_at_{s}"], 2) for s in (4, 8, 16)] for k, v in refs.items()})


if __name__ == "__main__":
    main()
