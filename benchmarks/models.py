"""Training-step time and acting latency of the planner and the policy, CPU default vs paper size, in fp32 and
bf16 side by side (hinflow.compute: bf16 autocast over fp32 weights, attention kept fp32 on the CPU).

One thread (what a worker gets on a 2-core machine), random inputs of the right shapes, AdamW steps. Updates are
timed interleaved (fp32, bf16, fp32, ...) after a warm-up of each, medians reported, so a change of machine load
hits both; the 1-minute load average is recorded before and after. `auto` is what `--precision auto` picks from
these timings (bf16 where its update takes < 95 % of fp32's; acting stays fp32 on the CPU). On a CPU without bf16
instructions (neither AMX nor AVX512-BF16) bf16 is emulated and timed all the same, to show what `auto` avoids
there without measuring. The results of an earlier run on another CPU are kept under `other_cpus`.
`--sizes cpu` leaves the paper sizes out (on a CPU without bf16 instructions their emulated bf16 update takes
minutes).
Usage: python benchmarks/models.py [--paper-repeats 2] [--cpu-repeats 5] [--threads 1] [--sizes cpu paper]
       -> benchmarks/results/models.json
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from _common import RESULTS, machine, write


def _act_ms(fn, n: int, precision: str) -> float:
    from hinflow.compute import autocast

    cpu = torch.device("cpu")
    with autocast(cpu, precision):
        fn()  # warm-up
        times = []
        for _ in range(n):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def _row(model, loss_fn, batch, act, repeats: int, batch_size: int) -> dict:
    from hinflow.compute import BF16_MUST_WIN, bf16_native, measure_update

    cpu = torch.device("cpu")
    t = measure_update(model, loss_fn, batch, cpu, repeats)
    model.eval()
    act32, act16 = _act_ms(act, max(5, repeats), "fp32"), _act_ms(act, max(5, repeats), "bf16")
    return {"batch": batch_size, "params": sum(p.numel() for p in model.parameters()),
            "s_per_update": {"fp32": t["fp32"], "bf16": t["bf16"], "bf16_over_fp32": t["bf16"] / t["fp32"]},
            "act_ms": {"fp32": act32, "bf16": act16},
            "auto": {"train": "bf16" if bf16_native(cpu) and t["bf16"] < BF16_MUST_WIN * t["fp32"] else "fp32",
                     "act": "fp32"}}


def planner_case(cfg, batch: int, repeats: int) -> dict:
    from hinflow.planner.track_transformer import TrackTransformer

    m = TrackTransformer(cfg)
    S, N = cfg.image_size, cfg.num_points
    b = dict(image=torch.randint(0, 255, (batch, 3, S, S), dtype=torch.uint8), points=torch.rand(batch, N, 2),
             tracks=torch.rand(batch, cfg.horizon, N, 2), vis=torch.rand(batch, cfg.horizon, N) > 0.2,
             task_id=torch.zeros(batch, dtype=torch.long), view_id=torch.zeros(batch, dtype=torch.long))
    act = lambda: m.predict(b["image"][:2], b["points"][:2], b["task_id"][:2], b["view_id"][:2])  # noqa: E731
    return {"config": vars(cfg), **_row(m, lambda mm, bb: mm.loss(bb)[0], b, act, repeats, batch)}


def policy_case(cfg, batch: int, repeats: int) -> dict:
    from hinflow.train.pretrain import unaugmented_loss
    from hinflow.policy.modeling import FlowPolicy

    m = FlowPolicy(cfg)
    S, F = cfg.image_size, cfg.frame_stack
    b = dict(images=torch.randint(0, 255, (batch, 2, F, 3, S, S), dtype=torch.uint8),
             proprio=torch.rand(batch, F, cfg.proprio_dim),
             flows=torch.rand(batch, 2, cfg.flow_positions, cfg.points_per_view, 2),
             actions=torch.rand(batch, cfg.chunk, 4), action_mask=torch.ones(batch, cfg.chunk))
    one = {k: b[k][0] for k in ("images", "proprio", "flows")}
    return {"config": vars(cfg), **_row(m, unaugmented_loss, b, lambda: m.select_action(one), repeats, batch)}


def _cpu_key(payload: dict) -> str:
    m = payload.get("machine", {})
    return m.get("cpu", "?") + (f" ({m['cpu_bf16']})" if "cpu_bf16" in m else "")


def other_cpus(here: str) -> dict:
    """The last run on each other CPU, from the models.json being replaced (a run on this CPU replaces its own)."""
    path = RESULTS / "models.json"
    if not path.exists():
        return {}
    old = json.loads(path.read_text())
    kept = dict(old.pop("other_cpus", {}))
    if _cpu_key(old) != here:
        kept[_cpu_key(old)] = old
    kept.pop(here, None)
    return kept


def main() -> None:
    from hinflow.compute import bf16_native
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.policy.configuration import PolicyConfig

    p = argparse.ArgumentParser()
    p.add_argument("--paper-repeats", type=int, default=2)
    p.add_argument("--cpu-repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--sizes", nargs="+", choices=["cpu", "paper"], default=["cpu", "paper"])
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load_before = os.getloadavg()[0]
    here = _cpu_key({"machine": machine()})
    cpu, paper = args.cpu_repeats, args.paper_repeats
    result = {
        "note": f"{args.threads} thread(s); random inputs; s_per_update = forward + backward + AdamW step, median of "
                "interleaved repeats; bf16 = autocast over fp32 weights with attention in fp32",
        "threads": args.threads,
        "bf16_native": bf16_native(torch.device("cpu")),
        "load_avg_1m_before": load_before,
        "sizes": args.sizes,
        "planner": {}, "policy": {},
    }
    if "cpu" in args.sizes:
        result["planner"]["cpu_default"] = planner_case(PlannerConfig(), 32, cpu)
        result["planner"]["small"] = planner_case(PlannerConfig.small(), 32, cpu)
        result["policy"]["cpu_default"] = policy_case(PolicyConfig(), 32, cpu)
        result["policy"]["cpu_default_flow16"] = policy_case(PolicyConfig(flow_len=16), 32, cpu)
    if "paper" in args.sizes:
        result["planner"]["paper"] = planner_case(PlannerConfig.paper(), 64, paper)
        result["policy"]["paper"] = policy_case(PolicyConfig.paper(), 64, paper)
    result["load_avg_1m_at_end"] = os.getloadavg()[0]
    result["other_cpus"] = other_cpus(here)
    write("models", result)


if __name__ == "__main__":
    main()
