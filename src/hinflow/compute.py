"""Where and in what arithmetic the models train and act: the one place that decides.

`--device auto|cpu|cuda`: auto is CUDA when torch sees a GPU, else the CPU.
`--precision auto|fp32|bf16`: bf16 is autocast over fp32 master weights (optimizer state and checkpoints stay
fp32, so a checkpoint is the same whatever trained it). On the CPU the attention inside autocast stays fp32
(hinflow.layers.EncoderLayer): CPU flash attention is several times slower in bf16 than in fp32, and keeping it
fp32 is what makes bf16 pay. `auto` trains in bf16 on a CUDA GPU that has it; on a CPU only where it has bf16
instructions (AMX tiles or AVX512-BF16; elsewhere bf16 is emulated and slower) *and* a short side-by-side
measurement of the model's own update shows bf16 faster; the answer is cached per CPU model, model, batch and
thread count in $HINFLOW_CACHE/precision.json.
Acting always uses fp32 on the CPU (at batch 1 bf16 does not pay there).

Threads: `threads_for(n)` splits the cores that are free now (cores minus the 1-minute load average) between
the n processes a stage is about to run, so a learner, its env workers and evaluation workers never
oversubscribe a shared machine (2 threads per process on 2 busy cores is many times slower than 1).
"""
from __future__ import annotations

import contextlib
import copy
import fcntl
import hashlib
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Literal

import torch

from hinflow.errors import HinflowError

Device = Literal["auto", "cpu", "cuda"]
Precision = Literal["auto", "fp32", "bf16"]
MEASURE_REPEATS = 3  # interleaved fp32/bf16 updates per precision after a warm-up of each
BF16_MUST_WIN = 0.95  # bf16 is chosen when its median update takes under this fraction of fp32's


def resolve_device(name: str = "auto") -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise HinflowError("--device cuda: torch sees no CUDA GPU here; use --device cpu (or auto)")
    if name not in ("cpu", "cuda"):
        raise HinflowError(f"--device must be auto, cpu or cuda, not {name!r}")
    return torch.device(name)


def bf16_native(device: torch.device) -> bool:
    """Does this device run bf16 arithmetic natively (CUDA with bf16; a CPU with AMX tiles or AVX512-BF16, whose
    bf16 dot products oneDNN uses)?"""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return cpu_bf16() != "none"


def cpu_name() -> str:
    """The CPU's model name (what /proc/cpuinfo says), or the platform's guess."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor()


def cpu_bf16() -> str:
    """Which bf16 instructions this CPU has: "amx", "avx512_bf16" or "none"."""
    for name, check in (("amx", "_is_amx_tile_supported"), ("avx512_bf16", "_is_avx512_bf16_supported")):
        fn = getattr(torch.cpu, check, None)
        if fn is not None and fn():
            return name
    return "none"


def autocast(device: torch.device, precision: str):
    """Context for forward passes (and losses) at `precision`; backward follows the forward's dtypes."""
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def to_device(batch: dict, device: torch.device) -> dict:
    if device.type == "cpu":
        return batch
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def loader_options(device: torch.device, workers: int) -> dict:
    """DataLoader options: `workers` processes build batches ahead of the learner (their items are deterministic,
    so the batches are the same as without them), pinned memory for a fast copy to a GPU."""
    opts: dict = {"num_workers": workers, "pin_memory": device.type == "cuda"}
    if workers > 0:
        opts.update(prefetch_factor=4, persistent_workers=True)
    return opts


def cpu_state_dict(module: torch.nn.Module) -> dict:
    """A state dict on the CPU: checkpoints load anywhere (load_checkpoint also maps to the CPU)."""
    return {k: v.detach().cpu() for k, v in module.state_dict().items()}


def _cache_path() -> Path:
    return Path(os.environ.get("HINFLOW_CACHE", Path.home() / ".cache" / "hinflow")) / "precision.json"


def _read_cache() -> dict:
    try:
        return json.loads(_cache_path().read_text())
    except (OSError, ValueError):
        return {}


def _remember(key: str, entry: dict) -> dict:
    """Store `entry` under `key` and return what the cache holds for it. Processes sharing the cache (cells side
    by side, test workers) take turns under a lock and re-read before writing, so none drops another's entries;
    if another stored `key` first, its entry wins, so one model and batch get one precision in every process."""
    path = _cache_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.with_suffix(".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            cache = _read_cache()
            if key in cache:
                return cache[key]
            cache[key] = entry
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(cache, indent=2, sort_keys=True) + "\n")
            tmp.replace(path)
    except OSError:
        pass  # a read-only cache only costs a re-measurement next time
    return entry


