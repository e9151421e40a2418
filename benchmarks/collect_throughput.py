"""Video collection speed with 1 and more expert processes (`hinflow collect --workers N`).

Collects the same `--episodes` videos once per worker count into a temporary folder and times each run (env
construction and process start-up included, as a user would see it).
Usage: python benchmarks/collect_throughput.py [--task maniskill/place-sphere] [--episodes 30] [--workers 1 2]
       -> benchmarks/results/collect_throughput.json
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import write


def main() -> None:
    from hinflow.data.collect import collect

    p = argparse.ArgumentParser()
    p.add_argument("--task", default="maniskill/place-sphere")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = p.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.workers:
            t = time.perf_counter()
            m = collect(args.task, args.episodes, "videos", Path(tmp) / f"w{w}", workers=w, progress=False)
            wall = time.perf_counter() - t
            rows[str(w)] = {"wall_s": wall, "episodes_per_min": 60 * args.episodes / wall, "attempts": m["attempts"]}
            print(w, rows[str(w)])
    base = rows[str(args.workers[0])]["wall_s"]
    write("collect_throughput", {"task": args.task, "episodes": args.episodes, "by_workers": rows,
                                 "speedup_vs_first": {w: base / r["wall_s"] for w, r in rows.items()}})


if __name__ == "__main__":
    main()
