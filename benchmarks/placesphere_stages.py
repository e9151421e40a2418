"""Where PlaceSphere evaluations fail: the furthest stage each episode reached, from the simulator's body poses.

Runs each policy through `hinflow eval`'s evaluation (planner flows, no exploration noise, evaluation seeds
0..N-1, stopping at success) and classifies every episode by the furthest of: TCP within 2 cm of the sphere ("reached"), sphere
lifted 3 cm above where it started ("lifted"), lifted sphere within 4 cm (xy) of the bin's centre ("over the
bin"), success. Read only to diagnose; nothing here feeds training.
`--trace` adds, for every episode, the sphere's height and distance (xy) from the bin's centre, the TCP's distance
from the sphere and the finger opening every 10 steps: when the sphere was where, and when the gripper let go.
Usage: python benchmarks/placesphere_stages.py --policies P [P ...] [--planner Q] [--episodes 20] [--seed 0]
       [--trace] [--name placesphere_stages] -> benchmarks/results/<name>.json
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from hinflow.tasks import get_task

from _common import write

STAGES = ("not reached", "reached, not lifted", "lifted, not over the bin", "over the bin, not placed", "success")


def furthest_stage(ep, body_names) -> tuple[str, dict]:
    sphere, bin_ = body_names.index("sphere"), body_names.index("bin")
    poses = np.stack([o["body_poses"] for o in ep.observations])  # (T, bodies, 4, 4)
    s, b = poses[:, sphere, :3, 3], poses[:, bin_, :3, 3]
    tcp = np.stack([o["proprio"][:3] for o in ep.observations])
    reached = np.linalg.norm(tcp - s, axis=-1).min() < 0.02
    lifted_t = s[:, 2] - s[0, 2] > 0.03
    over_bin = (lifted_t & (np.linalg.norm(s[:, :2] - b[:, :2], axis=-1) < 0.04)).any()
    k = 4 if ep.succeeded else 3 if over_bin else 2 if lifted_t.any() else 1 if reached else 0
    return STAGES[k], {"min_tcp_sphere_m": float(np.linalg.norm(tcp - s, axis=-1).min()),
                       "max_lift_m": float((s[:, 2] - s[0, 2]).max())}


def sphere_state(obs, body_names) -> dict:
    """One observation's sphere height and distance (xy) from the bin's centre, TCP-sphere distance, finger opening."""
    s = obs["body_poses"][body_names.index("sphere"), :3, 3]
    b = obs["body_poses"][body_names.index("bin"), :3, 3]
    return {"sphere_z_m": round(float(s[2]), 4), "sphere_bin_xy_m": round(float(np.linalg.norm(s[:2] - b[:2])), 4),
            "tcp_sphere_m": round(float(np.linalg.norm(obs["proprio"][:3] - s)), 4),
            "finger_opening_m": round(float(obs["proprio"][7]), 4)}  # proprio: TCP pose (7) + opening


def trace(ep, body_names, every: int = 10) -> list[dict]:
    return [{"t": t, **sphere_state(ep.observations[t], body_names)} for t in range(0, len(ep), every)]


def main() -> None:
    from hinflow.algos.bc import load_policy
    from hinflow.envs import make_env
    from hinflow.eval.rollouts import evaluate

    p = argparse.ArgumentParser()
    p.add_argument("--policies", type=Path, nargs="+", required=True)
    p.add_argument("--planner", type=Path, default=None, help="default: the one recorded in each policy")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="first evaluation seed")
    p.add_argument("--trace", action="store_true", help="record each episode's sphere, TCP and fingers every 10 steps")
    p.add_argument("--name", default="placesphere_stages")
    args = p.parse_args()
    torch.set_num_threads(1)
    env, results = None, []
    for path in args.policies:
        _, ck = load_policy(path)
        if get_task(ck["task"]).expert != "place_sphere":  # either PlaceSphere variant
            raise SystemExit(f"{path}: a {ck['task']} policy; this diagnosis reads PlaceSphere's bodies")
        env = env or make_env(ck["task"], image_size=ck["env_image_size"])
        rows = []

        def record(seed, ep, rows=rows):
            stage, extra = furthest_stage(ep, env.body_names)
            rows.append({"seed": seed, "stage": stage, "steps": len(ep), **extra,
                         **({"trace": trace(ep, env.body_names)} if args.trace else {})})

        evaluate(path, args.planner, args.episodes, args.seed, None, videos=0, progress=False, env=env, on_episode=record)
        counts = {st: sum(r["stage"] == st for r in rows) for st in STAGES}
        print(path, counts)
        results.append({"policy": str(path), "episodes": args.episodes, "first_seed": args.seed, "counts": counts,
                        "per_episode": rows})
    if env is not None:
        env.close()
    write(args.name, {"planner": str(args.planner) if args.planner else "recorded in each policy", "stages": list(STAGES),
                      "results": results})


if __name__ == "__main__":
    main()
