"""Training-step time and acting latency of the planner and the policy, paper size vs CPU default.

One thread (as a worker gets on this 2-core machine), random inputs of the right shapes, AdamW steps.
Usage: python benchmarks/models.py [--paper-steps 2] [--cpu-steps 20]  -> benchmarks/results/models.json
"""
from __future__ import annotations

import argparse
import time

import torch

from _common import write


def _time(fn, n: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def planner_case(cfg, batch: int, n: int) -> dict:
    from hinflow.planner.track_transformer import TrackTransformer

    m = TrackTransformer(cfg)
    opt = torch.optim.AdamW(m.parameters(), 5e-4)
    S, N = cfg.image_size, cfg.num_points
    b = dict(image=torch.randint(0, 255, (batch, 3, S, S), dtype=torch.uint8), points=torch.rand(batch, N, 2),
             tracks=torch.rand(batch, cfg.horizon, N, 2), vis=torch.rand(batch, cfg.horizon, N) > 0.2,
             task_id=torch.zeros(batch, dtype=torch.long), view_id=torch.zeros(batch, dtype=torch.long))

    def step():
        loss, _ = m.loss(b)
        opt.zero_grad()
        loss.backward()
        opt.step()

    m.eval()
    act = _time(lambda: m.predict(b["image"][:2], b["points"][:2], b["task_id"][:2], b["view_id"][:2]), max(3, n))
    m.train()
    return {"s_per_update": _time(step, n), "batch": batch, "act_ms_two_views": 1000 * act,
            "params": sum(p.numel() for p in m.parameters())}


def policy_case(cfg, batch: int, n: int) -> dict:
    from hinflow.policy.modeling import FlowPolicy

    m = FlowPolicy(cfg)
    opt = torch.optim.AdamW(m.parameters(), 5e-4)
    S, F = cfg.image_size, cfg.frame_stack
    b = dict(images=torch.randint(0, 255, (batch, 2, F, 3, S, S), dtype=torch.uint8), proprio=torch.rand(batch, F, 8),
             flows=torch.rand(batch, 2, cfg.flow_positions, cfg.points_per_view, 2), actions=torch.rand(batch, cfg.chunk, 4),
             action_mask=torch.ones(batch, cfg.chunk))

    def step():
        loss, _ = m(b)
        opt.zero_grad()
        loss.backward()
        opt.step()

    m.eval()
    one = {k: b[k][0] for k in ("images", "proprio", "flows")}
    act = _time(lambda: m.select_action(one), max(3, n))
    m.train()
    return {"s_per_update": _time(step, n), "batch": batch, "act_ms": 1000 * act,
            "params": sum(p.numel() for p in m.parameters())}


def main() -> None:
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.policy.configuration import PolicyConfig

    p = argparse.ArgumentParser()
    p.add_argument("--paper-steps", type=int, default=2)
    p.add_argument("--cpu-steps", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    write("models", {
        "note": "1 thread; random inputs; s_per_update = forward + backward + AdamW step",
        "planner": {
            "cpu_default": {"config": vars(PlannerConfig()), **planner_case(PlannerConfig(), 32, args.cpu_steps)},
            "paper": {"config": vars(PlannerConfig.paper()), **planner_case(PlannerConfig.paper(), 64, args.paper_steps)},
        },
        "policy": {
            "cpu_default": {"config": vars(PolicyConfig()), **policy_case(PolicyConfig(), 32, args.cpu_steps)},
            "cpu_default_flow16": {"config": vars(PolicyConfig(flow_len=16)), **policy_case(PolicyConfig(flow_len=16), 32, args.cpu_steps)},
            "paper": {"config": vars(PolicyConfig.paper()), **policy_case(PolicyConfig.paper(), 64, args.paper_steps)},
        },
    })


if __name__ == "__main__":
    main()
