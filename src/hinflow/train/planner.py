"""Train the flow planner on action-free videos (CleanRL-style: one loop, top to bottom)."""
from __future__ import annotations

import itertools
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import default_collate
from tqdm import tqdm

from hinflow.compute import (
    Device,
    Precision,
    autocast,
    choose_precision,
    cpu_name,
    cpu_state_dict,
    free_cores,
    resolve_device,
    seconds_per_update,
    threads_for,
    to_device,
)
from hinflow.data.augment import AugmentConfig, augment
from hinflow.data.datasets import PlannerDataset, load_episodes
from hinflow.data.hdf5 import episode_files, open_episode
from hinflow.errors import HinflowError, check_at_least, check_positive, check_within
from hinflow.guards import check_loss
from hinflow.options import MaybeFloat, MaybeInt, MaybePath
from hinflow.planner.checkpoint import load_planner
from hinflow.planner.evaluate import evaluate_planner
from hinflow.planner.events import evaluate_events, has_event_metrics
from hinflow.planner.folder import NETWORK, WEIGHTS_FILE, is_planner_folder, read_planner_config, sha256
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
from hinflow.resume import (
    STATE_FILE,
    interrupted,
    open_stage,
    restore_training_state,
    resumable_loader,
    sample_order,
    save_training_state,
    stop_if_interrupted,
)
from hinflow.runlog import RunLogger, provenance, read_config, save_checkpoint, write_config
from hinflow.tasks import TASKS


@dataclass
class TrainPlannerConfig:
    data: tuple[Path, ...] = (Path("runs/data/place-sphere/videos"),)  # folders of video episodes
    out: Path = Path("runs/planner")  # new folder for planner.pt, planner_eval.json, config.json, logs
    steps: int = 18_000  # updates (51 min on one core of an AMX Xeon at 128 px in bf16; docs/performance.md)
    # size --steps to this many minutes of updates instead, from a timing of the model's update on this machine as
    # loaded at the start (loading and evaluation not counted); a resumed stage keeps the steps it was sized to
    minutes: MaybeFloat = None
    batch_size: int = 32  # samples per update
    lr: float = 5e-4  # AdamW peak learning rate (linear warm-up, then cosine to 0)
    weight_decay: float = 1e-4  # AdamW
    warmup: int = 100  # updates of linear learning-rate warm-up
    grad_clip: float = 10.0  # max gradient norm
    val_fraction: float = 0.1  # episodes held out for the accuracy table
    max_episodes: MaybeInt = None  # use only the first N episodes (default: all)
    log_every: int = 50  # updates between logged losses
    checkpoint_every: int = 1000  # updates between training-state checkpoints (what --resume continues from)
    resume: bool = False  # continue the stage in --out from its last checkpoint, to the same weights
    seed: int = 0  # weights, the held-out split, data order and augmentation
    threads: int = 0  # torch threads; 0 = the cores free now (hinflow.compute.threads_for)
    device: Device = "auto"  # auto: CUDA when torch sees a GPU, else the CPU
    precision: Precision = "auto"  # bf16 autocast over fp32 weights; auto: bf16 only where measured faster
    loader_workers: int = 0  # processes preparing batches ahead of the learner (for a GPU learner)
    # held-out scripted-expert episodes, simulated after training, for the gripper-event metrics (errors near each
    # grasp and release, event discrimination; hinflow.planner.events); simulated tasks; 0 = none
    event_episodes: int = 0
    # start from this planner's weights (a planner.pt or planner folder, e.g. a shipped one) instead of random ones:
    # fine-tuning on more or other videos; its network options must be its own (training-only ones may differ)
    init: MaybePath = None
    # The first N steps of every episode drawn --start-repeat times as often. There the arm heads for an object from
    # where it starts, a motion that depends on where the object is, and a planner fitted to every step alike
    # predicts that motion worst (benchmarks/planner_first_plan.py); 0 = every step alike (the paper, ATM)
    start_steps: int = 0
    start_repeat: int = 5  # how many times as often those steps are drawn
    model: PlannerConfig = field(default_factory=PlannerConfig)  # the track transformer
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # image augmentation (tracks move along)
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        check_at_least(self, 1, "steps", "batch_size", "log_every", "checkpoint_every", "max_episodes", "start_repeat")
        check_at_least(self, 0, "warmup", "threads", "loader_workers", "weight_decay", "event_episodes", "start_steps")
        check_at_least(self.model, 1, "frames")
        check_positive(self, "lr", "grad_clip", "minutes")
        check_within(self, "val_fraction", 0, 1, high_open=True)


