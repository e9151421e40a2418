"""Which 128 px planner fits an hour of this machine: seconds per training update of candidate sizes.

Each candidate is timed on the real training step of `hinflow train-planner` (augmentation of a uint8 batch,
masked-image + track loss, backward, gradient clipping, AdamW), in fp32 and bf16 (autocast over fp32 weights,
attention in fp32 on the CPU), interleaved after a warm-up so that a change of load hits both; medians are
reported with the load average before and after. `updates_in_budget` is how many bf16 updates fit the budget
(default 50 min: the hour less loading and evaluation).
Usage: python benchmarks/planner_sizing.py [--threads 1] [--repeats 5] [--budget-min 50]
       -> benchmarks/results/planner_sizing.json
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import asdict

import torch

from _common import write

CANDIDATES = {  # name -> PlannerConfig overrides or a named config (small: 64 px; the others 128 px, 64 image tokens)
    "small_64px": "small",
    "d128_L4_tp16": dict(image_size=128),
    "d128_L4_tp4": dict(image_size=128, track_patch=4),
    "d192_L6_tp4": dict(image_size=128, track_patch=4, dim=192, depth=6, heads=6),
    "d256_L6_tp8": dict(image_size=128, track_patch=8, dim=256, depth=6, heads=8),
    "paper": "paper",
}


def _batch(cfg, batch: int) -> dict:
    S, N = cfg.image_size, cfg.num_points
    return dict(image=torch.randint(0, 255, (batch, 3, S, S), dtype=torch.uint8), points=torch.rand(batch, N, 2),
                tracks=torch.rand(batch, cfg.horizon, N, 2), vis=torch.rand(batch, cfg.horizon, N) > 0.2,
                task_id=torch.zeros(batch, dtype=torch.long), view_id=torch.zeros(batch, dtype=torch.long))


def time_case(cfg, batch: int, repeats: int) -> dict:
    from hinflow.compute import autocast, interleaved_medians
    from hinflow.planner.track_transformer import TrackTransformer
    from hinflow.train.planner import TrainPlannerConfig, _augmented

    tcfg = TrainPlannerConfig(model=cfg)
    model = TrackTransformer(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-6)
    raw = _batch(cfg, batch)
    gen = torch.Generator().manual_seed(0)
    cpu = torch.device("cpu")

    def step(precision: str) -> float:
        t = time.perf_counter()
        b = _augmented(raw, tcfg, gen)
        with autocast(cpu, precision):
            loss, _ = model.loss(b)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
        opt.step()
        return time.perf_counter() - t

    med = interleaved_medians(step, repeats)
    tokens = (cfg.image_size // cfg.patch_size) ** 2 + cfg.horizon // cfg.track_patch * cfg.num_points + 1
    return {"config": asdict(cfg), "batch": batch, "tokens": tokens, "image_tokens": (cfg.image_size // cfg.patch_size) ** 2,
            "params": sum(p.numel() for p in model.parameters()),
            "s_per_update": {**med, "bf16_over_fp32": med["bf16"] / med["fp32"]}}


def main() -> None:
    from hinflow.planner.track_transformer import PlannerConfig

    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--budget-min", type=float, default=50.0)
    p.add_argument("--only", nargs="*", help="candidate names (default: all)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load_before = os.getloadavg()[0]
    rows = {}
    for name, over in CANDIDATES.items():
        if args.only and name not in args.only:
            continue
        cfg = {"paper": PlannerConfig.paper, "small": PlannerConfig.small}[over]() if isinstance(over, str) else PlannerConfig(**over)
        reps = 2 if over == "paper" else args.repeats
        rows[name] = time_case(cfg, 64 if over == "paper" else args.batch, reps)
        best = min(rows[name]["s_per_update"]["fp32"], rows[name]["s_per_update"]["bf16"])
        rows[name]["updates_in_budget"] = int(args.budget_min * 60 / best)
        print(f"{name}: {rows[name]['s_per_update']}", flush=True)
    write("planner_sizing", {"note": f"{args.threads} thread(s); the training step of train-planner on random "
                                     "inputs (augment, loss, backward, clip, AdamW), median of interleaved repeats; "
                                     f"updates_in_budget: {args.budget_min:g} min at the faster precision",
                             "threads": args.threads, "load_avg_1m_before": load_before,
                             "load_avg_1m_at_end": os.getloadavg()[0], "candidates": rows})


if __name__ == "__main__":
    main()
