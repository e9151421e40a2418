"""Env steps/s with both 128^2 cameras rendered (RGB + depth + segmentation), with and without the ground-truth
tracker's per-step bookkeeping (recording body poses and keeping every observation), plus the one-off cost of
relabelling a finished episode, and the slower stock configuration for comparison (ManiSkill: the stock robot
meshes; LIBERO: its original meshes and MuJoCo's default 4x MSAA).

Raw and tracked stepping alternate in blocks on the same env, so both see the same machine load.
Measuring some tasks replaces only their entries; the summary means are per backend.
Usage: python benchmarks/env_throughput.py [--steps 400] [--tasks maniskill/place-sphere ... libero/place-butter]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import RESULTS, git_rev, write

# The slower stock configuration each backend is compared with.
STOCK = {"maniskill": {"light_robot": False}, "libero": {"msaa": True, "mesh_keep": None}}


def bench_task(task: str, steps: int, block: int, stock_steps: int) -> dict:
    from hinflow.envs import make_env
    from hinflow.tasks import get_task
    from hinflow.tracking import GroundTruthTracker
    from hinflow.tracking.label import default_samplers, label_episode

    env = make_env(task)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for _ in range(10):  # warm-up
        env.step(env.action_space.sample())
    wall = {False: 0.0, True: 0.0}
    cpu = {False: 0.0, True: 0.0}
    count = {False: 0, True: 0}
    kept = []
    done = 0
    while done < 2 * steps:
        tracked = (done // block) % 2 == 1
        env.record_poses = tracked
        for _ in range(block):
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            w0, c0 = time.perf_counter(), time.process_time()
            obs, _, _, trunc, _ = env.step(a)
            if tracked:
                kept.append(obs)
            wall[tracked] += time.perf_counter() - w0
            cpu[tracked] += time.process_time() - c0
            count[tracked] += 1
            if trunc:
                env.reset(seed=done)
        done += block
    env.record_poses = True
    # Relabel one horizon-long recorded episode (both views, 16-step flows at every step).
    episode = kept[: env.spec_.horizon + 1]
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    t0 = time.perf_counter()
    label_episode(episode, samplers, GroundTruthTracker(), rng)
    relabel = time.perf_counter() - t0
    env.close()

    stock = make_env(task, **STOCK[get_task(task).backend])
    stock.reset(seed=0)
    stock.step(stock.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(stock_steps):
        stock.step(stock.action_space.sample())
    stock_sps = stock_steps / (time.perf_counter() - t0)
    stock.close()

    raw, trk = count[False] / wall[False], count[True] / wall[True]
    return {
        "raw_steps_per_s": raw,
        "tracked_steps_per_s": trk,
        "bookkeeping_overhead": 1 - trk / raw,
        "raw_cpu_ms_per_step": 1000 * cpu[False] / count[False],
        "tracked_cpu_ms_per_step": 1000 * cpu[True] / count[True],
        "relabel_ms_per_step": 1000 * relabel / (len(episode) - 1),
        "relabel_episode_steps": len(episode) - 1,
        "stock_robot_steps_per_s": stock_sps,
        "steps_each": count[False],
    }


def main() -> None:
    from hinflow.tasks import get_task

    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--block", type=int, default=25)
    p.add_argument("--stock-steps", type=int, default=40)
    p.add_argument("--tasks", nargs="*", default=["maniskill/place-sphere", "maniskill/pull-cube-tool", "maniskill/poke-cube"])
    args = p.parse_args()
    old = RESULTS / "env_throughput.json"
    prev = json.loads(old.read_text()) if old.exists() else {}
    per_task = {t: {"git": prev.get("git"), "date": prev.get("date"), **r} for t, r in prev.get("per_task", {}).items()}
    for t in args.tasks:
        stamp = {"git": git_rev(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "steps_arg": args.steps}
        per_task[t] = {**stamp, **bench_task(t, args.steps, args.block, args.stock_steps)}
    summary = {}
    for backend, note in (("maniskill", "physx_cpu, light robot meshes; stock = ManiSkill's robot meshes"),
                          ("libero", "MuJoCo EGL/llvmpipe, decimated visual meshes, MSAA off, soft resets; stock = LIBERO's meshes and 4x MSAA")):
        rows = [r for t, r in per_task.items() if get_task(t).backend == backend]
        if rows:
            mean = lambda k: float(np.mean([r[k] for r in rows]))  # noqa: E731
            summary[backend] = {"note": note, **{k: mean(k) for k in (
                "raw_steps_per_s", "tracked_steps_per_s", "bookkeeping_overhead", "relabel_ms_per_step",
                "stock_robot_steps_per_s")}}
    write("env_throughput", {
        "note": "one process, num_envs=1, both cameras 128x128 rgb+depth+segmentation; summary means per backend",
        "summary": summary,
        "per_task": per_task,
    })


if __name__ == "__main__":
    main()
