"""HinFlow online phase (Algorithm 1), CleanRL-style: one loop, top to bottom.

    act on planner flows (+ exploration noise) for a whole episode
    -> relabel every step in hindsight with the flows the episode actually achieved (tracker)
    -> add it to the replay buffer, which also holds the demos for good
    -> `utd` policy updates per env step of that episode (uniform batches from the buffer)
No reward and no success value reaches the learner: episodes run to the task horizon, the rollout files carry
no success, and success is read only by the evaluation every `eval_every` env steps.

The online-trained policy is written to <out>/policy.pt at the end (an ordinary policy checkpoint); with
`ema_decay` > 0 that is the weight average, which is also the policy that acts and is evaluated.
Resumable: every finished episode is written to <out>/buffer/ as an episode file, and a checkpoint (policy,
optimizer, counters, RNG states, the list of buffer files) is written atomically every `checkpoint_every`
episodes. `resume=True` restores the checkpoint and drops episodes written after it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from hinflow.compute import Device, Precision, choose_precision, resolve_device, threads_for, to_device
from hinflow.data.augment import AugmentConfig
from hinflow.data.collect import check_task_variant, episode_data
from hinflow.data.datasets import load_episodes
from hinflow.data.hdf5 import write_episode
from hinflow.data.replay import ReplayBuffer
from hinflow.envs import make_env
from hinflow.errors import check_at_least, check_positive, check_within
from hinflow.options import MaybeInt, MaybePath
from hinflow.policy.checkpoint import load_policy
from hinflow.resume import STATE_FILE, interrupted, stop_if_interrupted
from hinflow.runlog import RunLogger, write_config
from hinflow.tasks import get_task
from hinflow.tracking import make_tracker
from hinflow.tracking.factory import TrackerName
from hinflow.tracking.label import default_samplers, label_episode
from hinflow.train.acting import OnlineActors, record_eval
from hinflow.train.online_checkpoint import check_online_out, export_policy, fresh_state, restore_online, save_online
from hinflow.train.pretrain import load_policy_demos, train_steps, unaugmented_loss


@dataclass
class OnlineConfig:
    policy: Path = Path("runs/pretrain/policy.pt")  # pretrained (BC on demos) flow-conditioned policy
    planner: MaybePath = None  # default: the planner recorded in the policy checkpoint; `oracle`: oracle flows
    demos: Path = Path("runs/data/place-sphere/demos")  # the demos, kept in the replay buffer for good
    out: Path = Path("runs/online")  # new folder (or one to --resume): checkpoint, buffer/, policy.pt, logs
    env_steps: int = 10_000  # env steps of the online phase (paper: 80k)
    utd: float = 0.5  # policy updates per env step (paper: 1)
    batch_size: int = 32  # samples per update (paper: 64)
    lr: float = 2e-4  # AdamW learning rate (constant)
    # Exponential moving average of the weights (decay per update; 0 = off). The averaged policy is the one that
    # acts online, is evaluated and is exported, so a single update's swing does not decide what is measured.
    # Not in the paper.
    ema_decay: float = 0.0  # per update; 0 = off
    weight_decay: float = 1e-4  # AdamW, as in pretraining
    grad_clip: float = 100.0  # max gradient norm, as in pretraining
    noise_std: float = 0.1  # Gaussian exploration noise on every action dimension (paper: 0.1)
    gripper_flip_prob: float = 0.0  # per step, flip the gripper command and hold it (extra gripper exploration)
    # Sticky gripper: after the noisy gripper command changes sign, hold it this many steps. None = the task's
    # default (TaskSpec.sticky_gripper: 5 on LIBERO, 0 on ManiSkill, as in the paper).
    sticky_gripper: MaybeInt = None  # steps (default: the task's)
    gripper_hold: int = 10  # steps a flipped gripper command is held
    # The paper's flow-perturbation study: the planner's flows bent by Gaussian noise of this many pixels (at 128 px)
    # while acting and evaluating, never in the hindsight labels (HinFlowAgent.perturbation). 0 = off.
    flow_noise: float = 0.0  # pixels at 128 px
    tracker: TrackerName = "gt"  # relabels rollouts: simulator ground truth, or a video tracker (lk, cotracker)
    tracker_checkpoint: MaybePath = None  # CoTracker3 checkpoint file for tracker="cotracker"
    env_workers: int = 0  # >0: episodes run in worker processes while the learner updates (hinflow.train.rollout_workers)
    seed_steps: int = 0  # env steps collected before the first update
    capacity: int = 80_000  # online steps kept (demos are extra and permanent)
    # Share of each batch drawn from the demos, the rest from the online episodes (not in the paper). 0 = uniform
    # over all steps, as in the paper, where the demos' share shrinks as online episodes arrive.
    demo_fraction: float = 0.0  # 0..1; 0 = uniform over all steps
    episode_steps: MaybeInt = None  # cap on online and evaluation episodes; default: the task's horizon (for tests)
    eval_every: int = 2500  # env steps between evaluations
    eval_episodes: int = 10  # episodes per evaluation (env seeds 0, 1, ...: the same each time)
    checkpoint_every: int = 1  # episodes
    seed: int = 0  # online episodes' env seeds, exploration noise, batches and augmentation
    threads: int = 0  # learner's torch threads; 0 = the cores free now, less one per env / eval worker
    device: Device = "auto"  # the learner's (and in-process acting's); env workers act on the CPU
    precision: Precision = "auto"  # bf16 autocast over fp32 weights; auto: bf16 only where measured faster
    resume: bool = False  # continue the run in --out from its last checkpoint
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # image and flow augmentation
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        check_at_least(self, 1, "env_steps", "batch_size", "eval_every", "eval_episodes", "checkpoint_every",
                       "capacity", "gripper_hold", "episode_steps", "sticky_gripper")
        check_at_least(self, 0, "env_workers", "seed_steps", "noise_std", "threads", "weight_decay", "flow_noise")
        check_positive(self, "utd", "lr", "grad_clip")
        check_within(self, "ema_decay", 0, 1, high_open=True)
        check_within(self, "gripper_flip_prob", 0, 1)
        check_within(self, "demo_fraction", 0, 1)


def relabel_in_hindsight(ep, spec, body_names, samplers, tracker, rng, env_image_size: int, image_size: int,
                         point_sets: int = 1):
    """A finished rollout -> an episode record whose flows are the ones it achieved (tracker), at the policy's
    resolution, with its success flags erased so nothing downstream can learn from them. `point_sets` query-point
    draws per step, like the demos (label_clip)."""
    flows = label_episode(ep.observations, samplers, tracker, rng, sets=point_sets)
    data = episode_data(ep, spec, body_names, flows, "rollouts", env_image_size)
    data.success = np.zeros_like(data.success)
    data.success_recorded = False
    return load_episodes([data], image_size)[0]


def weight_average(policy, decay: float):
    """The exponential moving average of the policy's weights (None for decay 0)."""
    if decay == 0:
        return None
    return AveragedModel(policy, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)


