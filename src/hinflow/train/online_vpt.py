"""Online VPT (the paper's baseline, §5.1), CleanRL-style: one loop, top to bottom.

    IDM (o_t, o_t+1 -> a_t) trained on the demos -> pseudo-labels the action-free videos
    -> a BC policy learns from demos + pseudo-labelled videos                          (= offline VPT)
    then every `iteration_steps` env steps:
    roll out the policy (+ noise) -> its own (o, a, o') join the IDM's data -> fine-tune the IDM
    -> relabel the videos -> fine-tune the policy on demos + relabelled videos -> evaluate
The IDM is the same network as the policy (two views, proprio, causal transformer over 2 frames), reading the
frame pair (t, t+1) and predicting one action; neither network reads flows. No reward or success is learnt
from; success is read only by the evaluation.

Resumable at iteration boundaries: each rollout is written to <out>/rollouts/ as it finishes, and after the first
fit and after every iteration a checkpoint (both networks and optimizers, the loop's counters and history, the RNG
streams, the names of the rollout files learnt from) is written atomically. `resume=True` continues from it, to
the same weights as an uninterrupted run; rollouts written after it are dropped and redone from the same seeds.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, default_collate
from tqdm import tqdm

from hinflow.agent import HinFlowAgent, with_exploration
from hinflow.agent.agent import make_query_samplers
from hinflow.compute import Device, Precision, choose_precision, cpu_state_dict, resolve_device, threads_for, to_device
from hinflow.data.augment import AugmentConfig
from hinflow.data.datasets import PolicyDataset, frame_inputs, load_episodes, random_batch
from hinflow.data.hdf5 import EpisodeData, ViewData, write_episode
from hinflow.envs import make_env
from hinflow.envs.rollout import run_episode
from hinflow.errors import HinflowError, check_at_least, check_positive
from hinflow.eval.rollouts import evaluate
from hinflow.methods import get_method
from hinflow.options import MaybeInt
from hinflow.policy.checkpoint import policy_record
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy
from hinflow.resume import (STATE_FILE, check_precision, interrupted, open_stage, rng_state, set_rng_state,
                             stop_if_interrupted)
from hinflow.runlog import RunLogger, save_checkpoint, write_config
from hinflow.tasks import get_task
from hinflow.train.acting import EVAL_SEED0, online_seed, record_eval
from hinflow.train.pretrain import fit_to_data, policy_config_for, train_steps, unaugmented_loss

START_POLICY = "policy_start.pt"  # the first fit (offline VPT): where the online phase starts
ROLLOUTS = "rollouts"  # <out>/rollouts/: the policy's own episodes, the IDM's online data
# What a resumed run may change: its length, where it computes, its progress bars.
RESUME_MAY_DIFFER = {"env_steps", "threads", "device", "precision", "progress", "resume"}


@dataclass
class OnlineVPTConfig:
    demos: Path = Path("runs/data/place-sphere/demos")  # action-labelled demos (train the IDM)
    videos: Path = Path("runs/data/place-sphere/videos")  # action-free videos (pseudo-labelled by the IDM)
    out: Path = Path("runs/online-vpt")  # new folder for the run
    max_videos: MaybeInt = None  # use only the first N videos (default: all)
    env_steps: int = 10_000  # online budget, as HinFlow's
    iteration_steps: int = 2500  # env steps between IDM/policy refits (and evaluations)
    idm_steps: int = 2000  # IDM training on the demos
    idm_finetune_steps: int = 500  # per iteration
    policy_steps: int = 3000  # BC on demos + pseudo-labelled videos
    policy_finetune_steps: int = 1000  # per iteration
    batch_size: int = 32  # samples per update
    lr: float = 5e-4  # AdamW learning rate of the first IDM and policy training
    finetune_lr: float = 2e-4  # AdamW learning rate of each online iteration's fine-tuning
    weight_decay: float = 1e-4  # AdamW
    grad_clip: float = 100.0  # max gradient norm
    noise_std: float = 0.1  # exploration noise on the rollouts, as HinFlow's
    episode_steps: MaybeInt = None  # cap on online and evaluation episodes; default: the task's horizon (for tests)
    eval_episodes: int = 10  # episodes per evaluation (env seeds 0, 1, ...)
    seed: int = 0  # weights, data order, exploration and online env seeds
    threads: int = 0  # torch threads; 0 = the cores free now (hinflow.compute.threads_for)
    device: Device = "auto"  # auto: CUDA when torch sees a GPU, else the CPU
    precision: Precision = "auto"  # bf16 autocast over fp32 weights; auto: bf16 only where measured faster
    policy: PolicyConfig = field(default_factory=PolicyConfig)  # the policy network (the IDM shares its encoder design)
    augment: AugmentConfig = field(default_factory=AugmentConfig)  # image augmentation
    progress: bool = True  # progress bars on stderr
    resume: bool = False  # continue the run in --out from its last checkpoint

    def __post_init__(self) -> None:
        check_at_least(self, 1, "env_steps", "iteration_steps", "idm_steps", "policy_steps", "batch_size",
                       "eval_episodes", "max_videos", "episode_steps")
        check_at_least(self, 0, "idm_finetune_steps", "policy_finetune_steps", "noise_std", "threads", "weight_decay")
        check_positive(self, "lr", "finetune_lr", "grad_clip")


class TransitionDataset(Dataset):
    """IDM items: frames (t, t+1) of both views and proprio -> a_t. The last step pairs the last frame with
    itself (episodes end holding still)."""

    def __init__(self, episodes, views=("third", "wrist")):
        self.episodes, self.views = episodes, list(views)
        self.index = [(e, t) for e, ep in enumerate(episodes) for t in range(ep.num_steps)]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        e, t = self.index[i]
        ep = self.episodes[e]
        frames = np.array([t, min(t + 1, ep.num_steps - 1)])
        item = {**frame_inputs(ep, self.views, frames), "flows": torch.zeros(len(self.views), 1, 1, 2)}  # no flows
        if ep.actions is not None:
            item["actions"] = torch.from_numpy(ep.actions[t : t + 1].astype(np.float32))
        return item


def idm_config(policy_cfg: PolicyConfig) -> PolicyConfig:
    return replace(policy_cfg, frame_stack=2, chunk=1, flow_len=0, points_per_view=1, use_flows=False)


def fit(model, opt, dataset, steps: int, batch_size: int, cfg_aug, gen, grad_clip, rng, desc: str = "fit",
        progress: bool = True, device: torch.device = torch.device("cpu"), precision: str = "fp32"
        ) -> tuple[float | None, str]:
    """`steps` updates; returns the last loss (None without updates) and the arithmetic used. `precision` fp32 |
    bf16, or auto | ... to be decided here on a batch drawn aside (rng is not advanced)."""
    if precision not in ("fp32", "bf16"):
        sample = to_device(random_batch(dataset, batch_size, np.random.default_rng(0)), device)
        precision = choose_precision(precision, device, model, unaugmented_loss, sample)
    batches = (random_batch(dataset, batch_size, rng) for _ in range(steps))
    model.train()
    with tqdm(total=steps, desc=desc, unit="step", leave=False, disable=not progress) as bar:
        loss = train_steps(model, opt, None, batches, cfg_aug, gen, grad_clip, bar=bar, device=device,
                           precision=precision, what=desc)
    model.eval()
    return (None if loss is None else loss.item()), precision


@torch.no_grad()
def pseudo_label(idm, videos, batch_size: int = 256) -> list:
    """Each video episode with the IDM's actions filled in (clipped to the action range)."""
    idm.eval()
    out = []
    for ep in videos:
        ds = TransitionDataset([ep])
        dev = idm.action_cls.device
        acts = [idm.predict_chunk(to_device(default_collate([ds[i] for i in range(s, min(s + batch_size, len(ds)))]),
                                            dev))[:, 0].float().cpu()
                for s in range(0, len(ds), batch_size)]
        out.append(replace(ep, actions=torch.cat(acts).numpy().clip(-1, 1)))
    return out


