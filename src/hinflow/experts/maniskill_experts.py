"""Scripted experts for the ManiSkill tasks, reading privileged state from `env.sim` (ManiSkill's env)."""
from __future__ import annotations

import numpy as np

from hinflow.experts.waypoints import CLOSED, OPEN, Waypoint

ACTION_SCALE = 0.1  # metres per unit action of pd_ee_delta_pos (its pos_lower/upper are +-0.1)
FAR_REACH = 0.785  # m from the Panda's base: beyond it a gripper-down TCP stalls at table height (PullCubeTool)


def _p(x) -> np.ndarray:
    return x.p.detach().cpu().numpy()[0].astype(np.float64)


PLACE_LIFT, PLACE_LOWERED = 0.1, 0.045  # PlaceSphere: TCP height carrying the sphere, and lowered into the bin


def place_sphere(sim, rng, diverse):
    s0 = _p(sim.obj.pose)
    jitter = rng.uniform(-0.003, 0.003, 3) * [1, 1, 0] if diverse else np.zeros(3)
    lift = rng.uniform(0.08, 0.14) if diverse else PLACE_LIFT

    def bin_xy():
        return _p(sim.bin.pose)

    return [
        Waypoint(lambda: s0 + [0, 0, 0.08] + jitter, OPEN, tol=0.01),
        Waypoint(lambda: s0 + [0, 0, -0.002] + jitter, OPEN, speed=0.03),
        Waypoint(lambda: s0 + [0, 0, -0.002] + jitter, CLOSED, tol=1.0, hold=6),
        Waypoint(lambda: np.r_[s0[:2], lift], CLOSED, tol=0.015),
        Waypoint(lambda: np.r_[bin_xy()[:2], lift], CLOSED, tol=0.01),
        Waypoint(lambda: np.r_[bin_xy()[:2], PLACE_LOWERED], CLOSED, tol=0.004, speed=0.03),
        Waypoint(lambda: np.r_[bin_xy()[:2], PLACE_LOWERED], OPEN, tol=1.0, hold=6),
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
    """Hook the cube with the L-tool's hook and pull it towards the robot.

    The tool is grasped near the handle's start: far cubes sit at the edge of the arm's reach with the gripper
    pointing down (~0.78 m from the base). Held there the hook's weight pitches the tool down, so the tool
    travels beside the cube (hook clear of it), is lowered to the table beyond the cube, slides sideways until
    the cube sits in the corner of handle and hook, and pulls. Where the side position is out of reach, the tool
    comes from behind, high, and drops in beyond the cube.
    """
    tool0 = _p(sim.l_shape_tool.pose)
    c0 = _p(sim.cube.pose)
    base = _p(sim.agent.robot.get_links()[0].pose)
    yaw = 2 * np.arctan2(float(sim.cube.pose.q[0, 3]), float(sim.cube.pose.q[0, 0]))  # z-rotation only
    half = float(sim.cube_half_size)
    reach_x = half * (abs(np.cos(yaw)) + abs(np.sin(yaw)))  # the turned cube's half extent along x (and y)
    hook_in = float(sim.handle_length - sim.hook_length)
    handle_half = float(sim.width) / 2
    y_pull = c0[1] - reach_x - handle_half - 0.005  # TCP y with the handle just beside the cube

    def tcp_x(grasp_x, margin):  # TCP x that puts the hook's inner face `margin` beyond the cube
        return c0[0] + reach_x + margin - hook_in + grasp_x

    grasp_rel, margin = np.array([0.03, 0, 0]), 0.015
    # With the gripper pointing down the TCP reaches ~0.78 m from the base near the table. Farther pull positions
    # take the tool 1 cm nearer its end and a 5 mm tighter margin: 1.5 cm of reach, for a grasp that holds less
    # firmly, so only where the default cannot reach.
    if np.hypot(tcp_x(grasp_rel[0], margin) - base[0], y_pull - base[1]) > FAR_REACH:
        grasp_rel, margin = np.array([0.02, 0, 0]), 0.01
    x = tcp_x(grasp_rel[0], margin)
    grasp = tool0 + grasp_rel
    y_side = c0[1] - reach_x - 2 * float(sim.width) - 0.01  # hook entirely beside the cube
    side_reachable = np.hypot(x - base[0], y_side - base[1]) < 0.80
    y_travel = min(y_side, grasp[1]) if side_reachable else y_pull
    travel_z = grasp[2] + (0.1 if side_reachable else 0.2)  # high enough that the sagging hook clears the cube
    low = grasp[2] + 0.005
    pull = rng.uniform(0.43, 0.47) if diverse else 0.45  # 0.4 left the farthest cubes just short of the 0.6 m radius
    # Both variants succeed with the cube within 0.6 m of the base. The paper variant's cubes start 0.67-0.77 m out
    # and its goal disc (goal_radius) is that 0.6 m: pull only what it takes, with 10 cm to spare. Stock v1 declares
    # goal_radius 0.3 (unused by its success test), so aiming inside it always takes the full pull there, as before.
    pull = min(pull, float(np.hypot(*(c0 - base)[:2])) - float(sim.goal_radius) + 0.1)

    # At the edge of reach the travel and lowering targets may be unreachable: stop pressing after 8 stalled
    # steps rather than the full max_steps, which leaves the horizon enough time for the long pull.
    stall = 8
    return [
        Waypoint(lambda: grasp + [0, 0, 0.08], OPEN, tol=0.01),
        Waypoint(lambda: grasp, OPEN, speed=0.03),
        Waypoint(lambda: grasp, CLOSED, tol=1.0, hold=6),
        Waypoint(lambda: np.r_[grasp[:2], travel_z], CLOSED, tol=0.01, patience=stall),
        Waypoint(lambda: np.r_[grasp[0], y_travel, travel_z], CLOSED, tol=0.01, patience=stall),
        Waypoint(lambda: np.r_[x, y_travel, travel_z], CLOSED, tol=0.01, max_steps=60, patience=stall),
        Waypoint(lambda: np.r_[x, y_travel, low], CLOSED, tol=0.008, speed=0.03, max_steps=40, patience=stall),
        Waypoint(lambda: np.r_[x, y_pull, low], CLOSED, tol=0.006, speed=0.02, max_steps=40, patience=stall),
        Waypoint(lambda: np.r_[x - pull, y_pull, low], CLOSED, tol=0.008, speed=0.02, max_steps=100, patience=stall),
        Waypoint(lambda: np.r_[x - pull, y_pull, low], CLOSED, tol=1.0, hold=10),
    ]


def place_sphere_from_state(sim, rng):
    """PlaceSphere's expert started from whatever state a policy left the scene in: its waypoints built from the
    current sphere position, and the phase to start at read from the state (held or not, above the bin or not,
    lowered or not), so that from a state the expert itself passes through it goes on as the expert would.
    None where no expert can go on: the sphere has left the table."""
    s, hand, bin_p = _p(sim.obj.pose), tcp(sim), _p(sim.bin.pose)
    if s[2] < -0.01:  # below the table top: fallen off
        return None
    wps = place_sphere(sim, rng, diverse=False)
    r = float(sim.radius)
    opening = float(sim.agent.robot.get_qpos()[0, -2:].sum())
    # Held: the sphere between the fingers with the fingers closed on it (geometry, not contact forces: a state
    # just copied into a scene has no contacts computed yet).
    held = np.linalg.norm(s - hand) < 0.02 and opening < 2 * r + 0.006
    if held:
        if np.linalg.norm(hand[:2] - bin_p[:2]) < 0.01:  # above the bin: lower, or open once lowered
            return wps, (6 if hand[2] < PLACE_LOWERED + 0.004 else 5)
        return wps, (4 if hand[2] >= PLACE_LIFT - 0.015 else 3)  # carry over the bin at lift height; lift first
    if np.linalg.norm(s[:2] - bin_p[:2]) < 0.02 and s[2] < bin_p[2] + r + 0.02:  # in the bin: back off
        return wps, 7
    if np.linalg.norm(hand[:2] - s[:2]) < 0.01:  # over the sphere: close once down at it, else go down
        return wps, (2 if abs(hand[2] - (s[2] - 0.002)) < 0.006 else 1)
    return wps, 0


EXPERTS = {  # keyed by TaskSpec.expert: the stock and paper variants of a task share one
    "place_sphere": place_sphere,
    "poke_cube": poke_cube,
    "pull_cube_tool": pull_cube_tool,
}


# Experts that can start from any state a policy reaches (hinflow.planner.oracle), keyed like EXPERTS:
# sim, rng -> (waypoints, index to start at), or None where the task cannot be finished from the state.
FROM_STATE = {
    "place_sphere": place_sphere_from_state,
}


def tcp(sim) -> np.ndarray:
    return _p(sim.agent.tcp.pose)
