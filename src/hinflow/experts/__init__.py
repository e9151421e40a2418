"""Scripted experts: per backend, a registry task -> waypoint list built from privileged simulator state."""
from __future__ import annotations

import numpy as np

from hinflow.errors import HinflowError
from hinflow.experts import libero_experts, maniskill_experts
from hinflow.experts.waypoints import WaypointFollower
from hinflow.tasks import get_task

_BACKENDS = {"maniskill": maniskill_experts, "libero": libero_experts}
EXPERTS = {task: fn for mod in _BACKENDS.values() for task, fn in mod.EXPERTS.items()}


def make_expert(task_name: str, env, rng: np.random.Generator, diverse: bool = False) -> WaypointFollower:
    """Build the expert for the episode that `env` was just reset to."""
    if task_name not in EXPERTS:
        raise HinflowError(f"no scripted expert for {task_name!r}; experts exist for: {', '.join(sorted(EXPERTS))}")
    spec = get_task(task_name)
    mod = _BACKENDS[spec.backend]
    sim = env.sim
    return WaypointFollower(EXPERTS[task_name](sim, rng, diverse), tcp=lambda: mod.tcp(sim), rng=rng, diverse=diverse,
                            action_scale=mod.ACTION_SCALE, rotation_dofs=len(spec.rotation_dofs))