def online_vpt(cfg: OnlineVPTConfig) -> dict:
    torch.set_num_threads(threads_for(1, cfg.threads))
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    out = Path(cfg.out)
    if (out / STATE_FILE).exists() and (out / ROLLOUTS).is_dir() and not cfg.resume:
        raise HinflowError(f"{out} holds a stopped Online VPT run; pass --resume to continue it, or choose another --out")
    ck = open_stage(out, cfg, "Online VPT run", "summary.json", "online-vpt", RESUME_MAY_DIFFER, ("demos", "videos"))

    # -- setup: data, IDM on the demos, pseudo-labels, BC policy (= offline VPT) -------------------
    pcfg = policy_config_for("bc", cfg.policy)
    demos = load_episodes(cfg.demos, pcfg.image_size)
    if not demos or demos[0].actions is None:
        raise HinflowError(f"{cfg.demos}: no action-labelled demos")
    videos = load_episodes(cfg.videos, pcfg.image_size, cfg.max_videos)
    for ep in videos:  # segmentation is not needed here, and is most of a video file's memory
        for v in ep.views.values():
            v.seg = None
    pcfg = fit_to_data(pcfg, demos)
    spec = get_task(demos[0].task)
    write_config(out, cfg)  # the run's folder is made once its data have loaded
    idm, policy = FlowPolicy(idm_config(pcfg)).to(device), FlowPolicy(pcfg).to(device)
    idm_opt = torch.optim.AdamW(idm.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    pol_opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    rollout_dir = out / ROLLOUTS
    rollout_dir.mkdir(parents=True, exist_ok=True)
    state = {"env_steps": 0, "episodes": 0, "history": [], "idm_loss": [], "policy_loss": [], "rollout_files": []}
    timing = {"idm_s": 0.0, "label_s": 0.0, "policy_s": 0.0, "act_env_s": 0.0, "eval_s": 0.0}
    precision = {"IDM": cfg.precision, "policy": cfg.precision}  # auto: measured at a model's first fit, then kept
    if ck is not None:
        idm.load_state_dict(ck["idm"])
        policy.load_state_dict(ck["policy"])
        idm_opt.load_state_dict(ck["idm_optimizer"])  # with the fine-tuning learning rate, once set
        pol_opt.load_state_dict(ck["policy_optimizer"])
        state, timing = ck["state"], ck["timing"]
        precision = {k: check_precision(cfg.precision, v) for k, v in ck["precision"].items()}
    for p in sorted(rollout_dir.glob("*.h5")):  # rollouts finished after the checkpoint are redone
        if p.name not in state["rollout_files"]:
            p.unlink()
    rollouts = load_episodes([rollout_dir / name for name in state["rollout_files"]], pcfg.image_size)
    resumed_at = state["env_steps"] if ck is not None else (-1 if cfg.resume else None)
    log = RunLogger(out, config=cfg, resume_step=resumed_at)

    def refit(idm_steps: int, policy_steps: int) -> None:
        t = time.perf_counter()
        loss, precision["IDM"] = fit(idm, idm_opt, TransitionDataset(demos + rollouts), idm_steps, cfg.batch_size,
                                     cfg.augment, gen, cfg.grad_clip, rng, "IDM", cfg.progress, device,
                                     precision["IDM"])
        state["idm_loss"].append(loss)
        timing["idm_s"] += time.perf_counter() - t
        t = time.perf_counter()
        labelled = pseudo_label(idm, videos)
        timing["label_s"] += time.perf_counter() - t
        t = time.perf_counter()
        ds = PolicyDataset(demos + labelled, pcfg.frame_stack, pcfg.flow_len, pcfg.chunk)
        loss, precision["policy"] = fit(policy, pol_opt, ds, policy_steps, cfg.batch_size, cfg.augment, gen,
                                        cfg.grad_clip, rng, "policy", cfg.progress, device, precision["policy"])
        state["policy_loss"].append(loss)
        timing["policy_s"] += time.perf_counter() - t
        losses = {"idm_mse": state["idm_loss"][-1], "policy_mse": state["policy_loss"][-1]}
        log.scalars({k: v for k, v in losses.items() if v is not None}, state["env_steps"], "losses/")

    env = make_env(spec.name, image_size=demos[0].recorded_image_size or 128)
    samplers = make_query_samplers(get_method("bc"), spec, env.body_names, env.image_size)

    def actor(noise: float, seed: int):
        agent = HinFlowAgent(policy, None, samplers, demos[0].task_id, np.random.default_rng(seed), env.image_size)
        return with_exploration(agent, noise)

    def run_eval() -> None:
        t = time.perf_counter()
        res = evaluate(None, None, cfg.eval_episodes, EVAL_SEED0, None, 0, progress=False, env=env, actor=actor(0.0, 0),
                       max_steps=cfg.episode_steps)
        timing["eval_s"] += time.perf_counter() - t
        state["history"].append({"env_steps": state["env_steps"], **res})
        log.scalars({"success_rate": res["success_rate"], "episode_steps": res["mean_steps"]}, state["env_steps"], "eval/")
        record_eval(out, state["history"], f"Online VPT, {spec.name}")

    explore = actor(cfg.noise_std, cfg.seed)  # one noise stream over every online episode
    saved = {"env_steps": None if ck is None else state["env_steps"]}

    def save_state() -> None:
        saved["env_steps"] = state["env_steps"]
        save_checkpoint(out / STATE_FILE, {
            "kind": "online-vpt", "idm": cpu_state_dict(idm), "policy": cpu_state_dict(policy),
            "idm_optimizer": idm_opt.state_dict(), "policy_optimizer": pol_opt.state_dict(), "state": state,
            "timing": timing, "precision": precision,
            "rng": {"numpy": rng.bit_generator.state, "explore": explore.rng.bit_generator.state, **rng_state(gen)},
            "config": json.loads(json.dumps(asdict(cfg), default=str))})

    bar = None
    try:
        if ck is None:
            print(f"[online-vpt] IDM on {len(demos)} demos, pseudo-labels for {len(videos)} videos, BC policy", flush=True)
            refit(cfg.idm_steps, cfg.policy_steps)
            # the policy the online phase starts from (offline VPT), kept so its start can be evaluated on other seeds
            save_checkpoint(out / START_POLICY, policy_record(pcfg, policy.state_dict(), "online-vpt", spec.name,
                                                              demos[0].task_id, env.image_size, None, env.body_names))
            for opt in (idm_opt, pol_opt):  # later refits fine-tune
                for g in opt.param_groups:
                    g["lr"] = cfg.finetune_lr
            run_eval()
            save_state()
        else:  # the random streams last, as they were when the checkpoint was written
            rng.bit_generator.state = ck["rng"]["numpy"]
            explore.rng.bit_generator.state = ck["rng"]["explore"]
            set_rng_state(ck["rng"], gen)
            print(f"[online-vpt] resumed at {state['env_steps']} env steps ({len(rollouts)} rollouts)", flush=True)

        # -- the loop ---------------------------------------------------------------------------------
        bar = tqdm(total=cfg.env_steps, initial=min(state["env_steps"], cfg.env_steps), desc="online-vpt", unit="step",
                   disable=not cfg.progress)
        while state["env_steps"] < cfg.env_steps:
            target = min(state["env_steps"] + cfg.iteration_steps, cfg.env_steps)
            t = time.perf_counter()
            while state["env_steps"] < target:  # 1. the policy's own experience, with its true actions
                stop_if_interrupted()
                explore.reset()
                ep = run_episode(env, explore, online_seed(cfg.seed, state["episodes"]), cfg.episode_steps)
                (data,) = _as_transitions(ep, pcfg.image_size, spec.name)
                name = f"rollout_{state['episodes']:06d}.h5"
                write_episode(rollout_dir / name, data)
                rollouts.append(data)
                state["rollout_files"].append(name)
                state["env_steps"] += len(ep)
                state["episodes"] += 1
                bar.update(len(ep))
            timing["act_env_s"] += time.perf_counter() - t
            refit(cfg.idm_finetune_steps, cfg.policy_finetune_steps)  # 2.-4. IDM, relabel, policy
            run_eval()
            save_state()
            bar.set_postfix(success=state["history"][-1]["success_rate"])
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        log.close()
        env.close()
        raise interrupted("online-vpt", f"env step {state['env_steps']} of {cfg.env_steps}",
                          saved["env_steps"] is not None and f"env step {saved['env_steps']}", out) from None
    bar.close()
    env.close()
    save_checkpoint(out / "policy.pt", policy_record(pcfg, policy.state_dict(), "online-vpt", spec.name,
                                                     demos[0].task_id, env.image_size, None, env.body_names))
    save_checkpoint(out / "idm.pt", {"kind": "idm", "config": asdict(idm.cfg), "state_dict": cpu_state_dict(idm)})
    log.close()
    hist = state["history"]
    summary = {"success_start": hist[0]["success_rate"], "success_end": hist[-1]["success_rate"],
               "env_steps": state["env_steps"], "episodes": state["episodes"], "videos": len(videos),
               "history": [{k: h[k] for k in ("env_steps", "success_rate")} for h in hist],
               "idm_loss": state["idm_loss"], "policy_loss": state["policy_loss"], "timing": timing,
               "config": json.loads(json.dumps(asdict(cfg), default=str))}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _as_transitions(ep, image_size: int, task: str = "") -> list:
    """A rollout as an action-labelled episode for the IDM (no flows needed, no success kept). float32 throughout,
    so the copy written to <out>/rollouts/ reads back identical."""
    T = len(ep)
    obs = ep.observations[:T]
    views = {v: ViewData(video=np.stack([o["rgb"][v] for o in obs]), points=np.zeros((T, 1, 2), np.float32),
                         tracks=np.zeros((T, 1, 1, 2), np.float32), vis=np.zeros((T, 1, 1), bool))
             for v in ("third", "wrist")}
    data = EpisodeData(task=task, kind="rollouts", seed=int(ep.seed),
                       proprio=np.stack([o["proprio"] for o in obs]).astype(np.float32), success=np.zeros(T, bool),
                       success_recorded=False, views=views, actions=np.stack(ep.actions).astype(np.float32),
                       recorded_image_size=obs[0]["rgb"]["third"].shape[0])
    return load_episodes([data], image_size)
