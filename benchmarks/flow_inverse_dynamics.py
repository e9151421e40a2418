"""How well do flows alone say which action was taken? The information the policy head can use, per encoding.

Fits the policy's MLP head (no images) on flows + current proprio of the first demos -> the action chunk, and
reports held-out per-dimension MSE of the first action on the last demos, for each PolicyConfig.flow_encoding
and for "none" (proprio only, the floor). This isolates the head's job from vision: if an encoding is poor
here, a policy trained on hindsight flows cannot imitate well however good its image encoder is.
Usage: python benchmarks/flow_inverse_dynamics.py [--demos runs/data/place-sphere/demos50] [--train 5 45]
       [--test 5] [--steps 3000] -> benchmarks/results/flow_inverse_dynamics.json
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from _common import write


def _arrays(dataset):
    items = [dataset[i] for i in range(len(dataset))]
    return (torch.stack([it["flows"] for it in items]), torch.stack([it["proprio"][-1] for it in items]),
            torch.stack([it["actions"] for it in items]))


def _fit(x_tr, y_tr, x_te, y_te, steps: int, seed: int) -> dict:
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(x_tr.shape[1], 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(),
                        nn.Linear(256, y_tr.shape[1] * y_tr.shape[2]))
    opt = torch.optim.AdamW(net.parameters(), 5e-4, weight_decay=1e-4)
    for _ in range(steps):
        i = torch.randint(0, len(x_tr), (64,))
        loss = ((torch.tanh(net(x_tr[i])).reshape(-1, *y_tr.shape[1:]) - y_tr[i]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        err = (torch.tanh(net(x_te)).reshape(-1, *y_te.shape[1:]) - y_te) ** 2
    return {"held_out_mse_first_action_per_dim": err[:, 0].mean(0).tolist(), "held_out_mse_chunk": err.mean().item()}


def main() -> None:
    from hinflow.data.datasets import PolicyDataset, load_episodes
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import flow_features

    p = argparse.ArgumentParser()
    p.add_argument("--demos", type=Path, default=Path("runs/data/place-sphere/demos50"))
    p.add_argument("--train", type=int, nargs="+", default=[5, 45], help="numbers of training demos to try")
    p.add_argument("--test", type=int, default=5, help="held-out demos (the last ones)")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)
    eps = load_episodes(args.demos, image_size=32)  # images are not used; small to load fast
    if len(eps) < max(args.train) + args.test:
        raise SystemExit(f"{args.demos} has {len(eps)} demos; need {max(args.train) + args.test}")
    f_te, p_te, y_te = _arrays(PolicyDataset(eps[-args.test:]))
    base = PolicyConfig()
    res = {"action_var_per_dim": y_te[:, 0].var(0).tolist(), "by_train_demos": {}}
    for n in args.train:
        f_tr, p_tr, y_tr = _arrays(PolicyDataset(eps[:n]))
        row = {"train_steps": len(f_tr)}
        for enc in ("none", "positions", "displacement"):
            if enc == "none":
                x_tr, x_te = p_tr, p_te
            else:
                cfg = replace(base, flow_encoding=enc)
                x_tr = torch.cat([flow_features(f_tr, cfg).flatten(1), p_tr], 1)
                x_te = torch.cat([flow_features(f_te, cfg).flatten(1), p_te], 1)
            row[enc] = _fit(x_tr, y_tr, x_te, y_te, args.steps, args.seed)
            print(n, enc, np.round(row[enc]["held_out_mse_first_action_per_dim"], 4))
        res["by_train_demos"][str(n)] = row
    write("flow_inverse_dynamics", {"demos": str(args.demos), "test_demos": args.test, "steps": args.steps,
                                    "seed": args.seed, "flow_disp_scale": base.flow_disp_scale, **res,
                                    "note": "MLP head on flows (+ proprio), no images; action dims x, y, z, gripper"})


if __name__ == "__main__":
    main()
