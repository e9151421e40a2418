"""How much is lost when the policy acts on the planner's flows instead of the flows the demo achieved.

On demo episodes, replayed in the simulator with their recorded actions (so every observation is the demo's):
  - the action error of the policy's first chunk action given the achieved (ground-truth) flows, as in
    training, and given the planner's flows, as when acting, overall and per action dimension;
  - the planner's flows against the achieved ones, per view: mean displacement after 8 steps of the moving
    points (third-person: the gripper's points; wrist: the whole grid), as a length and a cosine.
Pixels at 128 px. The planner's query points are sampled afresh each step, so displacements are compared as
means over the gripper's points (third) or the wrist grid.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hinflow.data.datasets import PolicyDataset, load_episodes
from hinflow.data.hdf5 import episode_files, read_episode
from hinflow.diagnose.output import check_out, write_result
from hinflow.envs import make_env
from hinflow.errors import HinflowError
from hinflow.eval.rollouts import build_actor
from hinflow.options import MaybePath
from hinflow.policy.checkpoint import load_policy

VIEWS = ("third", "wrist")


@dataclass
class FlowGapConfig:
    policy: Path  # a policy.pt (pretrained or after the online phase)
    planner: MaybePath = None  # default: the planner recorded in the policy
    demos: Path = Path("runs/data/place-sphere/demos")  # demo episodes (with actions) of the policy's task
    episodes: int = 3  # how many demos to replay
    skip: int = 0  # skip the first demos (e.g. those the policy trained on)
    out: MaybePath = None  # JSON file to write (default: print only)


def episode_gap(env, actor, policy, ep) -> dict:
    L = policy.cfg.flow_len
    ds = PolicyDataset(load_episodes([ep], policy.cfg.image_size), policy.cfg.frame_stack, L, policy.cfg.chunk)
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    obs, _ = env.reset(seed=int(ep.seed))
    actor.reset()
    with torch.no_grad():
        gt_pred = policy.predict_chunk(batch)[:, 0].numpy()
        plan_pred, plans = [], []
        for a in ep.actions:
            actor.observe(obs)
            flows = actor.plan(obs)
            x = actor.model_inputs(flows)
            plan_pred.append(policy.predict_chunk({k: torch.as_tensor(v)[None] for k, v in x.items()})[0, 0].numpy())
            plans.append(flows)
            obs, *_ = env.step(a)
    plans = np.stack(plans)  # (T, V, L+1, N, 2)
    plan_pred = np.stack(plan_pred)
    row = {"seed": int(ep.seed), "steps": len(ep.actions),
           "action_mse_gt_flows": float(((gt_pred - ep.actions) ** 2).mean()),
           "action_mse_planner_flows": float(((plan_pred - ep.actions) ** 2).mean()),
           # per action dimension (x, y, z, gripper): which motions the policy fails to reproduce
           "action_mse_per_dim_gt_flows": ((gt_pred - ep.actions) ** 2).mean(0).tolist(),
           "action_mse_per_dim_planner_flows": ((plan_pred - ep.actions) ** 2).mean(0).tolist()}
    k = min(8, L)
    for v, view in enumerate(VIEWS):
        n = ep.point_groups[0][1] if view == "third" else plans.shape[3]  # gripper group / whole grid
        gt = ((ep.views[view].tracks[:, k, :n] - ep.views[view].tracks[:, 0, :n]) * 128).mean(1)
        pl = ((plans[:, v, k, :n] - plans[:, v, 0, :n]) * 128).mean(1)
        moving = np.linalg.norm(gt, axis=-1) > 2
        g, q = gt[moving], pl[moving]
        cos = (g * q).sum(-1) / (np.linalg.norm(g, axis=-1) * np.linalg.norm(q, axis=-1) + 1e-6)
        row[view] = {"moving_steps": int(moving.sum()),
                     "gt_px": float(np.linalg.norm(g, axis=-1).mean()) if len(g) else None,
                     "planner_px": float(np.linalg.norm(q, axis=-1).mean()) if len(g) else None,
                     "cosine": float(cos.mean()) if len(g) else None}
    return row


def flow_gap(cfg: FlowGapConfig) -> dict:
    if cfg.episodes < 1 or cfg.skip < 0:
        raise HinflowError("--episodes must be at least 1 and --skip at least 0")
    check_out(cfg.out)
    policy, ck = load_policy(cfg.policy)
    files = episode_files(cfg.demos)[cfg.skip: cfg.skip + cfg.episodes]
    eps = [read_episode(f) for f in files]
    if not eps or any(ep.actions is None for ep in eps):
        raise HinflowError(f"{cfg.demos}: no demo episodes with actions after skipping {cfg.skip}")
    env = make_env(ck["task"], image_size=ck["env_image_size"])
    try:
        actor = build_actor(cfg.policy, cfg.planner, env, np.random.default_rng(0), policy=policy, ckpt=ck)
        rows = [episode_gap(env, actor, policy, ep) for ep in eps]
    finally:
        env.close()
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("action_mse_gt_flows", "action_mse_planner_flows")}
    for k in ("action_mse_per_dim_gt_flows", "action_mse_per_dim_planner_flows"):
        mean[k] = np.mean([r[k] for r in rows], 0).tolist()
    mean["action_var_per_dim"] = np.concatenate([ep.actions for ep in eps]).var(0).tolist()
    for view in VIEWS:
        mean[view] = {k: (float(np.mean(vals)) if (vals := [r[view][k] for r in rows if r[view][k] is not None]) else None)
                      for k in ("gt_px", "planner_px", "cosine")}
    return write_result(cfg.out, "flow_gap", {
        "policy": str(cfg.policy), "planner": str(cfg.planner) if cfg.planner else "recorded in the policy",
        "demos": str(cfg.demos), "skip": cfg.skip, "flow_step": min(8, policy.cfg.flow_len), "mean": mean,
        "episodes": rows})
