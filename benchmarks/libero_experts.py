"""The LIBERO scripted experts' success where their episodes start: the shipped init states 0-49 (the evaluation
protocol) and the BDDL's random placements that collection starts from (videos: the randomised expert from seed
1,000,000 on; demos: the plain expert from 2,000,000), with the stop rule and expert settings collection uses.

Experts and success read the simulator only, so nothing is rendered (LiberoEnv.render_only({})): the episodes
are the ones collection would run, at physics speed. Success = the task's success flag at any step.
Usage: python benchmarks/libero_experts.py [--episodes 50] [--tasks ...] [--sets init videos demos]
-> benchmarks/results/libero_experts.json (measuring some tasks or sets replaces only their entries)
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
from filelock import FileLock

from _common import RESULTS, save_json, stamp

TASKS = ["libero/place-butter", "libero/place-book", "libero/hide-chocolate", "libero/close-microwave"]
# name -> (first seed, the randomised expert?) ; seeds below 50 are LIBERO's init states, others random placements
SETS = {"init": (0, False), "videos": (1_000_000, True), "demos": (2_000_000, False)}


def run_set(env, task: str, first_seed: int, diverse: bool, episodes: int) -> dict:
    from hinflow.data.collect import SETTLE_STEPS
    from hinflow.experts import expert_episode

    ok, steps, to_success, t0 = [], 0, [], time.perf_counter()
    seeds = range(first_seed, first_seed + episodes)
    for seed in seeds:  # as collection's attempts: the expert draws from a generator seeded by the episode's seed
        ep = expert_episode(env, seed, settle=SETTLE_STEPS, diverse=diverse, fixed_timing=True)
        ok.append(ep.succeeded)
        steps += len(ep)
        if ep.succeeded:
            to_success.append(int(np.argmax(ep.success)) + 1)
    wall = time.perf_counter() - t0
    return {"success_rate": float(np.mean(ok)), "episodes": episodes, "seeds": f"{seeds[0]}..{seeds[-1]}",
            "diverse": diverse, "failed_seeds": [s for s, y in zip(seeds, ok) if not y],
            "mean_steps_to_success": float(np.mean(to_success)) if to_success else None,
            "horizon": env.spec_.horizon, "steps_per_s_unrendered": steps / wall, "wall_s": wall}


def main() -> None:
    from hinflow.data.collect import SETTLE_STEPS
    from hinflow.envs import make_env

    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--tasks", nargs="*", default=TASKS)
    p.add_argument("--sets", nargs="*", default=list(SETS), choices=list(SETS))
    args = p.parse_args()
    path = RESULTS / "libero_experts.json"
    measured: dict = {}
    for task in args.tasks:
        env = make_env(task)
        env.render_only({})
        for name in args.sets:
            first, diverse = SETS[name]
            row = run_set(env, task, first, diverse, args.episodes)
            measured.setdefault(task, {})[name] = {**stamp(), **row}
            print(task, name, f"{row['success_rate']:.0%}", "failed:", row["failed_seeds"], flush=True)
        env.close()
    # Two processes may measure different tasks side by side: merge into the file as it is now, one at a time.
    with FileLock(str(path) + ".lock"):
        per_task = json.loads(path.read_text())["per_task"] if path.exists() else {}
        for task, sets in measured.items():
            per_task.setdefault(task, {}).update(sets)
        save_json(path, {"note": f"success of the scripted experts with collection's settings (fixed timing; episodes "
                                 f"end {SETTLE_STEPS} steps after the expert is done, or at the horizon); init = LIBERO's init "
                                 "states, videos/demos = the BDDL's random placements from collection's first seeds",
                         "per_task": per_task})
    print("wrote", path)


if __name__ == "__main__":
    main()
