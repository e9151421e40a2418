"""Where a planner comes from: a planner folder (config.json + model.safetensors: a shipped planner, or any folder
of that layout), a `planner.pt` written by train-planner, or the word `oracle` (the oracle planner of the env it
will plan in)."""
from __future__ import annotations

from hinflow.errors import HinflowError
from hinflow.planner.folder import is_planner_folder, load_planner_folder, read_planner_config
from hinflow.planner.oracle import OraclePlanner, is_oracle
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
from hinflow.runlog import load_checkpoint


def load_planner(path, env=None):
    """The planner, in eval mode. `path` = "oracle": the oracle planner (hinflow.planner.oracle) over `env`."""
    if is_oracle(path):
        if env is None:
            raise HinflowError("the oracle planner plans in a live simulator: it is built beside an env (hinflow eval, "
                               "online or run with --planner oracle), not from a file")
        return OraclePlanner(env)
    if is_planner_folder(path):
        return load_planner_folder(path)
    ckpt = load_checkpoint(path, "planner")
    model = TrackTransformer(PlannerConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()


def planner_config(path) -> dict:
    """A planner's record without building it, for a folder or a planner.pt alike: {"model": its config,
    "tasks": the tasks whose videos it was trained on (None where a planner.pt predates the record),
    "env_ids": their env ids where recorded}."""
    if is_planner_folder(path):
        return read_planner_config(path)
    ckpt = load_checkpoint(path, "planner")
    tasks = ckpt.get("tasks")
    return {"model": ckpt["config"], "tasks": tasks,
            "env_ids": {t: ckpt["env_id"] for t in tasks or [] if "env_id" in ckpt}}
