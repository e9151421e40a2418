"""Pretrain a (flow-conditioned) policy by behaviour cloning on the action-labelled demos.

One loop, top to bottom: load demos -> (ATM (grid): replace flows with planner predictions) -> augment each
view with its flows -> MSE on the action chunk -> AdamW + cosine schedule -> checkpoint.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from tqdm import tqdm

from hinflow.compute import Device, Precision, autocast, choose_precision, resolve_device, threads_for, to_device
from hinflow.data.augment import AugmentConfig, augment, flow_drift, flow_noise
from hinflow.data.datasets import PolicyDataset, load_episodes
from hinflow.errors import HinflowError, check_at_least, check_positive
from hinflow.guards import check_loss
from hinflow.methods import PretrainMethod, get_method
from hinflow.options import MaybeInt, MaybePath
from hinflow.planner.checkpoint import load_planner
from hinflow.policy.checkpoint import policy_record
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy
from hinflow.resume import (
    STATE_FILE,
    interrupted,
    open_stage,
    restore_training_state,
    resumable_loader,
    save_training_state,
    stop_if_interrupted,
)
from hinflow.runlog import RunLogger, save_checkpoint, write_config
from hinflow.train.planner_flows import DemoFlows, with_planner_copies, with_planner_flows


@dataclass
class PretrainConfig:
    demos: Path = Path("runs/data/place-sphere/demos")  # folder of demo episodes (collect --kind demos)
    method: PretrainMethod = "hinflow"  # which flows the policy reads, if any
    planner: MaybePath = None  # needed by atm-grid (it trains on predicted flows) and by demo_flows exact+planner
    # exact: the demos' flows as tracked. exact+planner: each demo also a second time with the planner's flows from
    # the same query points, so the policy learns the demo's actions from flows as imprecise as those it acts on.
    demo_flows: DemoFlows = "exact"
    out: Path = Path("runs/pretrain")  # new folder for policy.pt, config.json, metrics.csv, tb/
    steps: int = 3000  # updates (paper: 10k)
    batch_size: int = 32  # samples per update (paper: 64)
    lr: float = 5e-4  # AdamW learning rate, cosine-annealed to 0
    weight_decay: float = 1e-4  # AdamW
    grad_clip: float = 100.0  # max gradient norm
    max_demos: MaybeInt = None  # use only the first N demos (default: all)
    frame_stack: MaybeInt = None  # default: the method's
    flow_len: MaybeInt = None  # default: the method's (hinflow 8, ATM 16)
    log_every: int = 50  # updates between logged losses
    checkpoint_every: int = 500  # updates between training-state checkpoints (what --resume continues from)
    resume: bool = False  # continue the stage in --out from its last checkpoint, to the same weights
    seed: int = 0  # weights, data order and augmentation
    threads: int = 0  # torch threads; 0 = the cores free now (hinflow.compute.threads_for)
    device: Device = "auto"  # auto: CUDA when torch sees a GPU, else the CPU
    precision: Precision = "auto"  # bf16 autocast over fp32 weights; auto: bf16 only where measured faster
    loader_workers: int = 0  # processes preparing batches ahead of the learner (for a GPU learner)
    policy: PolicyConfig = field(default_factory=PolicyConfig)  # the policy network
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # image and flow augmentation
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        check_at_least(self, 1, "steps", "batch_size", "log_every", "checkpoint_every", "max_demos", "frame_stack",
                       "flow_len")
        check_at_least(self, 0, "threads", "loader_workers", "weight_decay")
        check_positive(self, "lr", "grad_clip")
        if self.demo_flows != "exact":
            m = get_method(self.method)
            if not m.use_flows or m.train_flows == "planner":
                raise HinflowError(f"--demo-flows {self.demo_flows} is for methods trained on tracked flows, "
                                   f"not {m.name}")
            if self.planner is None:
                raise HinflowError(f"--demo-flows {self.demo_flows} gives the demos the planner's flows too: "
                                   "pass --planner PATH")


def policy_config_for(method_name: str, base: PolicyConfig, frame_stack: int | None = None,
                      flow_len: int | None = None) -> PolicyConfig:
    m = get_method(method_name)
    return replace(base, use_flows=m.use_flows, flow_len=flow_len or m.flow_len, frame_stack=frame_stack or m.frame_stack)


def fit_to_data(pcfg: PolicyConfig, demos) -> PolicyConfig:
    """Sizes the data decides: query points per view, proprio width (ManiSkill 8, LIBERO 9), action width
    (translation + the task's rotation DoFs + gripper)."""
    ep = demos[0]
    third = ep.views["third"]
    return replace(pcfg, points_per_view=third.tracks.shape[2] // third.point_sets, proprio_dim=ep.proprio.shape[-1],
                   action_dim=ep.actions.shape[-1] if ep.actions is not None else pcfg.action_dim)


def load_policy_demos(folder, method: PretrainMethod, demo_flows: DemoFlows = "exact", planner=None,
                      image_size: int | None = None, max_demos: int | None = None) -> tuple[list, int]:
    """The demo episodes a policy of `method` learns from (pretraining, and the online phase's buffer), and how many
    demos they come from: ATM (grid)'s with the planner's grid flows; with `demo_flows` exact+planner each demo
    twice, with its exact flows and with the planner's (hinflow.train.planner_flows)."""
    method = get_method(method)
    needs_planner = method.train_flows == "planner" or demo_flows != "exact"
    # the planner reads the recorded frames, the policy its own resolution
    demos = load_episodes(folder, None if needs_planner else image_size, max_demos)
    if not demos:
        raise HinflowError(f"{folder}: no demo episodes")
    if any(d.actions is None for d in demos):
        raise HinflowError(f"{folder}: holds action-free videos, not demos (pretraining needs actions)")
    n_demos = len(demos)
    if needs_planner and planner is None:
        raise HinflowError(f"method {method.name} with demo flows {demo_flows} needs the planner: pass --planner PATH")
    if method.train_flows == "planner":
        demos = with_planner_flows(demos, load_planner(planner))
    if demo_flows != "exact":
        demos = demos + with_planner_copies(demos, load_planner(planner))
    if needs_planner:
        demos = load_episodes(demos, image_size)
    return demos, n_demos


def augment_policy_batch(batch: dict, cfg: AugmentConfig, gen: torch.Generator) -> dict:
    """Augment each view's frame stack together with that view's flows."""
    images = batch["images"].float() / 255.0
    views, flows = [], []
    for v in range(images.shape[1]):
        img, (fl,) = augment(images[:, v], [batch["flows"][:, v]], cfg, gen)
        views.append(img)
        flows.append(fl)
    flows = flow_noise(torch.stack(flows, 1), cfg.flow_noise_px if cfg.augment else 0.0, gen)
    flows = flow_drift(flows, cfg.flow_drift_px if cfg.augment else 0.0, gen)
    return dict(batch, images=torch.stack(views, 1), flows=flows)


def unaugmented_loss(policy, batch: dict) -> torch.Tensor:
    """The policy's loss on a batch as training sees it, without augmentation (to time an update)."""
    return policy(augment_policy_batch(batch, AugmentConfig(augment=False), None))[0]


def train_steps(policy, opt, sched, batches, cfg_aug, gen, grad_clip, log=None, log_every=50, step0=0, bar=None,
                ema=None, device: torch.device = torch.device("cpu"), precision: str = "fp32", what: str = "training",
                on_update=None):
    """The update loop shared by pretraining and the online phase. Returns the last loss.
    `ema`: a torch.optim.swa_utils.AveragedModel of `policy`, updated after every optimizer step.
    Batches move to `device` before augmentation; the forward pass runs under `precision` (hinflow.compute).
    `on_update(step)` runs after each finished update (pretraining checkpoints there)."""
    loss = None
    for i, batch in enumerate(batches, start=1):
        stop_if_interrupted()
        batch = augment_policy_batch(to_device(batch, device), cfg_aug, gen)
        with autocast(device, precision):
            loss, info = policy(batch)
        check_loss(loss, step0 + i, what)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), grad_clip)
        opt.step()
        if ema is not None:
            ema.update_parameters(policy)
        if sched is not None:
            sched.step()
        step = step0 + i
        if log is not None and step % log_every == 0:
            log.scalars({"action_mse": info["action_mse"]}, step, "losses/")
            if sched is not None:
                log.scalars({"lr": sched.get_last_lr()[0]}, step, "charts/")
        if bar is not None:
            bar.update(1)
        if on_update is not None:
            on_update(step)
    return loss


