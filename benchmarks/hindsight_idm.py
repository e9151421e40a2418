"""Does the online phase teach the policy its inverse dynamics? Action error given the achieved flows.

For each policy and each set of episodes (e.g. another run's relabelled online episodes, which no policy here trained
on, or held-out expert demos): the MSE of the policy's first chunk action against the executed action, given the
flows the episode achieved (as in training), and given the same batch's flows shuffled across steps (how much of the
prediction comes from the flows rather than the images and proprio). Per action dimension (x, y, z, gripper),
beside the executed actions' variance; on online episodes the exploration noise (std 0.1, so 0.01 per dimension)
is part of the target and only partly visible in 8 steps of flow.
Usage: python benchmarks/hindsight_idm.py --policies P [P ...] --episodes DIR [DIR ...] [--last 8] [--every 3]
       [--name hindsight_idm] -> benchmarks/results/<name>.json
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from _common import write


def main() -> None:
    from hinflow.algos.bc import load_policy
    from hinflow.data.datasets import PolicyDataset, load_episodes
    from hinflow.data.hdf5 import episode_files, read_episode

    p = argparse.ArgumentParser()
    p.add_argument("--policies", type=Path, nargs="+", required=True)
    p.add_argument("--episodes", type=Path, nargs="+", required=True, help="folders of episode files")
    p.add_argument("--last", type=int, default=8, help="use each folder's last N episode files")
    p.add_argument("--every", type=int, default=3, help="use every k-th step")
    p.add_argument("--name", default="hindsight_idm")
    args = p.parse_args()
    torch.set_num_threads(1)
    results = []
    for folder in args.episodes:
        files = episode_files(folder)[-args.last:]
        raw = [read_episode(f) for f in files]
        for path in args.policies:
            policy, _ = load_policy(path)
            policy.eval()
            c = policy.cfg
            ds = PolicyDataset(load_episodes(raw, c.image_size), c.frame_stack, c.flow_len, c.chunk)
            batch = torch.utils.data.default_collate([ds[i] for i in range(0, len(ds), args.every)])
            target = batch["actions"][:, 0]
            perm = torch.randperm(len(target), generator=torch.Generator().manual_seed(0))
            shuffled = dict(batch, flows=batch["flows"][perm], flow_vis=batch["flow_vis"][perm])
            with torch.no_grad():
                achieved = ((policy.predict_chunk(batch)[:, 0] - target) ** 2).mean(0)
                other = ((policy.predict_chunk(shuffled)[:, 0] - target) ** 2).mean(0)
            results.append({"episodes": str(folder), "files": [f.name for f in files], "steps": len(target),
                            "policy": str(path), "action_mse_achieved_flows": achieved.tolist(),
                            "action_mse_shuffled_flows": other.tolist(), "action_var": target.var(0).tolist()})
            print(f"{folder} | {path}: achieved {np.round(achieved.numpy(), 4)} shuffled {np.round(other.numpy(), 4)} "
                  f"var {np.round(target.var(0).numpy(), 4)}")
    write(args.name, {"dims": ["x", "y", "z", "gripper"], "results": results})


if __name__ == "__main__":
    main()
