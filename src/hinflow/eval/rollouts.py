"""Evaluate a policy checkpoint: N episodes over fixed seeds -> success rate, episode lengths, CSV, MP4s.

Success is read from the simulator (`info["success"]` at any step; the episode stops there) and used for
nothing but this report. MP4s show both cameras with the flows the actor was given drawn from each query point.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hinflow.agent import HinFlowAgent, with_exploration
from hinflow.compute import acting_precision, resolve_device
from hinflow.envs import make_env
from hinflow.envs.rollout import run_episode
from hinflow.errors import HinflowError
from hinflow.methods import get_method
from hinflow.planner.checkpoint import check_planner_spec, load_planner
from hinflow.policy.checkpoint import load_policy
from hinflow.runlog import check_new_out
from hinflow.viz import PALETTE, draw_flows, label, write_video
from hinflow.workers import SpawnPool


def build_actor(policy_path, planner_path, env, rng, noise_std: float = 0.0, policy=None, ckpt=None,
                gripper_flip_prob: float = 0.0, gripper_hold: int = 10, sticky_gripper: int = 0,
                device=None, flow_noise: float = 0.0):
    """The agent of a policy checkpoint (and its planner) in `env`'s scene, exploring where asked.
    `device`: where the policy (if loaded here) and the planner act; None = the CPU. `flow_noise`: the paper's
    perturbation of the planner's flows, in pixels at 128 px (HinFlowAgent.perturbation)."""
    if policy is None:
        policy, ckpt = load_policy(policy_path)
    method = get_method(ckpt["method"])
    planner = None
    if method.use_flows:
        planner_path = planner_path or ckpt.get("planner")
        if planner_path is None:
            raise HinflowError(f"method {method.name} acts on planner flows: pass --planner PATH")
        planner = load_planner(planner_path, env)  # the oracle (--planner oracle) plans in this env
    agent = HinFlowAgent.build(policy, planner, method.name, env.spec_.name, env.body_names, env.image_size,
                               ckpt["task_id"], rng)
    if device is not None:
        agent.to(device)
    agent.flow_noise = flow_noise
    return with_exploration(agent, noise_std, gripper_flip_prob, gripper_hold, sticky_gripper)


def render_for(env, actor) -> None:
    """Where the env can render fewer passes (LIBERO), render only what the evaluating actor reads: evaluation
    relabels nothing, so depth and the wrist camera's segmentation go unread unless the planner reads the simulator."""
    passes = getattr(actor, "render_passes", None)
    if passes is not None and hasattr(env, "render_only"):
        env.render_only(passes())


def flow_frames(observations, flows, scale: int = 4) -> list[np.ndarray]:
    frames = []
    for t, (obs, fl) in enumerate(zip(observations, flows)):
        views = []
        for v, view in enumerate(("third", "wrist")):
            img = obs["rgb"][view]
            H = img.shape[0]
            cols = np.repeat(PALETTE[v][None], fl.shape[2], 0)
            # draw the plan: from each query point along its predicted future positions
            views.append(label(draw_flows(img, fl[v][::-1] * H, np.ones(fl[v].shape[:2], bool), cols, scale), f"{view} t={t}"))
        frames.append(np.concatenate(views, 1))
    return frames


def _eval_episode(env, actor, s: int, out: Path | None, video: bool, on_episode=None, max_steps: int | None = None) -> dict:
    """One evaluation episode on seed `s` (its own query sampling stream, so it does not depend on the others),
    to success or the task's horizon (or `max_steps`)."""
    actor.reset()
    actor.rng = np.random.default_rng(s)
    flows = []
    oracle = getattr(actor.planner, "stats", None)  # hinflow.planner.oracle: its plans and zero-motion fallbacks
    before = dict(oracle) if oracle is not None else None

    def act(obs):
        a = actor(obs)
        flows.append(actor.last_flows)
        return a

    ep = run_episode(env, act, s, max_steps, stop_when=lambda e: e.success[-1])
    first = int(np.argmax(ep.success)) + 1 if ep.succeeded else None
    if on_episode is not None:
        on_episode(s, ep)
    if out is not None and video:
        write_video(out / f"rollout_seed{s}.mp4", flow_frames(ep.observations[: len(flows)], flows))
    row = {"seed": s, "success": int(ep.succeeded), "steps": len(ep), "first_success_step": first}
    if oracle is not None:
        row.update({f"oracle_{k}": oracle[k] - before[k] for k in oracle})  # a hybrid's also: learned, near_event
    return row


def worker_actor(policy_path: str, planner_path: str | None, actor_kwargs: dict | None = None) -> dict:
    """What a worker process needs to act on its own (its env, the policy and an actor over them), built once per
    process by a pool's setup; the parent's weights arrive later, with each task."""
    policy, ckpt = load_policy(policy_path)
    env = make_env(ckpt["task"], image_size=ckpt["env_image_size"])
    actor = build_actor(policy_path, planner_path, env, np.random.default_rng(0), policy=policy, ckpt=ckpt,
                        **(actor_kwargs or {}))
    render_for(env, actor)
    return {"env": env, "policy": policy, "actor": actor}


def _eval_in_worker(worker: dict, s: int, out: str | None, video: bool, state_dict: dict | None,
                    max_steps: int | None) -> dict:
    if state_dict is not None:  # an online run's current weights
        worker["policy"].load_state_dict(state_dict)
    worker["policy"].eval()
    return _eval_episode(worker["env"], worker["actor"], s, out and Path(out), video, max_steps=max_steps)


