"""The planner table: held-out accuracy and gripper-event metrics of trained planners, beside zero motion and
constant velocity, per task.

Reads finished `hinflow train-planner` folders (their planner_eval.json: held-out errors at 4/8/16 steps, training
wall time, s/update) and adds the gripper-event metrics on N held-out simulated expert episodes
(hinflow.planner.events), with the expert's fixed timing (as videos are collected by default) and/or random.
Usage: python benchmarks/planner_eval.py --task maniskill/place-sphere \
           --planner cpu=runs/planners/place-sphere/cpu --planner small=runs/planners/place-sphere/small \
           [--events 30] [--event-timing fixed random]
       -> benchmarks/results/planner_eval.json (other tasks' entries and other planners of the task are kept)
"""
from __future__ import annotations

import argparse
import fcntl
import json
import time
from pathlib import Path

import torch

from _common import RESULTS, command, git_rev, machine, write

HORIZONS = (4, 8, 16)
REFERENCES = ("zero_motion", "constant_velocity")


def targets(entry: dict) -> dict:
    """The targets for one planner entry: it beats both references at every horizon (held-out videos), and its
    release discrimination is at least 0.8 (per timing of the held-out expert episodes)."""
    ev = entry["eval"]
    beats = all(ev["planner"][f"px_err_at_{s}"] < ev[r][f"px_err_at_{s}"] for s in HORIZONS for r in REFERENCES)
    rel = {t: e["discrimination_by_kind"]["release"] for t, e in entry.get("events", {}).items() if e.get("events")}
    return {"beats_references_at_every_horizon": beats, "release_discrimination": rel,
            # a task whose expert never releases (PokeCube, PullCubeTool hold their tool) has no release to score
            "release_discrimination_at_least_0.8": {t: r >= 0.8 for t, r in rel.items() if r is not None}}


def main() -> None:
    from hinflow.planner.checkpoint import load_planner
    from hinflow.planner.events import evaluate_events

    p = argparse.ArgumentParser()
    p.add_argument("--task", required=True)
    p.add_argument("--planner", action="append", required=True, metavar="NAME=DIR",
                   help="a finished train-planner output folder, under a name for the table")
    p.add_argument("--events", type=int, default=0, help="held-out episodes for the gripper-event metrics")
    p.add_argument("--event-timing", nargs="+", default=["fixed"], choices=["fixed", "random"],
                   help="the held-out expert's timing: fixed (as videos are collected by default) or random")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the planner's predictions")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    path = RESULTS / "planner_eval.json"
    entries = {}
    for spec in args.planner:
        name, _, folder = spec.partition("=")
        res = json.loads((Path(folder) / "planner_eval.json").read_text())
        cfg = json.loads((Path(folder) / "config.json").read_text())
        entry = {"command": command(), "git": git_rev(), "folder": folder, "data": cfg["data"],
                 "model": cfg["model"], "batch_size": cfg["batch_size"],
                 **{k: res.get(k) for k in ("steps", "train_s", "s_per_update", "data_wait_s", "device", "precision",
                                            "threads", "train_episodes", "val_episodes", "sized")},
                 "cpu": machine()["cpu"],  # the CPU this evaluation ran on
                 "eval": res["eval"]}
        if args.events:
            planner = load_planner(res["checkpoint"])
            entry["events"] = {}
            for timing in args.event_timing:
                t0 = time.perf_counter()
                ev = evaluate_events(planner, args.task, args.events, fixed_timing=timing == "fixed")
                entry["events"][timing] = {**ev, "seconds": time.perf_counter() - t0}
        entry["targets"] = targets(entry)
        entries[name] = entry
        print(f"{args.task} {name}: {entry['targets']}", flush=True)
    with open(path.with_suffix(".lock"), "w") as lock:  # evaluations of other planners may finish meanwhile
        fcntl.flock(lock, fcntl.LOCK_EX)
        old = json.loads(path.read_text()) if path.exists() else {}
        tasks = old.get("tasks", {})
        tasks.setdefault(args.task, {}).update(entries)
        keep = {k: v for k, v in old.items() if k in ("earlier",)}
        write("planner_eval", {"note": "pixel errors at 128 px over visible positions of each planner's held-out "
                                       "episodes (eval) and near the gripper events of simulated held-out expert "
                                       "episodes (events; hinflow.planner.events)", **keep, "tasks": tasks})


if __name__ == "__main__":
    main()
