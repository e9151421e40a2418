"""An online run's checkpoint: what `hinflow online --resume` continues from, and what it exports.

It holds the policy, its optimizer, the weight average (if any), the loop's counters and history, the RNG
streams, and the names of the episode files in <out>/buffer/ that the replay buffer held then; episodes written
after it are dropped on resume (they are redone, from the same seeds).
"""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from hinflow.compute import cpu_state_dict
from hinflow.data.hdf5 import read_episode
from hinflow.errors import HinflowError
from hinflow.policy.checkpoint import policy_record
from hinflow.resume import STATE_FILE, check_resume_config, rng_state, set_rng_state
from hinflow.runlog import check_new_out, load_checkpoint, save_checkpoint

# What a resumed run may change: its length, how often it evaluates and checkpoints, where it computes, and
# whether a weight average starts (from the resumed weights).
RESUME_MAY_DIFFER = {"env_steps", "eval_every", "eval_episodes", "checkpoint_every", "threads", "env_workers", "device",
                     "precision", "progress", "resume", "ema_decay"}


def fresh_state() -> dict:
    return {"env_steps": 0, "episodes": 0, "updates": 0, "history": [], "buffer_files": [], "next_eval": 0}


def check_online_out(out: Path, cfg) -> bool:
    """Whether this run resumes: a new --out is refused if not empty, a run in --out only continues with --resume,
    and then only with the data, models and learning settings it was started with."""
    ckpt_path = out / STATE_FILE
    if ckpt_path.exists() and not cfg.resume:
        raise HinflowError(f"{out} already holds an online run; pass --resume to continue it, or choose another --out")
    if not cfg.resume:
        check_new_out(out, "online run")
    elif ckpt_path.exists():
        check_resume_config(out, cfg, RESUME_MAY_DIFFER, ("policy", "planner", "demos", "tracker_checkpoint"))
        load_checkpoint(ckpt_path, "online")  # readable and plain data, before the run's folder is touched
    return cfg.resume and ckpt_path.exists()


def save_online(out: Path, cfg, state: dict, policy, opt, ema, rng: np.random.Generator, gen: torch.Generator,
                buffer, pre: dict, task: str) -> None:
    save_checkpoint(out / STATE_FILE, {
        "kind": "online", "policy": cpu_state_dict(policy), "optimizer": opt.state_dict(),
        "ema": None if ema is None else cpu_state_dict(ema), "state": state,
        "rng": {"numpy": rng.bit_generator.state, **rng_state(gen)}, "buffer_rng": buffer.rng.bit_generator.state,
        "policy_config": asdict(policy.cfg), "method": pre["method"], "task": task, "task_id": pre["task_id"],
        "env_image_size": pre["env_image_size"], "body_names": pre.get("body_names"),
        "planner": str(cfg.planner or pre.get("planner")), "config": json.loads(json.dumps(asdict(cfg), default=str))})


def restore_online(out: Path, policy, opt, ema, rng: np.random.Generator, gen: torch.Generator, buffer) -> dict:
    """Load the checkpoint into the run's objects, refill the buffer from its episode files, delete later ones;
    returns the loop's state."""
    ck = load_checkpoint(out / STATE_FILE, "online")
    policy.load_state_dict(ck["policy"])
    opt.load_state_dict(ck["optimizer"])
    if ema is not None and ck.get("ema") is not None:
        ema.load_state_dict(ck["ema"])
    elif ema is not None:  # a run started without --ema-decay: average from the resumed weights on
        ema.module.load_state_dict(ck["policy"])
    rng.bit_generator.state = ck["rng"]["numpy"]
    set_rng_state(ck["rng"], gen)
    buffer.rng.bit_generator.state = ck["buffer_rng"]
    state = ck["state"]
    buf_dir = out / "buffer"
    keep = set(state["buffer_files"])
    for p in sorted(buf_dir.glob("*.h5")):  # episodes finished after the checkpoint are redone
        if p.name not in keep:
            p.unlink()
    for name in state["buffer_files"]:
        buffer.online.append(read_episode(buf_dir / name))
    return state


def acting_weights(ck: dict) -> dict:
    """The weights an online checkpoint acts with: the weight average's (its module's state) if the run keeps one,
    else the trained policy's. Older checkpoints stored them as "acting_policy"."""
    if ck.get("ema") is not None:
        return {k[len("module."):]: v for k, v in ck["ema"].items() if k.startswith("module.")}
    return ck.get("acting_policy") or ck["policy"]


def export_policy(online_ckpt: Path, dest: Path) -> Path:
    """Write an online checkpoint's current weights as an ordinary policy checkpoint (for `hinflow eval`)."""
    ck = load_checkpoint(online_ckpt, "online")
    return save_checkpoint(dest, policy_record(ck["policy_config"], acting_weights(ck), ck["method"], ck["task"],
                                               ck["task_id"], ck["env_image_size"], ck["planner"], ck.get("body_names")))
