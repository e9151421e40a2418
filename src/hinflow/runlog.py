"""Run logging: TensorBoard scalars (grouped `charts/`, `losses/`, `eval/`) mirrored to a long-format CSV,
and atomic torch checkpoints."""
from __future__ import annotations

import csv
import json
import os
import shlex
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import torch

from hinflow.errors import HinflowError
from hinflow.guards import NonFiniteError, first_non_finite
from hinflow.tasks import TASKS, recorded_task


def check_new_out(out: str | Path, what: str) -> Path:
    """A stage writes into a folder of its own: refuse one that already holds files (another run's metrics and
    TensorBoard logs would mix with this one's) or that cannot be written, before any work is done."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        held = next((n for n in ("planner.pt", "policy.pt", "checkpoint.pt", "episodes.csv", "summary.json")
                     if (out / n).exists()), None)
        raise HinflowError(f"{out} already exists{f' and holds {held}' if held else ''}: choose another --out for this "
                           f"{what} (nothing was overwritten)")
    probe = out
    while not probe.exists():  # the nearest existing folder must be writable
        probe = probe.parent
    if not os.access(probe, os.W_OK | os.X_OK):
        raise HinflowError(f"cannot write {out}: {probe} is not writable")
    return out


def provenance() -> dict:
    """How this process was started and from which code: the command line (as typed: `hinflow ...` for the
    console script) and the git SHA of the checkout hinflow runs from ("unknown" outside one)."""
    argv = list(sys.argv)
    if argv and Path(argv[0]).name == "hinflow":
        argv[0] = "hinflow"
    try:
        git = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], text=True, stderr=subprocess.DEVNULL,
                                      cwd=Path(__file__).resolve().parent).strip()
    except (OSError, subprocess.CalledProcessError):
        git = "unknown"
    return {"command": shlex.join(argv), "git": git}


def write_folder(folder: str | Path, fill) -> Path:
    """Make `folder` (absent or empty) all at once: `fill(tmp)` writes the files into a temporary sibling, which
    is then renamed into place, so a crash leaves no half-written folder under the final name."""
    import shutil
    import tempfile

    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    os.chmod(tmp, 0o755)  # a folder to share, not mkdtemp's private 0700
    try:
        fill(tmp)
        if folder.exists():
            folder.rmdir()
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def canonical_safetensors(data: bytes) -> bytes:
    """A safetensors file's bytes with its header's keys in sorted order. safetensors writes its metadata from a
    hash map, whose order changes from process to process: the same weights would get another sha256 each save,
    and a shipped model's sha256 would not name its weights. Reordering keeps the header's length."""
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    header = {k: dict(sorted(v.items())) if k == "__metadata__" else v for k, v in sorted(header.items())}
    text = json.dumps(header, separators=(",", ":")).encode()
    if len(text) > n:  # cannot happen for a reordering; never corrupt a file for the sake of its checksum
        return data
    return data[:8] + text.ljust(n) + data[8 + n:]


def save_model_folder(folder: str | Path, config: dict, tensors: dict, what: str) -> Path:
    """config.json + model.safetensors (the Hugging Face layout: data, no pickle) in a new folder, all at once;
    refused before anything is written if a weight is not finite. The safetensors metadata names the format."""
    from safetensors.torch import save

    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in tensors.items()}
    bad = first_non_finite(tensors)
    if bad:
        raise HinflowError(f"not saving the {what}: '{bad}' holds non-finite values")

    def fill(tmp: Path) -> None:
        (tmp / "config.json").write_text(json.dumps(config, indent=2) + "\n")
        data = save(tensors, metadata={"format": str(config["format"]), "version": str(config["version"])})
        (tmp / "model.safetensors").write_bytes(canonical_safetensors(data))

    return write_folder(folder, fill)


def jsonable(x):
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x if isinstance(x, (str, int, float, bool, type(None))) else str(x)


def write_config(out: str | Path, cfg) -> Path:
    """The stage's resolved config as `config.json` in its folder: what made the outputs beside it."""
    path = Path(out) / "config.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(jsonable(asdict(cfg)), indent=2) + "\n")
    os.replace(tmp, path)
    return path


def config_differences(old: dict, cfg, keys) -> list[tuple[str, object, object]]:
    """(key, recorded, now) for each of `keys` whose recorded value (a config.json's) differs from `cfg`'s."""
    new = jsonable(asdict(cfg))
    return [(k, old.get(k), new[k]) for k in keys if old.get(k) != new[k]]


def read_config(folder: str | Path) -> dict | None:
    """A stage folder's config.json, or None where the folder predates it."""
    path = Path(folder) / "config.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise HinflowError(f"{path}: not readable JSON ({e})") from None


