"""Resumable training stages: a training-state checkpoint every N updates, `--resume` that continues it to the
same weights as an uninterrupted run, and a Ctrl-C that says where the stage stopped and how to go on.

A stage's training state is everything its remaining updates depend on: weights, optimizer and schedule state,
the update count, the random streams (global torch for dropout, the stage's augmentation generator) and the
arithmetic it chose. Its data order is a fixed list of sample indices drawn from the seed up front, so a resumed
stage skips the batches already used without loading them.
"""
from __future__ import annotations

import os
import signal
import sys
from dataclasses import asdict, fields
from pathlib import Path

import torch
from torch.utils.data import DataLoader, RandomSampler

from hinflow.compute import cpu_state_dict, loader_options
from hinflow.errors import HinflowError
from hinflow.runlog import check_new_out, jsonable, load_checkpoint, read_config, save_checkpoint

STATE_FILE = "checkpoint.pt"


class Interrupted(KeyboardInterrupt):
    """Ctrl-C inside a stage that knows where it stopped; the CLI prints its message instead of the generic one."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


_STOP = {"requested": False}


def catch_interrupts() -> None:
    """Ctrl-C raises KeyboardInterrupt as usual and is also remembered: Python drops an exception raised while it
    runs a destructor or a weakref callback, so a Ctrl-C landing there would be lost. Training loops call
    `stop_if_interrupted()` at each step and stop there instead. Installed by the CLI."""
    def on_sigint(signum, frame):
        _STOP["requested"] = True
        raise KeyboardInterrupt

    default_hook = sys.unraisablehook

    def on_unraisable(unraisable):
        if not issubclass(unraisable.exc_type, KeyboardInterrupt):  # that one is remembered: no traceback for it
            default_hook(unraisable)

    signal.signal(signal.SIGINT, on_sigint)
    sys.unraisablehook = on_unraisable


def stop_if_interrupted() -> None:
    if _STOP["requested"]:
        raise KeyboardInterrupt


def interrupted(what: str, at: str, saved: str | None, out: Path) -> Interrupted:
    kept = f"{out / STATE_FILE} holds {saved}" if saved else "no checkpoint was written yet"
    return Interrupted(f"{what} interrupted at {at}; {kept}: run the same command with --resume to continue")


def rng_state(gen: torch.Generator | None = None) -> dict:
    state = {"torch": torch.get_rng_state(), "aug": gen.get_state() if gen is not None else None}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict, gen: torch.Generator | None = None) -> None:
    torch.set_rng_state(state["torch"])
    if gen is not None and state.get("aug") is not None:
        gen.set_state(state["aug"])
    if state.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _from_out(value, out):
    """A recorded path as seen from the stage's own folder: a root moved or copied as a whole (data, models and
    stage folders together) keeps it, another data folder does not."""
    def rel(v):
        return os.path.relpath(os.path.abspath(v), os.path.abspath(out))

    if not value or not out:
        return value
    return [rel(v) for v in value] if isinstance(value, (list, tuple)) else rel(value)


def check_resume_config(out: Path, cfg, may_differ: set[str], path_keys: tuple[str, ...] = ()) -> None:
    """Refuse to resume a stage with other data, models or learning settings than it was started with
    (its config.json); `may_differ` names what a resumed stage may change (threads, device, progress, ...). Paths
    (`path_keys`) are compared as seen from the stage's folder, so a root moved as a whole still resumes."""
    old = read_config(out)
    if old is None:  # a stage from before config.json was written
        return
    new = jsonable(asdict(cfg))
    diff = []
    for k in (f.name for f in fields(cfg)):
        if k in may_differ or k == "out" or k not in old:
            continue
        was, now = old[k], new[k]
        if k in path_keys:
            was, now = _from_out(was, old.get("out")), _from_out(now, new["out"])
        if was != now:
            diff.append(f"{k} {old[k]!r} (now {new[k]!r})")
    if diff:
        raise HinflowError(f"{out} was started with other settings: {'; '.join(diff)}. Resume with the same ones, or "
                           f"choose another --out")


def open_stage(out: Path, cfg, what: str, final: str, kind: str, may_differ: set[str],
               path_keys: tuple[str, ...] = ()) -> dict | None:
    """Check `out` for a new stage (an empty or absent folder) or, with `cfg.resume`, for one to continue: it holds
    no finished output (`final`) and was started with the same settings. Returns the training state to continue
    from, or None to start from update 0 (a new stage, or one stopped before its first checkpoint)."""
    out = Path(out)
    if not cfg.resume:
        check_new_out(out, what)
        return None
    if (out / final).exists():
        raise HinflowError(f"{out} holds a finished {what} ({final}): nothing to resume; choose another --out")
    check_resume_config(out, cfg, may_differ, path_keys)
    if not (out / STATE_FILE).exists():
        return None
    return load_checkpoint(out / STATE_FILE, kind)


def check_precision(asked: str, recorded: str) -> str:
    """A resumed stage keeps the arithmetic it started with (auto is not measured again)."""
    if asked not in ("auto", recorded):
        raise HinflowError(f"--precision {asked}: this stage started in {recorded}; resume it with --precision "
                           f"{recorded} (or auto)")
    return recorded


def sample_order(dataset_len: int, steps: int, batch_size: int, seed: int) -> list[int]:
    """The indices of every sample a stage trains on, in order: uniform with replacement from `seed` (the stream
    torch's RandomSampler draws, so the order is the one stages used before they could resume)."""
    gen = torch.Generator().manual_seed(seed)
    return list(RandomSampler(range(dataset_len), replacement=True, num_samples=steps * batch_size, generator=gen))


def resumable_loader(dataset, steps: int, batch_size: int, seed: int, step0: int, device: torch.device,
                     workers: int = 0):
    """The batches of updates step0 + 1 .. steps of a stage, in the order an uninterrupted stage draws them."""
    order = sample_order(len(dataset), steps, batch_size, seed)[step0 * batch_size:]
    return DataLoader(dataset, batch_size=batch_size, drop_last=True, sampler=order,
                      generator=torch.Generator().manual_seed(seed), **loader_options(device, workers))


def save_training_state(path: Path, kind: str, step: int, model, opt, sched, gen: torch.Generator,
                        precision: str) -> None:
    save_checkpoint(path, {"kind": kind, "step": step, "state_dict": cpu_state_dict(model),
                           "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "rng": rng_state(gen),
                           "precision": precision})


def restore_training_state(state: dict, model, opt, sched, gen: torch.Generator, asked_precision: str) -> str:
    """Put a stage back where its checkpoint left it; returns the arithmetic it continues in."""
    model.load_state_dict(state["state_dict"])
    opt.load_state_dict(state["optimizer"])
    sched.load_state_dict(state["scheduler"])
    set_rng_state(state["rng"], gen)
    return check_precision(asked_precision, state["precision"])
