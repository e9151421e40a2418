"""A planner as a folder of data: `config.json` (format, the network's config, the tasks it plans for and their
env ids) and `model.safetensors` (its weights), the layout of saved agents. Shipped planners
(hinflow.planner.shipped) are such folders with a card beside them; any folder of this layout is a planner to
`hinflow run --planner PATH`, `eval --planner` and the agent."""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, fields
from pathlib import Path

from safetensors import SafetensorError
from safetensors.torch import load_file

from hinflow.errors import HinflowError
from hinflow.guards import first_non_finite
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
from hinflow.runlog import save_model_folder
from hinflow.tasks import TASKS

FORMAT, FORMAT_VERSION = "hinflow-planner", 1
CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"
# Fields of PlannerConfig that change what the planner sees or predicts; num_tasks only sizes the task embedding.
ARCHITECTURE = tuple(f.name for f in fields(PlannerConfig) if f.name != "num_tasks")
# ...of which these only shape training: a trained planner (a fine-tune, say) fits a run that has other values of them
TRAINING_ONLY = ("dropout", "mask_ratio", "lambda_track", "lambda_image", "invisible_weight")
NETWORK = tuple(k for k in ARCHITECTURE if k not in TRAINING_ONLY)


def is_planner_folder(path) -> bool:
    return Path(path).is_dir() and (Path(path) / CONFIG_FILE).exists()


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_planner_folder(model: TrackTransformer, tasks, folder, steps: int | None = None) -> Path:
    """Write config.json + model.safetensors into `folder` (new or empty), atomically: all of it or nothing."""
    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()):
        raise HinflowError(f"{folder} already exists and is not empty: choose another folder (nothing was overwritten)")
    tasks = sorted(tasks)
    config = {"format": FORMAT, "version": FORMAT_VERSION, "model": asdict(model.cfg), "tasks": tasks,
              "env_ids": {t: TASKS[t].env_id for t in tasks if t in TASKS}, "steps": steps}
    return save_model_folder(folder, config, model.state_dict(), "planner")


def read_planner_config(folder) -> dict:
    """The folder's config.json, checked: its format, version and a model config this hinflow can build."""
    path = Path(folder) / CONFIG_FILE
    try:
        cfg = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise HinflowError(f"{path}: not readable JSON ({e})") from None
    if not isinstance(cfg, dict) or cfg.get("format") != FORMAT or cfg.get("version") != FORMAT_VERSION:
        found = (cfg.get("format"), cfg.get("version")) if isinstance(cfg, dict) else type(cfg).__name__
        raise HinflowError(f"{path}: format {found!r}; this hinflow reads {FORMAT!r} version {FORMAT_VERSION}")
    known = {f.name for f in fields(PlannerConfig)}
    model = cfg.get("model")
    if not isinstance(model, dict) or set(model) - known or not isinstance(cfg.get("tasks"), list):
        raise HinflowError(f"{path}: no planner config this hinflow can build (needs 'model' with fields of "
                           f"PlannerConfig and a 'tasks' list)")
    return cfg


def load_planner_folder(folder) -> TrackTransformer:
    """The folder's planner in eval mode; weights are read as data (safetensors), never unpickled."""
    cfg = read_planner_config(folder)
    weights = Path(folder) / WEIGHTS_FILE
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError) as e:
        raise HinflowError(f"{weights}: not a readable safetensors file ({e})") from None
    model = TrackTransformer(PlannerConfig(**cfg["model"]))
    missing, unexpected = model.load_state_dict(tensors, strict=False)
    if missing or unexpected:
        raise HinflowError(f"{weights}: weights do not fit {CONFIG_FILE}'s planner (missing {len(missing)}, "
                           f"unexpected {len(unexpected)}, e.g. {(missing + unexpected)[0]!r})")
    bad = first_non_finite(dict(model.state_dict()))
    if bad:
        raise HinflowError(f"{weights}: '{bad}' holds non-finite values; this planner cannot plan")
    return model.eval()


def fit_problems(cfg: dict, task: str, model: PlannerConfig | None = None,
                 fields_checked: tuple[str, ...] = NETWORK) -> list[str]:
    """Why a planner folder's config (read_planner_config) does not fit a run on `task` whose planner settings
    are `model`: another task, another variant of it (env id), other `fields_checked`. Empty if it fits."""
    problems = []
    if task not in cfg["tasks"]:
        problems.append(f"plans for {', '.join(cfg['tasks']) or 'no task'}, not for {task}")
    elif task in TASKS and cfg.get("env_ids", {}).get(task, TASKS[task].env_id) != TASKS[task].env_id:
        problems.append(f"was trained on {cfg['env_ids'][task]} videos, and {task} is {TASKS[task].env_id} here")
    if model is not None:
        mine = asdict(model)
        for k in fields_checked:
            if cfg["model"].get(k, mine[k]) != mine[k]:
                problems.append(f"has {k} {cfg['model'][k]!r} where this run's planner has {mine[k]!r}")
    return problems
