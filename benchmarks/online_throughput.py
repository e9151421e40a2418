"""Where the online loop's time goes: env steps/s inside HinFlow's loop vs raw stepping, and the share of
acting (policy + planner + env), hindsight relabelling, and policy updates.

Usage: python benchmarks/online_throughput.py --policy P --planner Q --demos D [--env-steps 1500] [--utd 0.5]
       -> benchmarks/results/online_throughput.json
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from _common import RESULTS, write


def main() -> None:
    from hinflow.algos.hinflow import OnlineConfig, online

    p = argparse.ArgumentParser()
    p.add_argument("--policy", type=Path)
    p.add_argument("--planner", type=Path)
    p.add_argument("--demos", type=Path)
    p.add_argument("--summary", type=Path, help="read the timing of a finished `hinflow online` run instead")
    p.add_argument("--env-steps", type=int, default=1500)
    p.add_argument("--utd", type=float, default=0.5)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    if args.summary:
        s = json.loads(args.summary.read_text())
        wall = sum(s["timing"].values())
        args.utd = s["updates"] / s["env_steps"]
    else:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            s = online(OnlineConfig(policy=args.policy, planner=args.planner, demos=args.demos, out=Path(d) / "run",
                                    env_steps=args.env_steps, utd=args.utd, eval_every=10**9, eval_episodes=1,
                                    threads=args.threads, progress=False))
            wall = time.perf_counter() - t0
    t = s["timing"]
    loop = t["act_env_s"] + t["relabel_s"] + t["update_s"]
    raw = json.loads((RESULTS / "env_throughput.json").read_text())["per_task"]["maniskill/place-sphere"]["raw_steps_per_s"]
    write("online_throughput", {
        "task": "maniskill/place-sphere", "env_steps": s["env_steps"], "updates": s["updates"], "utd": args.utd,
        "threads": args.threads, "wall_s": wall, "source": str(args.summary) if args.summary else "fresh run",
        "online_env_steps_per_s": s["env_steps"] / loop,
        "acting_env_steps_per_s": s["env_steps"] / t["act_env_s"],
        "raw_env_steps_per_s": raw,
        "share": {"act_and_env": t["act_env_s"] / loop, "relabel": t["relabel_s"] / loop, "update": t["update_s"] / loop},
        "s_per_update": t["update_s"] / max(s["updates"], 1),
        "relabel_ms_per_step": 1000 * t["relabel_s"] / s["env_steps"],
        "timing_s": t,
    })


if __name__ == "__main__":
    main()
