"""How far a learned planner's plan at the first frame of an evaluation episode is from the oracle's, per camera.

At the reset the arm is where the expert's videos start, so this plan is on the planner's own training
distribution; it is also where a policy commits to its approach. Each planner plans once per env seed from the
reset observation with the policy's query points (task-centric third view, wrist grid), and the oracle (the
scripted expert from that state, hinflow.planner.oracle) plans from the same observation and points; the result
is the mean pixel distance (at 128 px) at flow step 8 and at step 16, per view, and the spread of the oracle's own
mean wrist motion across seeds (what a planner that ignored where the sphere is would be off by).

  python benchmarks/planner_first_plan.py --policy POLICY.pt --planner NAME PATH [--planner ...] [--seeds 50]
      -> benchmarks/results/planner_first_plan.json (rows by NAME; rows of other names kept)
  python benchmarks/planner_first_plan.py --outcome NAME STAGES.json
      -> that row's first-plan wrist error split by the episodes' outcome in a `hinflow diagnose stages` result of
         the same policy acting on the same planner over the same seeds (Mann-Whitney U test, scipy)
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from scipy.stats import mannwhitneyu

from _common import RESULTS, save_json, stamp

from hinflow.envs import make_env
from hinflow.eval.rollouts import build_actor
from hinflow.planner.checkpoint import load_planner
from hinflow.planner.folder import WEIGHTS_FILE, sha256
from hinflow.policy.checkpoint import load_policy

OUT = RESULTS / "planner_first_plan.json"


def first_plans(policy_path: str, planner: str, seeds: int) -> dict:
    policy, ckpt = load_policy(policy_path)
    env = make_env(ckpt["task"], image_size=ckpt["env_image_size"])
    actor = build_actor(policy_path, planner, env, np.random.default_rng(0), policy=policy, ckpt=ckpt)
    agent = getattr(actor, "agent", actor)
    oracle = load_planner("oracle", env)
    err8, err16, motion = [], [], []
    for s in range(seeds):
        obs, _ = env.reset(seed=s)
        agent.reset()
        agent.rng = np.random.default_rng(s)
        agent.observe(obs)  # the frame stack the agent acts on (a two-frame planner sees the first frame twice)
        points = agent.query_points(obs).astype(np.float32)
        learned = agent.predict_flows(obs, points)
        expert = oracle.predict_from_obs(obs, points)
        err8.append(np.linalg.norm((learned[:, 7] - expert[:, 7]) * 128, axis=-1).mean(1))
        err16.append(np.linalg.norm((learned[:, 15] - expert[:, 15]) * 128, axis=-1).mean(1))
        motion.append(((expert[1, 7] - points[1]) * 128).mean(0))
    env.close()
    err8, err16, motion = np.array(err8), np.array(err16), np.array(motion)
    spread = float(np.linalg.norm(motion - motion.mean(0), axis=1).mean())
    return {"px_at_8": {"third": float(err8[:, 0].mean()), "wrist": float(err8[:, 1].mean())},
            "px_at_16": {"third": float(err16[:, 0].mean()), "wrist": float(err16[:, 1].mean())},
            "wrist_px_at_8_by_seed": [round(float(e), 2) for e in err8[:, 1]],
            "oracle_wrist_motion_spread_px_at_8": spread}


def by_outcome(row: dict, stages_file: str) -> dict:
    episodes = json.loads(Path(stages_file).read_text())["results"][0]["per_episode"]
    errors = row["wrist_px_at_8_by_seed"]
    if [e["seed"] for e in episodes] != list(range(len(errors))):
        raise SystemExit(f"{stages_file}: not the seeds 0..{len(errors) - 1} of this row")
    won = np.array([e["stage"] == "success" for e in episodes])
    errors = np.array(errors)
    both = won.any() and not won.all()  # a split needs episodes of either outcome
    return {"stages": stages_file, "successes": int(won.sum()), "episodes": len(won),
            "wrist_px_at_8_successes": float(errors[won].mean()) if won.any() else None,
            "wrist_px_at_8_failures": float(errors[~won].mean()) if not won.all() else None,
            "mann_whitney_p": float(mannwhitneyu(errors[won], errors[~won]).pvalue) if both else None,
            "success_below_8px": [int(won[errors < 8].sum()), int((errors < 8).sum())],
            "success_from_8px": [int(won[errors >= 8].sum()), int((errors >= 8).sum())]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", help="a policy.pt of the task (its query samplers and env size), for --planner")
    p.add_argument("--planner", nargs=2, action="append", default=[], metavar=("NAME", "PATH"))
    p.add_argument("--outcome", nargs=2, action="append", default=[], metavar=("NAME", "STAGES_JSON"))
    p.add_argument("--seeds", type=int, default=50, help="env seeds 0..N-1")
    args = p.parse_args()
    if args.planner and not args.policy:
        p.error("--planner needs --policy")
    result = json.loads(OUT.read_text()) if OUT.exists() else {"rows": {}}
    for name, path in args.planner:
        row = {**stamp(), "policy": args.policy, "planner": path, "seeds": f"0..{args.seeds - 1}",
               "sha256": sha256(Path(path) / WEIGHTS_FILE if Path(path).is_dir() else path),
               **first_plans(args.policy, path, args.seeds)}
        result["rows"][name] = row
        print(name, json.dumps({k: row[k] for k in ("px_at_8", "px_at_16", "oracle_wrist_motion_spread_px_at_8")}),
              flush=True)
    for name, stages_file in args.outcome:
        result["rows"][name]["by_outcome"] = by_outcome(result["rows"][name], stages_file)
        print(name, json.dumps(result["rows"][name]["by_outcome"]), flush=True)
    result["study"] = ("learned planners' plans at the reset frame of evaluation episodes against the oracle's "
                       "(px at 128 px, mean over query points and seeds)")
    save_json(OUT, result)


if __name__ == "__main__":
    main()