class RunLogger:
    """`resume_step`: a stage resumed from its checkpoint at that step drops what it logged after it (the CSV rows
    and TensorBoard events past it, and rows `drop(step, tag)` names), so the redone steps are not logged twice.
    `config`: the stage's config dataclass, logged to TensorBoard as text."""

    def __init__(self, out_dir: str | Path, tensorboard: bool = True, resume_step: int | None = None,
                 drop=lambda step, tag: False, config=None):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._csv_path = self.dir / "metrics.csv"
        if resume_step is not None and self._csv_path.exists():
            self._keep_rows(lambda step, tag: step <= resume_step and not drop(step, tag))
        new = not self._csv_path.exists()
        self._csv = open(self._csv_path, "a", newline="")
        self._w = csv.writer(self._csv)
        if new:
            self._w.writerow(["step", "tag", "value"])
        self.tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(self.dir / "tb"), purge_step=None if resume_step is None else resume_step + 1)
            if config is not None:  # the stage's resolved options, beside its curves (TensorBoard's Text tab)
                from dataclasses import asdict

                text = json.dumps(jsonable(asdict(config)), indent=2)
                self.tb.add_text("config", "\n".join("    " + line for line in text.splitlines()), 0)

    def _keep_rows(self, keep) -> None:
        with open(self._csv_path, newline="") as f:
            rows = list(csv.reader(f))
        kept = rows[:1] + [r for r in rows[1:] if len(r) == 3 and keep(int(float(r[0])), r[1])]
        tmp = self._csv_path.with_name(self._csv_path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            csv.writer(f).writerows(kept)
        os.replace(tmp, self._csv_path)

    def scalar(self, tag: str, value: float, step: int) -> None:
        value = float(value)
        self._w.writerow([step, tag, value])
        if self.tb is not None:
            self.tb.add_scalar(tag, value, step)

    def scalars(self, values: dict, step: int, prefix: str = "") -> None:
        for k, v in values.items():
            self.scalar(prefix + k, v, step)
        self._csv.flush()

    def close(self) -> None:
        self._csv.close()
        if self.tb is not None:
            self.tb.close()


def plain(x):
    """`x` with paths as strings, numpy scalars as Python numbers and config dataclasses as dicts: what
    load_data reads back as data."""
    import dataclasses

    import numpy as np

    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return plain(asdict(x))
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(plain(v) for v in x) if not hasattr(x, "_fields") else tuple(plain(v) for v in x)
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, np.generic):
        return x.item()
    return x


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """Write atomically: a crash mid-save never leaves a truncated checkpoint under the final name. A checkpoint
    naming a registered task also records that task's env id (its variant), which load_checkpoint checks."""
    bad = first_non_finite(payload)
    if bad:  # never write a checkpoint that would act or resume with NaN weights
        raise NonFiniteError(f"not writing {path}: '{bad}' holds non-finite values (the earlier checkpoint, if any, is kept)")
    if payload.get("task") in TASKS and "env_id" not in payload:
        payload = {**payload, "env_id": TASKS[payload["task"]].env_id}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(plain(payload), tmp)
    os.replace(tmp, path)
    return path


def _numpy_data_globals() -> list:
    """The numpy reconstructors a checkpoint of plain data may name: arrays and scalars rebuilt from their bytes
    and dtype, nothing that calls other code (their items still pass the same restricted unpickler)."""
    import numpy as np

    return [np.core.multiarray._reconstruct, np.core.multiarray.scalar, np.ndarray, np.dtype,
            *{type(np.dtype(c)) for c in "?bBhHiIlLqQefdgFDGSUVO"}]


def load_data(path: str | Path):
    """A torch file read as data: tensors, numbers, strings, containers and numpy arrays, never code. Anything else
    (a pickle naming other classes or functions) is refused in one line, before any of it runs."""
    import pickle

    try:
        with torch.serialization.safe_globals(_numpy_data_globals()):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        if "GLOBAL " not in str(e):  # not a pickle that names anything: a damaged or foreign file
            why = " ".join(str(e).split("WeightsUnpickler error:", 1)[-1].split("Check the documentation")[0].split())
            raise HinflowError(f"{path}: not a readable checkpoint ({why or 'not a pickle'})") from None
        named = str(e).split("GLOBAL ", 1)[1].split(" ", 1)[0]
        raise HinflowError(f"{path}: refused: it is not plain data (it names {named}); hinflow loads checkpoints as "
                           f"tensors and plain values only, so loading it could run code (nothing of it ran)") from None
    except Exception as e:  # noqa: BLE001 - any other failure to read means the same thing to the user
        raise HinflowError(f"{path}: not a readable checkpoint ({type(e).__name__}: {str(e).splitlines()[0]})") from None


# What each kind of checkpoint must hold for the code that reads it (others' keys are optional, with defaults).
_TRAINING_STATE = ("step", "state_dict", "optimizer", "scheduler", "rng", "precision")
REQUIRED_KEYS = {
    "planner": ("config", "state_dict"),
    "policy": ("config", "state_dict"),
    "online": ("policy", "optimizer", "state", "rng", "buffer_rng", "policy_config", "method", "task", "task_id",
               "env_image_size", "planner"),
    "planner-state": _TRAINING_STATE,
    "pretrain-state": _TRAINING_STATE,
}


def load_checkpoint(path: str | Path, kind: str) -> dict:
    path = Path(path)
    if not path.exists():
        raise HinflowError(f"{path}: no such checkpoint")
    ckpt = load_data(path)
    if not isinstance(ckpt, dict) or ckpt.get("kind") != kind:
        found = ckpt.get("kind") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise HinflowError(f"{path}: expected a {kind} checkpoint, found {found!r}")
    bad = first_non_finite(ckpt)
    if bad:  # written before checkpoints were checked: it would act with NaN
        raise HinflowError(f"{path}: '{bad}' holds non-finite values; this checkpoint cannot act or resume")
    missing = [k for k in REQUIRED_KEYS.get(kind, ()) if k not in ckpt]
    if missing:
        raise HinflowError(f"{path}: a {kind} checkpoint without {', '.join(map(repr, missing))}: damaged, or not "
                           f"written by hinflow")
    if "task" in ckpt:  # checkpoints from before env ids were recorded belong to the stock `-v1` tasks
        ckpt["task"] = recorded_task(ckpt["task"], ckpt.get("env_id"), str(path))
        if ckpt["task"] in TASKS:
            ckpt["env_id"] = TASKS[ckpt["task"]].env_id
    return ckpt
