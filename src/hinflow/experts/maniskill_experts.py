"""Scripted experts for the ManiSkill tasks, reading privileged state from `env.sim` (ManiSkill's env)."""
from __future__ import annotations

import numpy as np

from hinflow.errors import HinflowError
from hinflow.experts.waypoints import CLOSED, OPEN, Waypoint, WaypointFollower


def _p(x) -> np.ndarray:
    return x.p.detach().cpu().numpy()[0].astype(np.float64)


def place_sphere(sim, rng, diverse):
    s0 = _p(sim.obj.pose)
    jitter = rng.uniform(-0.003, 0.003, 3) * [1, 1, 0] if diverse else np.zeros(3)
    lift = rng.uniform(0.08, 0.14) if diverse else 0.1

    def bin_xy():
        return _p(sim.bin.pose)

    return [
        Waypoint(lambda: s0 + [0, 0, 0.08] + jitter, OPEN, tol=0.01),
        Waypoint(lambda: s0 + [0, 0, -0.002] + jitter, OPEN, speed=0.03),
        Waypoint(lambda: s0 + [0, 0, -0.002] + jitter, CLOSED, tol=1.0, hold=6),
        Waypoint(lambda: np.r_[s0[:2], lift], CLOSED, tol=0.015),
        Waypoint(lambda: np.r_[bin_xy()[:2], lift], CLOSED, tol=0.01),
        Waypoint(lambda: np.r_[bin_xy()[:2], 0.045], CLOSED, tol=0.004, speed=0.03),
        Waypoint(lambda: np.r_[bin_xy()[:2], 0.045], OPEN, tol=1.0, hold=6),
        Waypoint(lambda: np.r_[bin_xy()[:2], 0.12], OPEN, tol=0.01, speed=0.03),
    ]


def poke_cube(sim, rng, diverse):
    peg0 = _p(sim.peg.pose)
    grasp = peg0 + [-0.05 + (rng.uniform(-0.01, 0.01) if diverse else 0.0), 0, 0]
    half = float(sim.cube_half_size)
    state = {}

    def head_offset():  # peg head relative to the TCP, measured once the peg is held
        if "off" not in state:
            state["off"] = sim.peg_head_pos.cpu().numpy()[0] - _p(sim.agent.tcp.pose)
        return state["off"]

    def cube():
        return _p(sim.cube.pose)

    def goal():
        return _p(sim.goal_region.pose)

    def head_to(xyz):
        return lambda: xyz() - head_offset()

    return [
        Waypoint(lambda: grasp + [0, 0, 0.08], OPEN, tol=0.01),
        Waypoint(lambda: grasp + [0, 0, 0.005], OPEN, speed=0.03),
        Waypoint(lambda: grasp + [0, 0, 0.005], CLOSED, tol=1.0, hold=6),
        Waypoint(lambda: grasp + [0, 0, 0.03], CLOSED, tol=0.01),
        # Line the peg head up behind the cube, on the cube->goal line, then push along it slowly:
        # faster than ~0.025 m/step launches the cube off the table.
        Waypoint(head_to(lambda: np.r_[cube()[0] - half - 0.04, cube()[1], 0.03]), CLOSED, tol=0.006),
        Waypoint(head_to(lambda: np.r_[cube()[0] - half - 0.01, cube()[1], 0.022]), CLOSED, tol=0.005, speed=0.02),
        Waypoint(head_to(lambda: np.r_[goal()[0] - half, goal()[1], 0.022]), CLOSED, tol=0.004, speed=0.015, max_steps=80),
        Waypoint(head_to(lambda: np.r_[goal()[0] - half, goal()[1], 0.022]), CLOSED, tol=1.0, hold=10),
    ]


def pull_cube_tool(sim, rng, diverse):
    tool0 = _p(sim.l_shape_tool.pose)
    # Grasp near the handle's end: far cubes are at the edge of the arm's reach. Held there, the hook's weight
    # pitches the tool down, so it travels high and drops in beyond the cube.
    grasp_rel = np.array([0.03 + (rng.uniform(-0.01, 0.01) if diverse else 0.0), 0, 0])
    grasp = tool0 + grasp_rel
    hook_in = float(sim.handle_length - sim.hook_length)  # handle x where the hook's inner face starts
    half = float(sim.cube_half_size)
    c0 = _p(sim.cube.pose)
    # Put the cube in the corner between handle and hook: hook beyond the cube, handle beside it.
    tool_goal = np.r_[c0[0] - hook_in + half + 0.02, c0[1] - float(sim.width) - 0.012]
    pull = rng.uniform(0.38, 0.42) if diverse else 0.4

    return [
        Waypoint(lambda: grasp + [0, 0, 0.08], OPEN, tol=0.01),
        Waypoint(lambda: grasp + [0, 0, 0.0], OPEN, speed=0.03),
        Waypoint(lambda: grasp + [0, 0, 0.0], CLOSED, tol=1.0, hold=6),
        Waypoint(lambda: grasp + [0, 0, 0.15], CLOSED, tol=0.01),
        Waypoint(lambda: np.r_[tool_goal + grasp_rel[:2], grasp[2] + 0.15], CLOSED, tol=0.008, max_steps=80),
        Waypoint(lambda: np.r_[tool_goal + grasp_rel[:2], grasp[2] + 0.005], CLOSED, tol=0.006, speed=0.03),
        Waypoint(lambda: np.r_[tool_goal[0] + grasp_rel[0] - pull, tool_goal[1], grasp[2] + 0.005], CLOSED,
                 tol=0.008, speed=0.02, max_steps=100),
        Waypoint(lambda: np.r_[tool_goal[0] + grasp_rel[0] - pull, tool_goal[1], grasp[2] + 0.005], CLOSED, tol=1.0, hold=10),
    ]


EXPERTS = {
    "maniskill/place-sphere": place_sphere,
    "maniskill/poke-cube": poke_cube,
    "maniskill/pull-cube-tool": pull_cube_tool,
}


def make_expert(task_name: str, env, rng: np.random.Generator, diverse: bool = False) -> WaypointFollower:
    """Build the expert for the episode that `env` was just reset to."""
    if task_name not in EXPERTS:
        raise HinflowError(f"no scripted expert for {task_name!r}; experts exist for: {', '.join(sorted(EXPERTS))}")
    sim = env.sim
    waypoints = EXPERTS[task_name](sim, rng, diverse)
    return WaypointFollower(waypoints, tcp=lambda: _p(sim.agent.tcp.pose), rng=rng, diverse=diverse)
