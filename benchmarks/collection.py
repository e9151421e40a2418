"""Wall time of collecting a task's video set as `hinflow run` does (the randomised expert, failures not kept).

Times `hinflow.data.collect.collect` from env start-up to the last file, and keeps the set in --out (it is the
task's planner data). Resuming a partial set is refused: the time would not be the whole collection's.
Usage: python benchmarks/collection.py --task maniskill/place-sphere [--episodes 300] [--workers 2]
           [--out runs/data/place-sphere/videos]   -> benchmarks/results/collection_<task>.json
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import write


def main() -> None:
    from hinflow.data.collect import collect
    from hinflow.tasks import get_task

    p = argparse.ArgumentParser()
    p.add_argument("--task", default="maniskill/place-sphere")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=None, help="default: runs/data/<task>/videos")
    args = p.parse_args()
    spec = get_task(args.task)
    short = spec.name.split("/")[-1]
    out = args.out or Path("runs/data") / short / "videos"
    if out.exists() and any(out.iterdir()):
        raise SystemExit(f"{out} is not empty: a timed collection starts from nothing")
    t = time.perf_counter()
    m = collect(spec.name, args.episodes, "videos", out, workers=args.workers)
    wall = time.perf_counter() - t
    size = sum(f.stat().st_size for f in out.glob("*.h5"))
    write(f"collection_{short}", {"task": spec.name, "env_id": spec.env_id, "episodes": args.episodes,
                                  "workers": args.workers, "out": str(out), "attempts": m["attempts"],
                                  "expert_success_rate": m["expert_success_rate"], "wall_s": wall,
                                  "s_per_episode": wall / args.episodes, "GiB_on_disk": size / 2**30})


if __name__ == "__main__":
    main()
