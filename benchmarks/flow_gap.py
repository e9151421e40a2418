"""How much is lost when the policy acts on the planner's flows instead of the flows the demo achieved.

On demo episodes (replayed in the simulator with their recorded actions, so every observation is the demo's):
  - action MSE of the policy's first chunk action given the ground-truth flows (as in training) and given the
    planner's flows (as when acting);
  - the planner's flows against ground truth, per view: mean displacement after 8 steps of the moving points
    (third view: the gripper's points; wrist: all grid points), as a length ratio and a cosine.
Usage: python benchmarks/flow_gap.py --policy P --planner Q [--demos runs/data/place-sphere/demos] [--episodes 3]
       [--skip 0] [--name flow_gap] -> benchmarks/results/<name>.json
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from _common import write

VIEWS = ("third", "wrist")


def main() -> None:
    from hinflow.algos.bc import load_policy
    from hinflow.data.datasets import PolicyDataset, load_episodes
    from hinflow.data.hdf5 import episode_files, read_episode
    from hinflow.envs import make_env
    from hinflow.eval.rollouts import build_actor

    p = argparse.ArgumentParser()
    p.add_argument("--policy", type=Path, required=True)
    p.add_argument("--planner", type=Path, required=True)
    p.add_argument("--demos", type=Path, default=Path("runs/data/place-sphere/demos"))
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--skip", type=int, default=0, help="skip the first demos (e.g. those the policy trained on)")
    p.add_argument("--name", default="flow_gap")
    args = p.parse_args()
    torch.set_num_threads(1)
    policy, ck = load_policy(args.policy)
    env = make_env(ck["task"], image_size=ck["env_image_size"])
    actor = build_actor(args.policy, args.planner, env, np.random.default_rng(0), policy=policy, ckpt=ck)
    L = policy.cfg.flow_len
    rows = []
    for f in episode_files(args.demos)[args.skip : args.skip + args.episodes]:
        ep = read_episode(f)
        ds = PolicyDataset(load_episodes([read_episode(f)], policy.cfg.image_size), policy.cfg.frame_stack, L, policy.cfg.chunk)
        batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
        obs, _ = env.reset(seed=int(ep.seed))
        actor.reset()
        with torch.no_grad():
            gt_pred = policy.predict_chunk(batch)[:, 0].numpy()
            plan_pred, plans = [], []
            for a in ep.actions:
                actor._push(obs)
                flows = actor.plan(obs)
                model_obs = {"images": np.stack([np.stack(actor.frames[v]).transpose(0, 3, 1, 2) for v in VIEWS]),
                             "proprio": np.stack(actor.proprio).astype(np.float32), "flows": flows}
                plan_pred.append(policy.predict_chunk({k: torch.as_tensor(v)[None] for k, v in model_obs.items()})[0, 0].numpy())
                plans.append(flows)
                obs, *_ = env.step(a)
        plans = np.stack(plans)  # (T, V, L+1, N, 2): query points are sampled afresh, so compare group means
        row = {"seed": int(ep.seed), "steps": len(ep.actions),
               "action_mse_gt_flows": float(((gt_pred - ep.actions) ** 2).mean()),
               "action_mse_planner_flows": float(((np.stack(plan_pred) - ep.actions) ** 2).mean()),
               # per action dimension (x, y, z, gripper): which motions the policy fails to reproduce
               "action_mse_per_dim_gt_flows": ((gt_pred - ep.actions) ** 2).mean(0).tolist(),
               "action_mse_per_dim_planner_flows": ((np.stack(plan_pred) - ep.actions) ** 2).mean(0).tolist()}
        k = min(8, L)
        for v, view in enumerate(VIEWS):
            n = ep.point_groups[0][1] if view == "third" else plans.shape[3]  # gripper group / whole grid
            gt = ((ep.views[view].tracks[:, k, :n] - ep.views[view].tracks[:, 0, :n]) * 128).mean(1)
            pl = ((plans[:, v, k, :n] - plans[:, v, 0, :n]) * 128).mean(1)
            moving = np.linalg.norm(gt, axis=-1) > 2
            g, q = gt[moving], pl[moving]
            row[view] = {"moving_steps": int(moving.sum()),
                         "gt_px": float(np.linalg.norm(g, axis=-1).mean()),
                         "planner_px": float(np.linalg.norm(q, axis=-1).mean()),
                         "cosine": float(((g * q).sum(-1) / (np.linalg.norm(g, axis=-1) * np.linalg.norm(q, axis=-1) + 1e-6)).mean())}
        rows.append(row)
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("action_mse_gt_flows", "action_mse_planner_flows")}
    for k in ("action_mse_per_dim_gt_flows", "action_mse_per_dim_planner_flows"):
        mean[k] = np.mean([r[k] for r in rows], 0).tolist()
    mean["action_var_per_dim"] = np.concatenate([read_episode(f).actions for f in
                                                 episode_files(args.demos)[args.skip: args.skip + args.episodes]]).var(0).tolist()
    for view in VIEWS:
        mean[view] = {k: float(np.mean([r[view][k] for r in rows])) for k in ("gt_px", "planner_px", "cosine")}
    write(args.name, {"policy": str(args.policy), "planner": str(args.planner), "demos": str(args.demos), "skip": args.skip,
                      "policy_demos": ck.get("demos"), "flow_step": min(8, L), "mean": mean, "episodes": rows,
                      "note": "pixels at 128 px; planner query points are sampled afresh each step, so displacements "
                              "are compared as means over the gripper's points (third) or the wrist grid"})


if __name__ == "__main__":
    main()