def init_weights(path, model_cfg: PlannerConfig) -> dict:
    """A trained planner's weights for a network of `model_cfg`; one line naming the difference where its network
    is another."""
    try:
        source = load_planner(path)
    except (HinflowError, OSError) as e:
        raise HinflowError(f"--init {path}: {e}") from None
    if not isinstance(source, TrackTransformer):
        raise HinflowError(f"--init {path}: not a trained planner (a planner.pt or a planner folder)")
    differ = [f"--{k.replace('_', '-')} {getattr(model_cfg, k)} (its {getattr(source.cfg, k)})" for k in NETWORK
              if getattr(model_cfg, k) != getattr(source.cfg, k)]
    if differ or source.cfg.num_tasks != model_cfg.num_tasks:
        raise HinflowError(f"--init {path}: its network differs from the one configured: "
                           f"{', '.join(differ) or 'the number of task embeddings'}; give its own --model options")
    return source.state_dict()


def init_record(path) -> dict:
    """What a fine-tune started from, kept in its records: the path, the weights' sha256 and, for a shipped planner,
    its card (how it was made), so the provenance survives that folder being replaced later."""
    from hinflow.planner.shipped import CARD_FILE, read_card
    from hinflow.runlog import load_checkpoint

    path = Path(path)
    folder = is_planner_folder(path)
    weights = path / WEIGHTS_FILE if folder else path
    card = read_card(path) if (path / CARD_FILE).is_file() else None
    # the updates behind those weights, as the planner itself records them
    steps = read_planner_config(path).get("steps") if folder else load_checkpoint(path, "planner").get("step")
    return {"path": str(path), "sha256": sha256(weights), "steps": steps, "card": card}


def _augmented(batch: dict, cfg: TrainPlannerConfig, gen) -> dict:
    """The planner's training input: images to [0, 1], shifted and colour-jittered with the tracks moved along."""
    img, (pts, trk) = augment(batch["image"].float() / 255.0, [batch["points"], batch["tracks"]],
                              cfg.augment if gen is not None else AugmentConfig(augment=False), gen)
    return dict(batch, image=img, points=pts, tracks=trk)


class WaitTimer:
    """Wraps a batch iterator and adds up the seconds the learner waited for it: a loader that keeps up costs
    the learner next to nothing; one that starves it shows here."""

    def __init__(self, batches):
        self.batches, self.seconds = iter(batches), 0.0

    def __iter__(self):
        return self

    def __next__(self):
        t = time.perf_counter()
        try:
            return next(self.batches)
        finally:
            self.seconds += time.perf_counter() - t


def split_episodes(files: list, val_fraction: float, seed: int):
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(files))
    n_val = max(1, int(round(val_fraction * len(files)))) if len(files) > 1 else 0
    return [files[i] for i in sorted(order[n_val:])], [files[i] for i in sorted(order[:n_val])]


# What a resumed planner training may change: where and how fast it computes, how often it logs and checkpoints.
RESUME_MAY_DIFFER = {"threads", "device", "precision", "loader_workers", "progress", "resume", "log_every",
                     "checkpoint_every"}


def sized_steps(cfg: TrainPlannerConfig, model: TrackTransformer, batch: dict, device, precision: str) -> dict:
    """How many updates fit `cfg.minutes` here: one update of `model` on `batch` (augmentation included) timed on
    the machine as loaded now."""
    gen = torch.Generator().manual_seed(cfg.seed + 2)  # its own stream: training's augmentation is untouched
    s = seconds_per_update(model, lambda m, b: m.loss(_augmented(b, cfg, gen))[0], batch, device, precision)
    return {"minutes": cfg.minutes, "measured_s_per_update": s, "steps": max(1, int(cfg.minutes * 60 / s))}


