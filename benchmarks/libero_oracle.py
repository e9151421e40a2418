"""The LIBERO oracle planner (hinflow.planner.oracle on hinflow.envs.libero_physics): how right its experts from any
state are, and what a plan costs.

- agreement: on the plain expert's own episodes (the demo placements, seeds 2,000,000 on), the phase the expert
  started from the state picks at each step against the phase the running expert is in, and every 4th step the
  plan (16 steps played ahead) against what the episode then did: the largest body-position difference after 16
  steps, over all bodies (mm).
- finish: the expert from the state, rebuilt at every step (as the oracle replans), acting alone: from the
  episode's start, and after `knock` steps of random actions (N(0, 0.5) translation, random gripper) that leave
  the scene where no expert path goes. Success within the horizon.
- cost (run alone): seconds per oracle plan (state copied, 16 expert steps played, points carried on both views)
  against an env step with every pass rendered, on the states of the plain expert's episodes.

Experts and success read the simulator only, so agreement and finish render nothing.
Usage: python benchmarks/libero_oracle.py [agreement finish cost] [--tasks ...] [--episodes 10]
-> benchmarks/results/libero_oracle.json (measuring some tasks or parts replaces only their entries)
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _common import RESULTS, save_json, stamp

TASKS = ["libero/place-butter", "libero/place-book", "libero/hide-chocolate", "libero/close-microwave"]
DEMO_SEED0 = 2_000_000  # the demo placements: the plain expert's episodes (the oracle's expert is the plain one)
FINISH_SEED0 = 5_000_000  # placements no other set uses
KNOCKS = (0, 10, 30)
PLAN_EVERY = 4


def agreement(env, task: str, episodes: int) -> dict:
    from hinflow.experts import expert_from_state, make_expert
    from hinflow.experts.libero_experts import FROM_STATE

    from_state = FROM_STATE[env.spec_.expert]
    physics = env.physics_copy()
    same = total = 0
    confusions: dict[str, int] = {}
    errors = []
    for seed in range(DEMO_SEED0, DEMO_SEED0 + episodes):
        env.reset(seed=seed)
        rs = env.sim
        expert = make_expert(task, env, np.random.default_rng(seed))
        positions, plans = [], {}
        while not expert.done and len(positions) < env.spec_.horizon:
            plan = from_state(rs, np.random.default_rng(0))
            picked = None if plan is None else plan[1]
            same += picked == expert.i
            total += 1
            if picked != expert.i:
                key = f"{expert.i}->{picked}"
                confusions[key] = confusions.get(key, 0) + 1
            if len(positions) % PLAN_EVERY == 0:
                physics.copy_from(env)
                ahead = expert_from_state(task, rs, np.random.default_rng(0))
                if ahead is not None:
                    plans[len(positions)] = physics.play(ahead.act, 16)[-1, :, :3, 3]
            env.step(expert.act())
            positions.append(np.array(rs.sim.data.xpos))
        errors += [np.abs(p - positions[t + 15]).max() * 1000 for t, p in plans.items() if t + 16 <= len(positions)]
    errors = np.array(errors)
    return {"episodes": episodes, "seeds": f"{DEMO_SEED0}..{DEMO_SEED0 + episodes - 1}", "steps": total,
            "phase_agreement": same / total,
            "disagreements": dict(sorted(confusions.items(), key=lambda kv: -kv[1])),
            "plans": len(errors), "body_mm_at_16": {"median": float(np.median(errors)),
                                                     "p90": float(np.quantile(errors, 0.9)),
                                                     "max": float(errors.max()),
                                                     "share_under_5mm": float(np.mean(errors < 5))}}


def finish(env, task: str, episodes: int) -> dict:
    from hinflow.experts import expert_from_state

    out = {}
    for knock in KNOCKS:
        ok, none_states = [], 0
        for k in range(episodes):
            seed = FINISH_SEED0 + k
            rng = np.random.default_rng(seed)
            env.reset(seed=seed)
            success = False
            for t in range(env.spec_.horizon):
                if t < knock:
                    a = np.r_[rng.normal(0, 0.5, 3), np.zeros(env.action_space.shape[0] - 4), rng.choice([-1.0, 1.0])]
                else:
                    expert = expert_from_state(task, env.sim, np.random.default_rng(0))
                    none_states += expert is None
                    a = np.zeros(env.action_space.shape) if expert is None else expert.act()
                _, _, _, _, info = env.step(a)
                if info["success"]:
                    success = True
                    break
            ok.append(success)
        out[f"knock_{knock}"] = {"success_rate": float(np.mean(ok)), "episodes": episodes,
                                 "seeds": f"{FINISH_SEED0}..{FINISH_SEED0 + episodes - 1}",
                                 "failed_seeds": [FINISH_SEED0 + k for k, y in enumerate(ok) if not y],
                                 "steps_without_expert": none_states}
    return out


def cost(env, task: str, episodes: int) -> dict:
    from hinflow.experts import make_expert
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.tracking.label import default_samplers

    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    oracle = OraclePlanner(env)
    env_s = steps = 0.0
    rng = np.random.default_rng(0)
    for seed in range(DEMO_SEED0, DEMO_SEED0 + episodes):
        obs, _ = env.reset(seed=seed)
        expert = make_expert(task, env, np.random.default_rng(seed))
        while not expert.done and steps < 10_000:
            pts = np.stack([samplers[v].sample(obs["seg"][v], rng) for v in ("third", "wrist")]) / env.image_size
            oracle.predict_from_obs(obs, pts)
            action = expert.act()
            t = time.perf_counter()
            obs, *_ = env.step(action)
            env_s += time.perf_counter() - t
            steps += 1
    plan_s = oracle.stats["seconds"] / oracle.stats["plans"]
    return {"episodes": episodes, "plans": oracle.stats["plans"], "s_per_env_step": env_s / steps,
            "s_per_plan": plan_s, "plan_over_env_step": plan_s / (env_s / steps)}


PARTS = {"agreement": agreement, "finish": finish, "cost": cost}


def main() -> None:
    from filelock import FileLock

    from hinflow.envs import make_env

    p = argparse.ArgumentParser()
    p.add_argument("parts", nargs="*", default=["agreement", "finish"], choices=list(PARTS))
    p.add_argument("--tasks", nargs="*", default=TASKS)
    p.add_argument("--episodes", type=int, default=10)
    args = p.parse_args()
    path = RESULTS / "libero_oracle.json"
    measured: dict = {}
    for task in args.tasks:
        env = make_env(task)
        for part in args.parts:
            env.render_only(None if part == "cost" else {})
            t = time.perf_counter()
            row = PARTS[part](env, task, args.episodes)
            measured.setdefault(task, {})[part] = {**stamp(), **row, "wall_s": time.perf_counter() - t}
            print(task, part, json.dumps(row)[:400], flush=True)
        env.close()
    with FileLock(str(path) + ".lock"):
        per_task = json.loads(path.read_text())["per_task"] if path.exists() else {}
        for task, parts in measured.items():
            per_task.setdefault(task, {}).update(parts)
        save_json(path, {"note": __doc__.split("Usage:")[0].strip(), "per_task": per_task})
    print("wrote", path)


if __name__ == "__main__":
    main()
