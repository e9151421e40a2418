"""Train the CPU-default planner per task on its collected videos and write the held-out accuracy table.

Expects runs/data/<task short name>/videos (from `hinflow collect --kind videos`).
Usage: python benchmarks/planner_eval.py [--tasks maniskill/place-sphere ...] [--steps 12000]
       [--from-run DIR]  (read DIR/planner_eval.json of a finished `hinflow train-planner` instead of training)
       [--events N]  (and the gripper-event metrics on N held-out simulated expert episodes, hinflow.planner.events)
       -> benchmarks/results/planner_eval.json (merged with earlier tasks' entries; a task's previous entry is
          kept under "previous" when its number of updates differs)
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from _common import RESULTS, write


def main() -> None:
    from hinflow.planner.checkpoint import load_planner
    from hinflow.planner.events import evaluate_events
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    p = argparse.ArgumentParser()
    p.add_argument("--tasks", nargs="*", default=["maniskill/place-sphere"])
    p.add_argument("--steps", type=int, default=12000)
    p.add_argument("--from-run", type=Path, help="a finished train-planner output folder (one task)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--events", type=int, default=0, help="held-out episodes for the gripper-event metrics")
    args = p.parse_args()
    path = RESULTS / "planner_eval.json"
    table = {k: v for k, v in json.loads(path.read_text()).items() if k.startswith(("maniskill/", "libero/"))} if path.exists() else {}
    for task in args.tasks:
        short = task.split("/")[-1]
        cfg = TrainPlannerConfig(data=(args.runs / "data" / short / "videos",), out=args.runs / "planner" / short,
                                 steps=args.steps, threads=args.threads, event_episodes=args.events)
        res = json.loads((args.from_run / "planner_eval.json").read_text()) if args.from_run else train_planner(cfg)
        if args.events and task not in res.get("events", {}):
            res.setdefault("events", {})[task] = evaluate_events(load_planner(res["checkpoint"]), task, args.events)
        old = table.get(task)
        table[task] = {**res["eval"], "train_s": res["train_s"], "s_per_update": res["s_per_update"],
                       "steps": res["steps"], "train_episodes": res["train_episodes"], "val_episodes": res["val_episodes"],
                       "checkpoint": res["checkpoint"], **({"events": res["events"][task]} if args.events else {})}
        if old is not None and old.get("steps") != res["steps"]:
            table[task]["previous"] = {k: v for k, v in old.items() if k != "previous"}
    write("planner_eval", {"note": "pixel errors at 128 px over visible positions of held-out episodes", **table})


if __name__ == "__main__":
    main()
