"""Where PlaceSphere evaluations fail: the furthest stage each episode reached, from the simulator's body poses.

Each policy runs `hinflow eval`'s evaluation (planner flows, no exploration noise, evaluation seeds
seed..seed+episodes-1, stopping at success), and every episode is classified by the furthest of: the TCP within
2 cm of the sphere ("reached"), the sphere lifted 3 cm above where it started ("lifted"), the lifted sphere
within 4 cm (xy) of the bin's centre ("over the bin"), success. `trace` adds, every 10 steps, the sphere's
height and distance (xy) from the bin's centre, the TCP's distance from the sphere and the finger opening.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hinflow.diagnose.output import check_out, write_result
from hinflow.envs import make_env
from hinflow.errors import HinflowError
from hinflow.eval.rollouts import evaluate
from hinflow.options import MaybePath
from hinflow.policy.checkpoint import load_policy
from hinflow.tasks import get_task

STAGES = ("not reached", "reached, not lifted", "lifted, not over the bin", "over the bin, not placed", "success")


@dataclass
class StagesConfig:
    policies: tuple[Path, ...]  # PlaceSphere policy.pt files (either variant)
    planner: MaybePath = None  # default: the one recorded in each policy
    episodes: int = 20  # evaluation episodes per policy
    seed: int = 0  # first evaluation seed
    trace: bool = False  # record each episode's sphere, TCP and fingers every 10 steps
    out: MaybePath = None  # JSON file to write (default: print only)


def sphere_state(obs, body_names) -> dict:
    """One observation's sphere height and distance (xy) from the bin's centre, TCP-sphere distance, finger opening."""
    s = obs["body_poses"][body_names.index("sphere"), :3, 3]
    b = obs["body_poses"][body_names.index("bin"), :3, 3]
    return {"sphere_z_m": round(float(s[2]), 4), "sphere_bin_xy_m": round(float(np.linalg.norm(s[:2] - b[:2])), 4),
            "tcp_sphere_m": round(float(np.linalg.norm(obs["tcp_pos"] - s)), 4),
            "finger_opening_m": round(float(obs["gripper_opening"]), 4)}


def furthest_stage(ep, body_names) -> tuple[str, dict]:
    sphere, bin_ = body_names.index("sphere"), body_names.index("bin")
    poses = np.stack([o["body_poses"] for o in ep.observations])  # (T, bodies, 4, 4)
    s, b = poses[:, sphere, :3, 3], poses[:, bin_, :3, 3]
    tcp = np.stack([o["tcp_pos"] for o in ep.observations])
    reached = np.linalg.norm(tcp - s, axis=-1).min() < 0.02
    lifted_t = s[:, 2] - s[0, 2] > 0.03
    over_bin = (lifted_t & (np.linalg.norm(s[:, :2] - b[:, :2], axis=-1) < 0.04)).any()
    k = 4 if ep.succeeded else 3 if over_bin else 2 if lifted_t.any() else 1 if reached else 0
    return STAGES[k], {"min_tcp_sphere_m": float(np.linalg.norm(tcp - s, axis=-1).min()),
                       "max_lift_m": float((s[:, 2] - s[0, 2]).max())}


def trace(ep, body_names, every: int = 10) -> list[dict]:
    return [{"t": t, **sphere_state(ep.observations[t], body_names)} for t in range(0, len(ep), every)]


def check_place_sphere(path: Path, task: str) -> None:
    if get_task(task).expert != "place_sphere":  # either PlaceSphere variant
        raise HinflowError(f"{path}: a {task} policy; this probe reads PlaceSphere's bodies")


def stages(cfg: StagesConfig) -> dict:
    if not cfg.policies or cfg.episodes < 1:
        raise HinflowError("give at least one policy and --episodes of at least 1")
    check_out(cfg.out)
    cks = [load_policy(p)[1] for p in cfg.policies]
    for path, ck in zip(cfg.policies, cks):
        check_place_sphere(path, ck["task"])
    env, results = None, []
    try:
        for path, ck in zip(cfg.policies, cks):
            env = env or make_env(ck["task"], image_size=ck["env_image_size"])
            rows = []

            def record(seed, ep, rows=rows):
                stage, extra = furthest_stage(ep, env.body_names)
                rows.append({"seed": seed, "stage": stage, "steps": len(ep), **extra,
                             **({"trace": trace(ep, env.body_names)} if cfg.trace else {})})

            evaluate(path, cfg.planner, cfg.episodes, cfg.seed, None, videos=0, progress=False, env=env, on_episode=record)
            counts = {st: sum(r["stage"] == st for r in rows) for st in STAGES}
            print(path, counts)
            results.append({"policy": str(path), "episodes": cfg.episodes, "first_seed": cfg.seed, "counts": counts,
                            "per_episode": rows})
    finally:
        if env is not None:
            env.close()
    return write_result(cfg.out, "stages", {"planner": str(cfg.planner) if cfg.planner else "recorded in each policy",
                                            "stages": list(STAGES), "results": results})
