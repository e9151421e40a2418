"""Pretrain and evaluate the offline methods on one task: BC, ATM (grid), ATM (seg) (and HinFlow's start).

Needs the planner (benchmarks/planner_eval.py) and demos in runs/data/<task>/demos.
Usage: python benchmarks/offline_baselines.py [--task maniskill/place-sphere] [--methods bc atm-grid atm-seg]
       [--episodes 50] [--steps 3000]   -> benchmarks/results/offline_<task>.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from _common import RESULTS, write


def main() -> None:
    from hinflow.algos.bc import PretrainConfig, pretrain
    from hinflow.eval.rollouts import evaluate

    p = argparse.ArgumentParser()
    p.add_argument("--task", default="maniskill/place-sphere")
    p.add_argument("--methods", nargs="*", default=["bc", "atm-grid", "atm-seg"])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--eval-only", action="store_true", help="reuse existing checkpoints")
    args = p.parse_args()
    short = args.task.split("/")[-1]
    planner = args.runs / "planner" / short / "planner.pt"
    out = {}
    for m in args.methods:
        run = args.runs / "offline" / short / f"{m}_seed{args.seed}"
        if not args.eval_only:
            res = pretrain(PretrainConfig(demos=args.runs / "data" / short / "demos", method=m, planner=planner,
                                          out=run, steps=args.steps, seed=args.seed, threads=args.threads))
        else:
            res = {}
        ev = evaluate(run / "policy.pt", planner, episodes=args.episodes, seed=0, out=run / "eval", videos=2)
        out[m] = {**ev, **{k: res[k] for k in ("train_s", "s_per_update", "final_loss", "demos") if k in res},
                  "train_seed": args.seed, "run": str(run)}
        print(m, out[m])
    name = f"offline_{short}" + (f"_seed{args.seed}" if args.seed else "")
    old = RESULTS / f"{name}.json"
    merged = json.loads(old.read_text()).get("methods", {}) if old.exists() else {}
    write(name, {"task": args.task, "methods": {**merged, **out}})


if __name__ == "__main__":
    main()
