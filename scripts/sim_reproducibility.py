"""What an episode depends on: only its seed (not the episodes run before it in the same env, nor the process),
and how far the light robot's trajectories drift from the stock robot's.

1. Episode independence: the scripted expert's episode for a seed, run first in a fresh env, after other seeds in
   the same env, and in a worker process; every proprio value and action must be bit-identical.
2. The light robot against the stock one: full expert episodes (contacts included) from the same seeds; the
   largest TCP distance between them over each episode, and whether both succeed alike.
3. The cost of ManiSkill's scene rebuild at each reset (what makes 1 hold), against a plain reset.

Usage: python scripts/sim_reproducibility.py [--quick] -> benchmarks/results/sim_reproducibility.json
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from _common import write  # noqa: E402

# (task, seed, the seeds run before it in the same env): PullCubeTool-v1 seed 100019 is the episode that failed
# first and succeeded after the 19 seeds before it while the scene was not rebuilt at each reset.
INDEPENDENCE = [
    ("maniskill/pull-cube-tool-v1", 100019, list(range(100000, 100019))),
    ("maniskill/place-sphere", 5, [1, 2, 3]),
    ("maniskill/pull-cube-tool", 11, [1, 2, 3]),
    ("maniskill/poke-cube", 7, [1, 2, 3]),
    ("libero/place-butter", 3, [1, 2]),
]
DRIFT_TASKS = ["maniskill/place-sphere", "maniskill/pull-cube-tool", "maniskill/poke-cube"]


def expert_episode(env, seed: int) -> dict:
    from hinflow.experts import expert_episode as run_expert

    ep = run_expert(env, seed)
    tcp = [o["tcp_pos"] for o in ep.observations] if "tcp_pos" in ep.observations[0] else []
    return {"proprio": np.stack([o["proprio"] for o in ep.observations]), "actions": np.stack(ep.actions),
            "tcp": np.stack(tcp) if tcp else None, "success": ep.succeeded}


def _in_worker(task: str, seed: int) -> dict:
    from hinflow.envs import make_env

    env = make_env(task, image_size=64)
    try:
        return expert_episode(env, seed)
    finally:
        env.close()


def _difference(a: dict, b: dict) -> float:
    """The largest absolute difference of proprio and actions (inf where the episodes differ in length)."""
    if len(a["actions"]) != len(b["actions"]):
        return float("inf")
    return float(max(np.abs(a["proprio"] - b["proprio"]).max(), np.abs(a["actions"] - b["actions"]).max()))


def independence(task: str, seed: int, before: list[int]) -> dict:
    from hinflow.envs import make_env

    env = make_env(task, image_size=64)
    first = expert_episode(env, seed)
    for s in before:
        expert_episode(env, s)
    after = expert_episode(env, seed)
    env.close()
    with mp.get_context("spawn").Pool(1) as pool:
        worker = pool.apply(_in_worker, (task, seed))
    diffs = {"after_others": _difference(first, after), "in_worker": _difference(first, worker)}
    return {"task": task, "seed": seed, "seeds_before": len(before), "steps": len(first["actions"]),
            "success": {"first": first["success"], "after_others": after["success"], "in_worker": worker["success"]},
            "max_abs_difference": diffs, "identical": all(d == 0 for d in diffs.values())}


def drift(task: str, seeds: list[int]) -> dict:
    from hinflow.envs import make_env

    eps = {}
    for light in (False, True):
        env = make_env(task, image_size=64, light_robot=light)
        eps[light] = [expert_episode(env, s) for s in seeds]
        env.close()
    rows = []
    for s, stock, light in zip(seeds, eps[False], eps[True]):
        n = min(len(stock["tcp"]), len(light["tcp"]))
        gap = np.linalg.norm(stock["tcp"][:n] - light["tcp"][:n], axis=1)
        rows.append({"seed": s, "steps": [len(stock["actions"]), len(light["actions"])],
                     "max_tcp_gap_mm": float(gap.max() * 1000), "tcp_gap_mm_at_step_1": float(gap[1] * 1000),
                     "success": [stock["success"], light["success"]]})
    return {"task": task, "episodes": rows, "max_tcp_gap_mm": max(r["max_tcp_gap_mm"] for r in rows),
            "same_outcome": sum(r["success"][0] == r["success"][1] for r in rows)}


def reset_cost(task: str, repeats: int = 7) -> dict:
    """Median seconds of a reset with the scene rebuilt (what the env does) and without (ManiSkill's default)."""
    from hinflow.envs import make_env

    env = make_env(task, image_size=128)
    out = {}
    for name, freq in (("rebuilt", 1), ("plain", 0)):
        env.u.reconfiguration_freq = freq
        times = []
        for s in range(repeats):
            t = time.perf_counter()
            env.reset(seed=s)
            times.append(time.perf_counter() - t)
        out[f"{name}_reset_s"] = statistics.median(times)
    t = time.perf_counter()
    for _ in range(20):
        env.step(np.zeros(env.action_space.shape, np.float32))
    out["step_s"] = (time.perf_counter() - t) / 20
    out["extra_per_episode_fraction"] = (out["rebuilt_reset_s"] - out["plain_reset_s"]) / (env.spec_.horizon * out["step_s"])
    env.close()
    return {"task": task, "image_size": 128, **out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds before, fewer drift episodes")
    args = ap.parse_args()
    cases = [(t, s, b[:3] if args.quick else b) for t, s, b in INDEPENDENCE]
    result = {"independence": [independence(*c) for c in cases]}
    result["light_vs_stock"] = [drift(t, list(range(3 if args.quick else 10))) for t in DRIFT_TASKS]
    result["reset_cost"] = [reset_cost(t) for t in DRIFT_TASKS]
    result["all_identical"] = all(r["identical"] for r in result["independence"])
    write("sim_reproducibility", result)


if __name__ == "__main__":
    main()