def train_planner(cfg: TrainPlannerConfig) -> dict:
    wall0 = time.perf_counter()  # the stage's wall time: loading the videos included
    # a stage sized by --minutes records the steps it was sized to; resumed, it keeps them
    may_differ = RESUME_MAY_DIFFER | ({"steps"} if cfg.minutes is not None else set())
    resumed = open_stage(cfg.out, cfg, "planner", "planner.pt", "planner-state", may_differ, ("data",))
    sizing = None
    if cfg.resume and cfg.minutes is not None and (old := read_config(cfg.out)) is not None:
        cfg, sizing = replace(cfg, steps=int(old["steps"])), {"minutes": cfg.minutes, "steps": int(old["steps"]),
                                                               "kept_from": "config.json"}
    torch.manual_seed(cfg.seed)
    device = resolve_device(cfg.device)
    busy = (os.cpu_count() or 1) - free_cores()  # read before this process loads the machine itself
    made = provenance()  # the code that runs, read now: the checkout may move on during a long training
    torch.set_num_threads(threads_for(1, cfg.threads))
    files = [p for folder in cfg.data for p in episode_files(folder)][: cfg.max_episodes]
    if not files:
        raise HinflowError(f"no episode files in {', '.join(map(str, cfg.data))}")
    with open_episode(files[0]) as f:  # before loading every video: the planner predicts the tracks the data holds
        data_horizon = int(f["root"].attrs["flow_horizon"])
    if cfg.model.horizon != data_horizon:
        raise HinflowError(f"--horizon {cfg.model.horizon}: the planner predicts the {data_horizon} future steps the "
                           f"data's tracks hold ({files[0]}); give --horizon {data_horizon}")
    try:
        TrackTransformer(cfg.model)  # its own shape checks, before any data is loaded
    except ValueError as e:
        raise HinflowError(f"planner config: {e}") from None
    model_cfg = replace(cfg.model, num_tasks=max(cfg.model.num_tasks, len(TASKS)))
    # resumed, the stage's own checkpoint holds the fine-tuned weights
    start = init_weights(cfg.init, model_cfg) if cfg.init is not None and not resumed else None
    init = init_record(cfg.init) if cfg.init is not None else None
    train_files, val_files = split_episodes(files, cfg.val_fraction, cfg.seed)
    train_eps = load_episodes(train_files, cfg.model.image_size)
    val_eps = load_episodes(val_files, cfg.model.image_size)
    model = TrackTransformer(model_cfg)
    if start is not None:
        model.load_state_dict(start)
    model = model.to(device)
    train_ds = PlannerDataset(train_eps, frames=cfg.model.frames, start_steps=cfg.start_steps,
                              start_repeat=cfg.start_repeat)
    # a batch of training samples to time updates on (--precision auto, --minutes)
    probe = to_device(default_collate([train_ds[i] for i in sample_order(len(train_ds), 1, cfg.batch_size, cfg.seed)]),
                      device)
    if resumed:
        precision = resumed["precision"]
    else:
        precision = choose_precision(cfg.precision, device, model,
                                     lambda m, b: m.loss(_augmented(b, cfg, gen=None))[0], probe)
    if cfg.minutes is not None and sizing is None:
        sizing = sized_steps(cfg, model, probe, device, precision)
        cfg = replace(cfg, steps=sizing["steps"])
        print(f"[hinflow] train-planner --minutes {cfg.minutes:g}: {sizing['measured_s_per_update']:.3f} s per "
              f"update ({precision}) -> --steps {cfg.steps}", file=sys.stderr, flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / cfg.warmup) * 0.5 * (1 + np.cos(np.pi * min(s, cfg.steps) / cfg.steps)))
    step0 = resumed["step"] if resumed else 0
    loader = resumable_loader(train_ds, cfg.steps, cfg.batch_size, cfg.seed, step0, device, cfg.loader_workers)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    batches = WaitTimer(loader)
    first = to_device(next(batches), device)
    batches.seconds = 0.0  # the first batch includes starting the loader's workers, before the clock starts
    if resumed:
        precision = restore_training_state(resumed, model, opt, sched, gen, cfg.precision)
    write_config(cfg.out, cfg)
    log = RunLogger(cfg.out, resume_step=step0 if cfg.resume else None, config=cfg)  # the folder was checked first
    if device.type == "cpu" and busy and cfg.progress:
        # compute-bound: beside other jobs each update takes several times as long (docs/performance.md)
        print(f"[hinflow] train-planner: {busy} of {os.cpu_count()} cores were busy at the start; a CPU planner "
              f"trains several times slower beside other jobs: train it alone (docs/performance.md#training-a-planner)",
              file=sys.stderr, flush=True)
    model.train()
    t0 = time.perf_counter()
    bar = tqdm(itertools.chain([first], batches), total=cfg.steps, initial=step0,
               desc=f"train planner ({device.type}, {precision})", unit="step", disable=not cfg.progress)
    saved, step = (step0 if resumed else None), step0
    try:
        for step, batch in enumerate(bar, start=step0 + 1):
            stop_if_interrupted()
            batch = _augmented(to_device(batch, device), cfg, gen)
            with autocast(device, precision):
                loss, info = model.loss(batch)
            check_loss(loss, step, "train-planner")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            sched.step()
            if step % cfg.log_every == 0 or step == cfg.steps:
                log.scalars({"total": loss.item(), "track": info["track"], "image": info["image"]}, step, "losses/")
                elapsed = time.perf_counter() - t0
                log.scalars({"lr": sched.get_last_lr()[0], "updates_per_s": (step - step0) / elapsed,
                             "data_wait_fraction": batches.seconds / elapsed}, step, "charts/")
                bar.set_postfix(track_px=f"{np.sqrt(info['track']) * 128:.2f}")
            if step % cfg.checkpoint_every == 0 and step < cfg.steps:
                save_training_state(cfg.out / STATE_FILE, "planner-state", step, model, opt, sched, gen, precision)
                saved = step
    except KeyboardInterrupt:
        bar.close()
        log.close()
        raise interrupted("train-planner", f"update {step + 1} of {cfg.steps}", saved and f"update {saved}",
                          cfg.out) from None
    bar.close()
    train_s = time.perf_counter() - t0
    ckpt = save_checkpoint(cfg.out / "planner.pt", {"kind": "planner", "config": asdict(model_cfg),
                                                    "state_dict": cpu_state_dict(model), "step": cfg.steps,
                                                    "tasks": sorted({ep.task for ep in train_eps + val_eps})})
    (cfg.out / STATE_FILE).unlink(missing_ok=True)  # the finished planner supersedes the training state
    result = {"wall_s_to_checkpoint": time.perf_counter() - wall0, "train_s": train_s, "s_per_update": train_s / max(cfg.steps - step0, 1), "steps": cfg.steps,
              "data_wait_s": batches.seconds,  # of train_s, waiting for batches
              "resumed_at": step0 if cfg.resume else None, "sized": sizing,
              "device": device.type, "precision": precision, "threads": torch.get_num_threads(),
              "train_episodes": len(train_files), "val_episodes": len(val_files), "checkpoint": str(ckpt),
              "cpu": cpu_name(), "cores_busy_at_start": busy, **({"init": init} if init else {}), **made}
    if val_eps:
        result["eval"] = evaluate_planner(model, PlannerDataset(val_eps, frames=cfg.model.frames))
        for name, m in result["eval"].items():
            if name in ("by_view", "first_steps"):
                for view, refs in ((v, r) for v, r in m.items() if isinstance(r, dict)):
                    for ref, metrics in refs.items():
                        log.scalars(metrics, cfg.steps, f"eval/{'first_steps/' * (name == 'first_steps')}{view}/{ref}/")
            elif isinstance(m, dict):
                log.scalars(m, cfg.steps, f"eval/{name}/")
    if cfg.event_episodes:
        result["events"] = {task: evaluate_events(model.eval(), task, cfg.event_episodes) if has_event_metrics(task)
                            else {"skipped": "the event metrics simulate ManiSkill and LIBERO tasks"}
                            for task in sorted({ep.task for ep in train_eps + val_eps})}
        for task, ev in result["events"].items():
            if ev.get("discrimination") is not None:
                log.scalars({"discrimination": ev["discrimination"]}, cfg.steps, f"eval/events/{task}/")
    log.close()
    result["wall_s"] = time.perf_counter() - wall0  # loading, training and the evaluations
    (cfg.out / "planner_eval.json").write_text(json.dumps(result, indent=2) + "\n")
    return result
