"""Policy checkpoints (`policy.pt`, written by pretraining and the online phase) -> a FlowPolicy."""
from __future__ import annotations

from dataclasses import asdict

from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy
from hinflow.runlog import load_checkpoint


def policy_record(config: PolicyConfig | dict, state_dict: dict, method: str, task: str, task_id: int,
                  env_image_size: int | None, planner, body_names, **extra) -> dict:
    """The payload of a policy checkpoint, the one format pretraining, the online phase and Online VPT write:
    the weights (on the CPU) and what acting needs (method, task, the env resolution, the planner it was trained
    with, the scene's body names for its query points)."""
    return {"kind": "policy", "method": method, "config": config if isinstance(config, dict) else asdict(config),
            "state_dict": {k: v.detach().cpu() for k, v in state_dict.items()}, "task": task, "task_id": task_id,
            "env_image_size": env_image_size, "planner": str(planner) if planner else None,
            "body_names": list(body_names) if body_names else None, **extra}


def load_policy(path, kind: str = "policy") -> tuple[FlowPolicy, dict]:
    """The policy (in eval mode) and the checkpoint's record (method, task, planner path, ...). `kind` "idm" reads
    Online VPT's inverse dynamics model, the same network saved with its config and weights only."""
    ckpt = load_checkpoint(path, kind)
    # Checkpoints older than PolicyConfig.flow_encoding read raw positions.
    policy = FlowPolicy(PolicyConfig(**{"flow_encoding": "positions", **ckpt["config"]}))
    policy.load_state_dict(ckpt["state_dict"])
    return policy.eval(), ckpt
