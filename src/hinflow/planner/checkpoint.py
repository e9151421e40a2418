"""Where a planner comes from: a planner folder (config.json + model.safetensors: a shipped planner, or any folder
of that layout), a `planner.pt` written by train-planner, or the word `oracle` (the oracle planner of the env it
will plan in)."""
from __future__ import annotations

from hinflow.errors import HinflowError
from hinflow.planner.folder import is_planner_folder, load_planner_folder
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


def planner_tasks(path) -> list[str] | None:
    """The tasks whose videos a planner (folder or planner.pt) was trained on; None where it predates the record."""
    if is_planner_folder(path):
        from hinflow.planner.folder import read_planner_config

        return read_planner_config(path)["tasks"]
    return load_checkpoint(path, "planner").get("tasks")
