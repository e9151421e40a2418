"""Scripted-expert success over fixed seeds, with both cameras rendered (the cost collection pays).

Success = the task's success flag at any step of the episode (the expert then holds still).
Usage: python benchmarks/experts.py [--episodes 50] [--tasks ...]   -> benchmarks/results/experts.json
Measuring a subset of tasks replaces only their entries; each entry names the git revision and command it came from.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import RESULTS, command, git_rev, write


def bench(task: str, episodes: int, diverse: bool) -> dict:
    from hinflow.data.collect import SETTLE_STEPS
    from hinflow.envs import make_env
    from hinflow.experts import expert_episode

    env = make_env(task)
    ok, steps, lengths, t0 = [], 0, [], time.perf_counter()
    for seed in range(episodes):
        ep = expert_episode(env, seed, settle=SETTLE_STEPS, diverse=diverse)
        ok.append(ep.succeeded)
        steps += len(ep)
        if ep.succeeded:
            lengths.append(int(np.argmax(ep.success)) + 1)
    wall = time.perf_counter() - t0
    env.close()
    return {"success_rate": float(np.mean(ok)), "episodes": episodes, "seeds": f"0..{episodes - 1}",
            "failed_seeds": [i for i, s in enumerate(ok) if not s], "steps_per_s": steps / wall,
            "mean_steps_to_success": float(np.mean(lengths)) if lengths else None, "diverse": diverse}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--tasks", nargs="*", default=["maniskill/place-sphere", "maniskill/pull-cube-tool", "maniskill/poke-cube"])
    p.add_argument("--diverse", action="store_true", help="the randomised expert used for video collection")
    args = p.parse_args()
    name = "experts" + ("_diverse" if args.diverse else "")
    old = RESULTS / f"{name}.json"
    kept = {}
    if old.exists():
        prev = json.loads(old.read_text())
        for task, entry in prev.items():
            if isinstance(entry, dict) and "success_rate" in entry and task not in args.tasks:
                kept[task] = {"git": prev.get("git"), "date": prev.get("date"), "command": prev.get("command"), **entry}
    stamp = {"git": git_rev(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "command": command()}
    write(name, {**kept, **{t: {**stamp, **bench(t, args.episodes, args.diverse)} for t in args.tasks}})


if __name__ == "__main__":
    main()
