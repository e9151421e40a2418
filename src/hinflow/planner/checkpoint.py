"""Planner checkpoints (`planner.pt`, written by train-planner) -> a TrackTransformer; the word `oracle` -> the
oracle planner of the env it will plan in."""
from __future__ import annotations

from hinflow.errors import HinflowError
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
    ckpt = load_checkpoint(path, "planner")
    model = TrackTransformer(PlannerConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()