def _update_timer(model: torch.nn.Module, loss_fn: Callable, batch: dict, device: torch.device):
    """`step(precision) -> seconds` of one update (forward, backward, AdamW step) of a copy of `model` on `batch`."""
    probe = copy.deepcopy(model).to(device).train()
    opt = torch.optim.AdamW(probe.parameters(), lr=1e-6)

    def step(precision: str) -> float:
        t = time.perf_counter()
        with autocast(device, precision):
            loss = loss_fn(probe, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - t

    return step


def measure_update(model: torch.nn.Module, loss_fn: Callable, batch: dict, device: torch.device,
                   repeats: int = MEASURE_REPEATS) -> dict[str, float]:
    """Median seconds per update (forward, backward, AdamW step) of a copy of `model` on `batch`, in fp32 and
    bf16, interleaved so that a change of machine load hits both. The model, its RNG state and the global RNG
    are left as they were."""
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        return interleaved_medians(_update_timer(model, loss_fn, batch, device), repeats)


def seconds_per_update(model: torch.nn.Module, loss_fn: Callable, batch: dict, device: torch.device,
                       precision: str, repeats: int = MEASURE_REPEATS) -> float:
    """Median seconds per update of a copy of `model` on `batch` in one precision, after one warm-up update, on
    the machine as loaded now; the model and the RNGs are left as they were (what `--minutes` sizes runs by)."""
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        step = _update_timer(model, loss_fn, batch, device)
        step(precision)
        return statistics.median(step(precision) for _ in range(repeats))


def interleaved_medians(step: Callable[[str], float], repeats: int) -> dict[str, float]:
    """Median of `step(precision)` -> seconds over `repeats` rounds of fp32 then bf16, after one warm-up of each
    (first calls pay for kernel selection and allocation); interleaved so that a change of load hits both."""
    times: dict[str, list[float]] = {"fp32": [], "bf16": []}
    step("fp32"), step("bf16")
    for _ in range(repeats):
        for p in times:
            times[p].append(step(p))
    return {p: statistics.median(v) for p, v in times.items()}


def _cache_key(model: torch.nn.Module, batch: dict, device: torch.device) -> str:
    shapes = {k: tuple(v.shape) for k, v in batch.items() if isinstance(v, torch.Tensor)}
    cfg = getattr(model, "cfg", None)
    where = cpu_name() if device.type == "cpu" else torch.cuda.get_device_name(device)
    raw = json.dumps([type(model).__name__, repr(cfg), sorted(shapes.items()), device.type, where, torch.get_num_threads(),
                      torch.__version__], default=str)
    return hashlib.sha1(raw.encode()).hexdigest()[:16]


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)  # stdout carries the commands' JSON results


def choose_precision(name: str, device: torch.device, model: torch.nn.Module | None = None,
                     loss_fn: Callable | None = None, batch: dict | None = None, log=_log) -> str:
    """fp32 or bf16 for training `model` on `device` (see the module docstring for what auto does)."""
    if name == "fp32":
        return "fp32"
    if name == "bf16":
        if not bf16_native(device):
            what = "this GPU" if device.type == "cuda" else "this CPU (neither AMX tiles nor AVX512-BF16)"
            raise HinflowError(f"--precision bf16: {what} has no native bf16; use --precision fp32 (or auto)")
        return "bf16"
    if name != "auto":
        raise HinflowError(f"--precision must be auto, fp32 or bf16, not {name!r}")
    if not bf16_native(device):
        return "fp32"
    if device.type == "cuda" or model is None or batch is None or loss_fn is None:
        return "bf16" if device.type == "cuda" else "fp32"
    key = _cache_key(model, batch, device)
    known = _read_cache().get(key)
    if known is None:
        t = measure_update(model, loss_fn, batch, device)
        known = _remember(key, {"fp32_s": t["fp32"], "bf16_s": t["bf16"], "model": type(model).__name__,
                                "threads": torch.get_num_threads(), "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                                "precision": "bf16" if t["bf16"] < BF16_MUST_WIN * t["fp32"] else "fp32"})
        log(f"[hinflow] precision auto: {type(model).__name__} update fp32 {t['fp32']:.3f} s, bf16 {t['bf16']:.3f} s "
            f"-> {known['precision']} (cached in {_cache_path()})")
    return known["precision"]


def acting_precision(name: str, device: torch.device) -> str:
    """fp32 or bf16 for acting (batch 1): auto is bf16 on a CUDA GPU with bf16, fp32 on the CPU, where bf16 does
    not pay at batch 1."""
    if name == "auto":
        return "bf16" if device.type == "cuda" and bf16_native(device) else "fp32"
    return choose_precision(name, device)


def free_cores() -> int:
    """Cores not busy right now: the machine's cores minus its 1-minute load average, at least 1."""
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = 0.0
    return max(1, min(cores, round(cores - load)))


def threads_for(processes: int = 1, requested: int | None = None) -> int:
    """Torch threads per process for `processes` processes about to share this machine: `requested` if given
    (> 0), else the free cores split evenly (at least 1 each)."""
    if requested is not None and requested > 0:
        return requested
    return max(1, free_cores() // max(1, processes))