def online(cfg: OnlineConfig) -> dict:
    torch.set_num_threads(threads_for(1 + cfg.env_workers + (cfg.env_workers > 0), cfg.threads))
    device = resolve_device(cfg.device)
    out, buf_dir = Path(cfg.out), Path(cfg.out) / "buffer"
    resuming = check_online_out(out, cfg)

    # -- setup: pretrained policy, frozen planner, env, relabelling, buffer with the demos -----------
    policy, pre = load_policy(cfg.policy)
    policy.to(device)
    pcfg = policy.cfg
    ema = weight_average(policy, cfg.ema_decay)
    acting = policy if ema is None else ema.module  # the weights that act, are evaluated and exported
    spec = get_task(pre["task"])
    check_task_variant(cfg.demos, spec.name)  # before any env or worker starts
    sticky = spec.sticky_gripper if cfg.sticky_gripper is None else cfg.sticky_gripper
    env = make_env(spec.name, image_size=pre["env_image_size"])
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    torch.manual_seed(cfg.seed)
    actors = OnlineActors(cfg.policy, cfg.planner, pre, env, acting, device,
                          dict(noise_std=cfg.noise_std, gripper_flip_prob=cfg.gripper_flip_prob,
                               gripper_hold=cfg.gripper_hold, sticky_gripper=sticky, flow_noise=cfg.flow_noise),
                          cfg.seed, cfg.env_workers, cfg.episode_steps, rng)
    relabel_samplers = default_samplers(spec, env.body_names, env.image_size)
    tracker = make_tracker(cfg.tracker, cfg.tracker_checkpoint)
    buffer = ReplayBuffer(cfg.capacity, pcfg.frame_stack, pcfg.flow_len, pcfg.chunk, seed=cfg.seed,
                          demo_fraction=cfg.demo_fraction)
    # the demos as pretraining gave them (with demo_flows exact+planner also with the planner's flows)
    for demo in load_policy_demos(cfg.demos, pre["method"], pre.get("demo_flows", "exact"), pre["planner"],
                                  pcfg.image_size)[0]:
        buffer.add_demo(demo)
    point_sets = max(d.views["third"].point_sets for d in buffer.demos)  # rollouts are labelled like the demos
    write_config(out, cfg)  # the run's folder is made once its policy, planner and demos have loaded
    buf_dir.mkdir(parents=True, exist_ok=True)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    state = restore_online(out, policy, opt, ema, rng, gen, buffer) if resuming else fresh_state()

    def save():
        save_online(out, cfg, state, policy, opt, ema, rng, gen, buffer, pre, spec.name)
        saved["env_steps"] = state["env_steps"]

    def run_eval():
        t = time.perf_counter()
        res = actors.evaluate(cfg.eval_episodes)
        state["history"].append({"env_steps": state["env_steps"], "updates": state["updates"], **res})
        log.scalars({"success_rate": res["success_rate"], "episode_steps": res["mean_steps"]}, state["env_steps"], "eval/")
        record_eval(out, state["history"], f"HinFlow online, {spec.name}")
        state["next_eval"] = state["env_steps"] + cfg.eval_every
        timing["eval_s"] += time.perf_counter() - t

    # -- the loop ---------------------------------------------------------------------------------
    resumed_at = state["env_steps"] if cfg.resume else None
    evaluated = {h["env_steps"] for h in state["history"]}
    # an evaluation logged after the checkpoint at its step is redone on resume: its rows go with it
    log = RunLogger(out, resume_step=resumed_at,
                    drop=lambda step, tag: tag.startswith("eval/") and step == resumed_at and step not in evaluated,
                    config=cfg)
    saved = {"env_steps": state["env_steps"] if (out / STATE_FILE).exists() else None}
    # decided once, on the first real batch; a resumed run keeps it unless told otherwise
    precision = state.get("precision") if cfg.precision == "auto" else None
    timing = {"act_env_s": 0.0, "relabel_s": 0.0, "update_s": 0.0, "eval_s": 0.0}
    policy.train()
    bar = tqdm(total=cfg.env_steps, initial=state["env_steps"], desc="online", unit="step", disable=not cfg.progress)
    try:
        while state["env_steps"] < cfg.env_steps:
            stop_if_interrupted()
            if state["env_steps"] >= state["next_eval"]:
                run_eval()
                bar.set_postfix(success=state["history"][-1]["success_rate"])

            # 1. roll out the hierarchical policy with exploration noise, to the horizon (here or in a worker)
            t = time.perf_counter()
            ep = actors.episode(state["episodes"])
            timing["act_env_s"] += time.perf_counter() - t

            # 2. hindsight relabelling: the flows this episode actually achieved
            t = time.perf_counter()
            data = relabel_in_hindsight(ep, spec, env.body_names, relabel_samplers, tracker, rng, env.image_size,
                                        pcfg.image_size, point_sets)
            name = f"rollout_{state['episodes']:05d}.h5"
            write_episode(buf_dir / name, data)
            state["buffer_files"].append(name)
            for _ in buffer.add(data):  # buffer_files runs parallel to buffer.online, oldest first
                (buf_dir / state["buffer_files"].pop(0)).unlink(missing_ok=True)
            timing["relabel_s"] += time.perf_counter() - t
            state["env_steps"] += len(ep)
            state["episodes"] += 1
            bar.update(len(ep))

            # 3. imitate the relabelled experience
            t = time.perf_counter()
            if state["env_steps"] >= cfg.seed_steps:
                n = int(round(cfg.utd * len(ep)))
                if precision is None:  # decided on the first real batch (the buffer's RNG is left as it was)
                    precision = choose_precision(cfg.precision, device, policy, unaugmented_loss,
                                                 to_device(buffer.peek_batch(cfg.batch_size), device))
                    state["precision"] = precision
                loss = train_steps(policy, opt, None, buffer.batches(n, cfg.batch_size), cfg.augment, gen, cfg.grad_clip,
                                   ema=ema, device=device, precision=precision, step0=state["updates"],
                                   what="online")
                state["updates"] += n
                if loss is not None:
                    log.scalars({"action_mse": loss.item()}, state["env_steps"], "losses/")
            timing["update_s"] += time.perf_counter() - t
            # rollout_success (the noisy training episode's, read from the simulator) is only logged, like
            # CleanRL's episodic return: the relabelled episode the learner sees carries no success flag
            log.scalars({"buffer_steps": len(buffer), "updates": state["updates"], "episodes": state["episodes"],
                         "rollout_success": float(ep.succeeded)}, state["env_steps"], "charts/")
            if state["episodes"] % cfg.checkpoint_every == 0:
                save()
        actors.stop_rollouts()  # their in-flight episodes are past the budget: free the cores for the evaluation
        if not (state["history"] and state["history"][-1]["env_steps"] == state["env_steps"]):  # once per step count
            run_eval()
    except KeyboardInterrupt:
        bar.close()
        log.close()
        raise interrupted("online", f"env step {state['env_steps']} of {cfg.env_steps}",
                          saved["env_steps"] is not None and f"env step {saved['env_steps']}", out) from None
    finally:  # also on errors: stop the workers and drop their in-flight episodes
        actors.close()
    bar.close()
    save()
    export_policy(out / STATE_FILE, out / "policy.pt")
    log.close()
    env.close()
    hist = state["history"]
    summary = {"success_start": hist[0]["success_rate"], "success_end": hist[-1]["success_rate"],
               "env_steps": state["env_steps"], "updates": state["updates"], "episodes": state["episodes"],
               "history": [{k: h[k] for k in ("env_steps", "updates", "success_rate")} for h in hist], "timing": timing,
               "device": device.type, "precision": precision or "fp32", "threads": torch.get_num_threads()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
