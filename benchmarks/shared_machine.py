"""How much a training process slows down beside a competing job, with a fixed 2 threads (the old default) and with
`--threads 0` (hinflow.compute.threads_for: the cores free when it starts).

The competitor is another process doing fp32 matmuls on 2 threads, started --warm seconds before the timed part
so that the load average (what threads_for reads) has seen it. Timed: --updates policy updates of the CPU-default
policy at batch 32 (random inputs), fp32. Reported per setting: seconds per update and the slowdown against the
same process alone on the machine with 2 threads.
Usage: python benchmarks/shared_machine.py [--updates 40] [--warm 60]   -> benchmarks/results/shared_machine.json
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import torch

from _common import write

COMPETITOR = """
import torch
torch.set_num_threads(2)
a = torch.randn(1024, 1024)
while True:
    a = (a @ a).tanh()
"""


def time_updates(n: int, threads: int) -> float:
    from hinflow.train.pretrain import unaugmented_loss
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = PolicyConfig(proprio_dim=7)
    m = FlowPolicy(cfg)
    opt = torch.optim.AdamW(m.parameters(), 5e-4)
    B, F, S = 32, cfg.frame_stack, cfg.image_size
    b = dict(images=torch.randint(0, 255, (B, 2, F, 3, S, S), dtype=torch.uint8), proprio=torch.rand(B, F, 7),
             flows=torch.rand(B, 2, cfg.flow_positions, cfg.points_per_view, 2), actions=torch.rand(B, cfg.chunk, 4),
             action_mask=torch.ones(B, cfg.chunk))

    def step():
        loss = unaugmented_loss(m, b)
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    t = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t) / n


def main() -> None:
    from hinflow.compute import free_cores, threads_for

    p = argparse.ArgumentParser()
    p.add_argument("--updates", type=int, default=40)
    p.add_argument("--warm", type=float, default=60.0)
    args = p.parse_args()
    alone = time_updates(args.updates, 2)
    load_alone = os.getloadavg()[0]
    comp = subprocess.Popen([sys.executable, "-c", COMPETITOR])
    try:
        time.sleep(args.warm)
        auto_threads, free, load = threads_for(1), free_cores(), os.getloadavg()[0]
        fixed = time_updates(args.updates, 2)
        auto = time_updates(args.updates, auto_threads)
    finally:
        comp.kill()
        comp.wait()
    write("shared_machine", {
        "cores": os.cpu_count(), "updates": args.updates, "competitor": "fp32 1024^2 matmul loop, 2 threads",
        "load_avg_1m_alone": load_alone, "load_avg_1m_beside_competitor": load, "free_cores_seen": free,
        "s_per_update": {"alone_2_threads": alone, "beside_competitor_2_threads": fixed,
                         f"beside_competitor_auto_{auto_threads}_threads": auto},
        "slowdown_vs_alone": {"fixed_2_threads": fixed / alone, "auto_threads": auto / alone},
        "auto_threads": auto_threads})


if __name__ == "__main__":
    main()
