"""Planner checkpoints (`planner.pt`, written by train-planner) -> a TrackTransformer."""
from __future__ import annotations

from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
from hinflow.runlog import load_checkpoint


def load_planner(path) -> TrackTransformer:
    """The planner, in eval mode."""
    ckpt = load_checkpoint(path, "planner")
    model = TrackTransformer(PlannerConfig(**ckpt["config"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()
