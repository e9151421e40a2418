"""Collect the PlaceSphere runs into benchmarks/results/placesphere.json (no new training: reads run folders).

Offline methods have one policy, so success at the start and the end of "the online phase" are the same
50-episode evaluation. HinFlow's start/end are its online evaluations (10 episodes, seeds 0..9) at 0 and at
the last env step; the 50-episode evaluation of its final policy is added where the run made one.
"""
from __future__ import annotations

import json
from pathlib import Path

from _common import write

RUNS = Path("runs")


def main() -> None:
    runs = []
    for m in ("bc", "atm-grid", "atm-seg", "hinflow"):
        d = RUNS / "offline" / "place-sphere" / f"{m}_seed0"
        if (d / "eval" / "summary.json").exists():
            ev = json.loads((d / "eval" / "summary.json").read_text())
            runs.append({"method": m if m != "hinflow" else "hinflow (pretrained, before online)", "seed": 0,
                         "success_start": ev["success_rate"], "success_end": ev["success_rate"],
                         "eval_episodes": ev["episodes"], "wall_s": None,
                         "command": f"python benchmarks/offline_baselines.py --methods {m}"})
    online0 = RUNS / "online" / "place-sphere" / "hinflow_seed0" / "summary.json"
    if online0.exists():
        s = json.loads(online0.read_text())
        runs.append({"method": "hinflow", "seed": 0, "success_start": s["success_start"], "success_end": s["success_end"],
                     "eval_episodes": 10, "env_steps": s["env_steps"], "updates": s["updates"],
                     "wall_s": sum(s["timing"].values()), "history": s["history"],
                     "command": "hinflow online --policy runs/offline/place-sphere/hinflow_seed0/policy.pt "
                                "--planner runs/planner/place-sphere/planner.pt --demos runs/data/place-sphere/demos "
                                "--env-steps 10000 --utd 0.5 --threads 1 --seed 0"})
    grip = RUNS / "online" / "place-sphere" / "hinflow_seed0_gripflip" / "summary.json"
    if grip.exists():
        s = json.loads(grip.read_text())
        runs.append({"method": "hinflow + gripper exploration (flip p=0.03, hold 15)", "seed": 0,
                     "success_start": s["success_start"], "success_end": s["success_end"], "eval_episodes": 10,
                     "env_steps": s["env_steps"], "updates": s["updates"], "wall_s": sum(s["timing"].values()),
                     "history": s["history"],
                     "command": "hinflow online --policy runs/offline/place-sphere/hinflow_seed0/policy.pt "
                                "--planner runs/planner/place-sphere/planner.pt --demos runs/data/place-sphere/demos "
                                "--env-steps 10000 --utd 0.5 --threads 1 --seed 0 --gripper-flip-prob 0.03 --gripper-hold 15"})
    for seed in (1, 2):
        f = RUNS / "runs" / "place-sphere" / f"hinflow_seed{seed}" / "summary.json"
        if f.exists():
            s = json.loads(f.read_text())
            runs.append({"method": "hinflow", "seed": seed, "success_start": s["online"]["success_start"],
                         "success_end": s["online"]["success_end"], "eval_episodes": 10,
                         "final_eval_50": s["eval"]["success_rate"], "env_steps": s["online"]["env_steps"],
                         "updates": s["online"]["updates"], "wall_s": s["wall_s"], "stage_s": s["stage_s"],
                         "history": s["online"]["history"],
                         "command": f"hinflow run --task maniskill/place-sphere --method hinflow --seed {seed} --threads 1"})
    write("placesphere", {"task": "maniskill/place-sphere", "runs": runs})


if __name__ == "__main__":
    main()