# What a resumed pretraining may change: where and how fast it computes, how often it logs and checkpoints.
RESUME_MAY_DIFFER = {"threads", "device", "precision", "loader_workers", "progress", "resume", "log_every",
                     "checkpoint_every"}


def pretrain(cfg: PretrainConfig) -> dict:
    method = get_method(cfg.method)
    resumed = open_stage(cfg.out, cfg, "pretraining", "policy.pt", "pretrain-state", RESUME_MAY_DIFFER,
                         ("demos", "planner"))
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(threads_for(1, cfg.threads))
    device = resolve_device(cfg.device)
    pcfg = policy_config_for(cfg.method, cfg.policy, cfg.frame_stack, cfg.flow_len)
    demos, n_demos = load_policy_demos(cfg.demos, cfg.method, cfg.demo_flows, cfg.planner, pcfg.image_size, cfg.max_demos)
    pcfg = fit_to_data(pcfg, demos)
    ds = PolicyDataset(demos, pcfg.frame_stack, pcfg.flow_len, pcfg.chunk)
    step0 = resumed["step"] if resumed else 0
    loader = resumable_loader(ds, cfg.steps, cfg.batch_size, cfg.seed, step0, device, cfg.loader_workers)
    policy = FlowPolicy(pcfg).to(device)
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.steps)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    batches = iter(loader)
    first = next(batches)
    if resumed:
        precision = restore_training_state(resumed, policy, opt, sched, gen, cfg.precision)
    else:
        precision = choose_precision(cfg.precision, device, policy, unaugmented_loss, to_device(first, device))
    write_config(cfg.out, cfg)
    log = RunLogger(cfg.out, resume_step=step0 if cfg.resume else None, config=cfg)
    saved = {"step": step0 if resumed else None, "now": step0}

    def checkpoint(step: int) -> None:
        saved["now"] = step
        if step % cfg.checkpoint_every == 0 and step < cfg.steps:
            save_training_state(cfg.out / STATE_FILE, "pretrain-state", step, policy, opt, sched, gen, precision)
            saved["step"] = step

    policy.train()
    t0 = time.perf_counter()
    try:
        with tqdm(total=cfg.steps, initial=step0, desc=f"pretrain {method.name} ({device.type}, {precision})",
                  unit="step", disable=not cfg.progress) as bar:
            loss = train_steps(policy, opt, sched, itertools.chain([first], batches), cfg.augment, gen, cfg.grad_clip,
                               log, cfg.log_every, step0=step0, bar=bar, device=device, precision=precision,
                               what="pretrain", on_update=checkpoint)
    except KeyboardInterrupt:
        log.close()
        raise interrupted("pretrain", f"update {saved['now'] + 1} of {cfg.steps}",
                          saved["step"] and f"update {saved['step']}", cfg.out) from None
    wall = time.perf_counter() - t0
    ckpt = save_checkpoint(cfg.out / "policy.pt", policy_record(
        pcfg, policy.state_dict(), method.name, demos[0].task, demos[0].task_id, demos[0].recorded_image_size,
        cfg.planner, demos[0].body_names, demos=n_demos, steps=cfg.steps,
        demo_flows=cfg.demo_flows))
    (cfg.out / STATE_FILE).unlink(missing_ok=True)  # the finished policy supersedes the training state
    log.close()
    done = cfg.steps - step0
    return {"checkpoint": str(ckpt), "train_s": wall, "s_per_update": wall / max(done, 1),
            "final_loss": loss.item() if loss is not None else None, "resumed_at": step0 if cfg.resume else None,
            "demos": n_demos, "device": device.type, "precision": precision, "threads": torch.get_num_threads()}
