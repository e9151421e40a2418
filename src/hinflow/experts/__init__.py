"""Scripted experts: per backend, a registry task -> waypoint list built from privileged simulator state."""
from __future__ import annotations

import numpy as np

from hinflow.envs.rollout import run_episode
from hinflow.errors import HinflowError
from hinflow.experts import libero_experts, maniskill_experts
from hinflow.experts.waypoints import WaypointFollower
from hinflow.tasks import TASKS, get_task

_BACKENDS = {"maniskill": maniskill_experts, "libero": libero_experts}
# Task name -> waypoint builder, for every registered task whose backend has its expert.
EXPERTS = {name: _BACKENDS[t.backend].EXPERTS[t.expert] for name, t in TASKS.items()
           if t.expert in _BACKENDS[t.backend].EXPERTS}


def make_expert(task_name: str, env, rng: np.random.Generator, diverse: bool = False,
                fixed_timing: bool = False) -> WaypointFollower:
    """Build the expert for the episode that `env` was just reset to. `fixed_timing`: diverse paths without the
    random speed scale and pauses (WaypointFollower)."""
    spec = get_task(task_name)
    if spec.name not in EXPERTS:
        raise HinflowError(f"no scripted expert for {task_name!r}; experts exist for: {', '.join(sorted(EXPERTS))}")
    mod = _BACKENDS[spec.backend]
    sim = env.sim
    return WaypointFollower(EXPERTS[spec.name](sim, rng, diverse), tcp=lambda: mod.tcp(sim), rng=rng, diverse=diverse,
                            action_scale=mod.ACTION_SCALE, rotation_dofs=len(spec.rotation_dofs),
                            fixed_timing=fixed_timing)


# Tasks whose expert can start from any state (the oracle planner's): backend FROM_STATE, keyed by TaskSpec.expert.
STATE_EXPERTS = {name: _BACKENDS[t.backend].FROM_STATE[t.expert] for name, t in TASKS.items()
                 if t.expert in getattr(_BACKENDS[t.backend], "FROM_STATE", {})}


def check_state_expert(task_name: str) -> None:
    spec = get_task(task_name)
    if spec.name not in STATE_EXPERTS:
        raise HinflowError(f"{task_name}: its scripted expert cannot start from an arbitrary state, so there are no "
                           f"oracle flows for it; they exist for: {', '.join(sorted(STATE_EXPERTS))}")


def expert_from_state(task_name: str, sim, rng: np.random.Generator) -> WaypointFollower | None:
    """The expert going on from the state `sim` (the backend's raw env) is in now, without video diversity; None
    where the task cannot be finished from it (the object has left the table)."""
    check_state_expert(task_name)
    spec = get_task(task_name)
    plan = STATE_EXPERTS[spec.name](sim, rng)
    if plan is None:
        return None
    waypoints, start = plan
    mod = _BACKENDS[spec.backend]
    return WaypointFollower(waypoints[start:], tcp=lambda: mod.tcp(sim), rng=rng, action_scale=mod.ACTION_SCALE,
                            rotation_dofs=len(spec.rotation_dofs))


def expert_episode(env, seed: int, rng: np.random.Generator | None = None, settle: int = 0, diverse: bool = False,
                   fixed_timing: bool = False):
    """The scripted expert's episode in `env` from env seed `seed`, stopped `settle` steps after the expert is done
    (or at the horizon), without action noise. `rng`: the expert's generator, by default one seeded by `seed`;
    `diverse`, `fixed_timing`: as make_expert's."""
    rng = np.random.default_rng(seed) if rng is None else rng
    holder = {"done_for": 0}

    def stop(_ep):
        holder["done_for"] += holder["e"].done
        return holder["done_for"] > settle

    return run_episode(env, lambda o: holder["e"].act(), seed=seed, stop_when=stop,
                       on_reset=lambda o: holder.update(e=make_expert(env.spec_.name, env, rng, diverse=diverse,
                                                                      fixed_timing=fixed_timing)))
