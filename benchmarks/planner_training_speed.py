"""What one update of the CPU planner costs alone and on a shared machine, on 1 and 2 threads, and what a full
training took.

The update is train-planner's: the CPU-default planner (128 px, 64 image tokens), batch 32, fp32, augmentation
included, on real samples of --data. "Shared" runs it beside --competitors other processes, each a 1-thread fp32
matmul loop (what a collection worker or another training does to the cores), started --warm seconds first.
--training names finished `hinflow train-planner` folders whose planner_eval.json gives the full training's
steps and wall time (loading the videos included), compared with the 70-minute target for 18,000 updates.
Usage: python benchmarks/planner_training_speed.py --data runs/data/place-sphere/videos \
           --training runs/planners/place-sphere   -> benchmarks/results/planner_training_speed.json
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

from _common import write

COMPETITOR = """
import torch
torch.set_num_threads(1)
a = torch.randn(768, 768)
while True:
    a = (a @ a).tanh()
"""
TARGET_MIN, TARGET_STEPS = 70.0, 18_000


def planner_batch(data: Path, episodes: int, batch: int, seed: int = 0) -> dict:
    from torch.utils.data import default_collate

    from hinflow.data.datasets import PlannerDataset, load_episodes
    from hinflow.data.hdf5 import episode_files

    ds = PlannerDataset(load_episodes(episode_files(data)[:episodes], 128))
    idx = torch.randint(len(ds), (batch,), generator=torch.Generator().manual_seed(seed)).tolist()
    return default_collate([ds[i] for i in idx])


def time_updates(batch: dict, n: int, threads: int) -> float:
    """Seconds per planner update: the mean over n, after 3 warm-up updates."""
    from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
    from hinflow.train.planner import TrainPlannerConfig, _augmented

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = TrainPlannerConfig()
    model = TrackTransformer(PlannerConfig()).train()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(1)

    def step():
        loss, _ = model.loss(_augmented(batch, cfg, gen))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()

    for _ in range(3):
        step()
    t = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t) / n


def training_record(folder: Path) -> dict:
    res = json.loads((folder / "planner_eval.json").read_text())
    wall = res.get("wall_s_to_checkpoint", res["train_s"])
    return {"folder": str(folder), "steps": res["steps"], "threads": res["threads"], "precision": res["precision"],
            "cpu": res.get("cpu"), "git": res.get("git"), "command": res.get("command"),
            "resumed_at": res.get("resumed_at"), "s_per_update": res["s_per_update"],
            "train_s": res["train_s"], "wall_s_to_checkpoint": wall, "wall_s_with_evaluations": res.get("wall_s"),
            "data_wait_s": res.get("data_wait_s"),
            "minutes_per_18000_updates": wall / 60 * TARGET_STEPS / res["steps"],
            "meets_70_min_target": wall / 60 * TARGET_STEPS / res["steps"] <= TARGET_MIN}


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=Path("runs/data/place-sphere/videos"))
    p.add_argument("--episodes", type=int, default=10, help="video episodes the timed batch is drawn from")
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--competitors", type=int, default=2)
    p.add_argument("--warm", type=float, default=20.0)
    p.add_argument("--training", type=Path, nargs="*", default=[])
    args = p.parse_args()
    batch = planner_batch(args.data, args.episodes, 32)
    load_alone = os.getloadavg()[0]
    s = {f"alone_{t}_thread{'s' * (t > 1)}": time_updates(batch, args.updates, t) for t in (1, 2)}
    comps = [subprocess.Popen([sys.executable, "-c", COMPETITOR]) for _ in range(args.competitors)]
    try:
        time.sleep(args.warm)
        load_shared = os.getloadavg()[0]
        s.update({f"shared_{t}_thread{'s' * (t > 1)}": time_updates(batch, args.updates, t) for t in (1, 2)})
    finally:
        for c in comps:
            c.kill()
            c.wait()
    best = s["alone_2_threads"]
    write("planner_training_speed", {
        "model": "PlannerConfig() (128 px, patch 16, dim 128, depth 4), batch 32, fp32, augmentation on",
        "updates_timed": args.updates, "competitors": f"{args.competitors} processes, each a 1-thread fp32 matmul loop",
        "load_avg_1m_alone": load_alone, "load_avg_1m_shared": load_shared,
        "s_per_update": s, "slowdown_vs_alone_2_threads": {k: v / best for k, v in s.items()},
        "minutes_per_18000_updates_from_timing": {k: v * TARGET_STEPS / 60 for k, v in s.items()},
        "target": f"{TARGET_STEPS} updates in <= {TARGET_MIN:g} min wall, data loading included",
        "trainings": [training_record(f) for f in args.training]})


if __name__ == "__main__":
    main()
