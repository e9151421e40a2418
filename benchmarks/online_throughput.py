"""Where the online loop's time goes: env steps/s inside HinFlow's loop vs raw stepping, and the share of
acting (policy + planner + env), hindsight relabelling, and policy updates; with --env-workers 0 1, the same
short run in-process and with one env worker process (`hinflow online --env-workers 1`), and the speed-up.
With workers, "act_and_env" is the time the learner waits for an episode.

Usage: python benchmarks/online_throughput.py --policy P --planner Q --demos D [--env-steps 1500] [--utd 0.5]
       [--env-workers 0 1] -> benchmarks/results/online_throughput.json
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from _common import RESULTS, write


def main() -> None:
    from hinflow.train.online import OnlineConfig, online

    p = argparse.ArgumentParser()
    p.add_argument("--policy", type=Path)
    p.add_argument("--planner", type=Path)
    p.add_argument("--demos", type=Path)
    p.add_argument("--summary", type=Path, help="read the timing of a finished `hinflow online` run instead")
    p.add_argument("--env-steps", type=int, default=1500)
    p.add_argument("--utd", type=float, default=0.5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--env-workers", type=int, nargs="+", default=[0])
    args = p.parse_args()
    if args.summary:
        s = json.loads(args.summary.read_text())
        runs = {0: (s, sum(s["timing"].values()))}
        args.utd = s["updates"] / s["env_steps"]
    else:
        runs = {}
        for n in args.env_workers:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                s = online(OnlineConfig(policy=args.policy, planner=args.planner, demos=args.demos,
                                        out=Path(d) / "run", env_steps=args.env_steps, utd=args.utd, eval_every=10**9,
                                        eval_episodes=1, threads=args.threads, env_workers=n, progress=False))
                runs[n] = (s, time.perf_counter() - t0)
    from hinflow.policy.checkpoint import load_policy

    task = load_policy(args.policy)[1]["task"]
    raw = json.loads((RESULTS / "env_throughput.json").read_text())["per_task"].get(task, {}).get("raw_steps_per_s")
    by = {str(n): _row(s, wall) for n, (s, wall) in runs.items()}
    out = {"task": task, "utd": args.utd, "threads": args.threads, "raw_env_steps_per_s": raw,
           "source": str(args.summary) if args.summary else "fresh runs", **by[str(min(runs))]}
    if len(runs) > 1:
        out["by_env_workers"] = by
        rate = {n: r["online_env_steps_per_s"] for n, r in by.items()}
        out["speedup_vs_in_process"] = {n: rate[n] / rate["0"] for n in rate if n != "0"} if "0" in rate else None
    write("online_throughput", out)


def _row(s: dict, wall: float) -> dict:
    t = s["timing"]
    loop = t["act_env_s"] + t["relabel_s"] + t["update_s"]
    return {
        "env_steps": s["env_steps"], "updates": s["updates"], "wall_s": wall,
        "online_env_steps_per_s": s["env_steps"] / loop,
        "acting_env_steps_per_s": s["env_steps"] / t["act_env_s"],
        "share": {"act_and_env": t["act_env_s"] / loop, "relabel": t["relabel_s"] / loop, "update": t["update_s"] / loop},
        "s_per_update": t["update_s"] / max(s["updates"], 1),
        "relabel_ms_per_step": 1000 * t["relabel_s"] / s["env_steps"],
        "timing_s": t,
    }


if __name__ == "__main__":
    main()