class EvalWorkers:
    """Processes that run evaluation episodes, kept alive across calls (an online run evaluates every K steps)."""

    def __init__(self, n: int, policy_path, planner_path=None, actor_kwargs: dict | None = None):
        self.pool = SpawnPool(n, worker_actor, str(policy_path), planner_path and str(planner_path), actor_kwargs)

    def submit(self, seeds: list[int], out: Path | None, video_seeds: set[int], state_dict: dict | None = None,
               max_steps: int | None = None):
        """Start these seeds' episodes; returns their futures in seed order."""
        return [self.pool.submit(_eval_in_worker, s, out and str(out), s in video_seeds, state_dict, max_steps)
                for s in seeds]

    def close(self) -> None:
        self.pool.close()


def evaluate(policy_path: str | Path, planner_path: str | Path | None = None, episodes: int = 50, seed: int = 0,
             out: str | Path | None = None, videos: int = 2, progress: bool = True, env=None, actor=None,
             on_episode=None, workers: int = 0, helpers: EvalWorkers | None = None, weights: dict | None = None,
             device: str = "cpu", precision: str = "auto", max_steps: int | None = None,
             flow_noise: float = 0.0) -> dict:
    """Success over `episodes` seeds from `seed`, acting on planner flows without exploration noise and stopping at
    success. `on_episode(seed, episode)`, if given, sees every finished episode (for diagnostics).
    Each episode depends only on its seed, so episodes can run elsewhere with the same rows (up to float
    rounding): `workers` > 1 spreads them over that many new processes; `helpers` (EvalWorkers, with `weights`
    loaded first) runs every other seed while this process runs the rest. `device` is where this process acts
    (auto|cpu|cuda) and `precision` its arithmetic (hinflow.compute.acting_precision); worker processes act on
    the CPU in fp32. `max_steps` cuts every episode short of the task's horizon (for tests and tiny runs).
    `flow_noise` perturbs the planner's flows (pixels at 128 px; the paper's perturbation study) where this
    call builds the actors."""
    out = Path(out) if out else None
    if out is not None:
        check_new_out(out, "evaluation")  # the folder itself is made once the policy has loaded
    if helpers is not None and on_episode is not None:
        raise ValueError("on_episode sees only this process's episodes: do not combine it with helpers")
    seeds = [seed + i for i in range(episodes)]
    video_seeds = set(seeds[:videos])
    own_env = False
    workers = min(workers, episodes)  # a process more than there are episodes would only be started and stopped
    if workers > 1 and env is None and actor is None and on_episode is None:
        load_policy(policy_path)  # a bad checkpoint stops here with its one-line error, not inside a worker
        if planner_path is not None:  # a bad planner file or spec: one line, here
            check_planner_spec(planner_path)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        pool = EvalWorkers(workers, policy_path, planner_path, {"flow_noise": flow_noise})
        try:
            futs = pool.submit(seeds, out, video_seeds, max_steps=max_steps)
            rows = [f.result() for f in tqdm(futs, desc="eval", unit="ep", disable=not progress)]
        finally:
            pool.close()
    else:
        own_env = env is None
        if actor is None:
            policy, ckpt = load_policy(policy_path)
            if env is None:
                env = make_env(ckpt["task"], image_size=ckpt["env_image_size"])
            dev = resolve_device(device)
            actor = build_actor(policy_path, planner_path, env, np.random.default_rng(seed), policy=policy, ckpt=ckpt,
                                device=dev, flow_noise=flow_noise)
            actor.precision = acting_precision(precision, dev)
            if own_env and on_episode is None:  # a diagnostic seeing the episodes may read any image
                render_for(env, actor)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        remote = helpers.submit(seeds[1::2], out, video_seeds, weights, max_steps) if helpers is not None else []
        local = seeds[0::2] if helpers is not None else seeds
        rows = [_eval_episode(env, actor, s, out, s in video_seeds, on_episode, max_steps)
                for s in tqdm(local, desc="eval", unit="ep", disable=not progress)]
        rows = sorted(rows + [f.result() for f in remote], key=lambda r: r["seed"])
    if own_env:
        env.close()
    summary = {"episodes": episodes, "seeds": f"{seed}..{seed + episodes - 1}",
               "success_rate": float(np.mean([r["success"] for r in rows])),
               "mean_steps": float(np.mean([r["steps"] for r in rows]))}
    if flow_noise:
        summary["flow_noise"] = flow_noise
    if "oracle_plans" in rows[0]:
        plans = sum(r["oracle_plans"] for r in rows)
        summary["oracle"] = {"plans": plans, "no_expert": sum(r["oracle_no_expert"] for r in rows),
                             "s_per_plan": sum(r["oracle_seconds"] for r in rows) / max(plans, 1)}
        if "oracle_learned" in rows[0]:  # hinflow.planner.hybrid: the share of plans from the learned planner
            summary["oracle"].update({k: sum(r[f"oracle_{k}"] for r in rows) for k in ("learned", "near_event")})
            compared = sum(r["oracle_compared"] for r in rows)
            if compared:  # where both planned: the learned plan's mean distance from the oracle's, px at 128, step 8
                summary["oracle"]["learned_vs_oracle_px_at_8"] = {
                    k[len("oracle_err8_"):]: sum(r[k] for r in rows) / compared
                    for k in rows[0] if k.startswith("oracle_err8_")}
        if "oracle_blurred" in rows[0]:  # hinflow.planner.perturbed's blur: plans with a gripper event ahead
            summary["oracle"]["blurred"] = sum(r["oracle_blurred"] for r in rows)
    if out is not None:
        with open(out / "episodes.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
