"""The oracle planner: flows that are right by construction, for simulated tasks.

At each planning step it copies the simulator's state into a second scene of the task (ManiSkill: physics
only, no cameras; LIBERO: the acting scene played ahead on a copy of its MuJoCo data and put back,
hinflow.envs.libero_physics), lets the task's scripted expert go on from that state for the planner's horizon,
and returns where the current query points go over those steps, in the planner's output format: (V, H, N, 2)
positions in [0, 1] of the same query points, views in VIEWS order. The points are attached to the bodies they lie on and carried by
the bodies' simulated poses, as the ground-truth tracker does; the wrist camera rides on its link. Where the
expert cannot go on (an object has left the table) the flows are zero motion, counted in `stats`.

It measures how good the flows must be for the online phase to work, apart from how good a learned planner is.
The word `oracle` in place of a planner checkpoint path selects it (`--planner oracle`); it is built beside the
env it plans in, since it reads that env's simulator state.
"""
from __future__ import annotations

import time

import numpy as np

from hinflow.envs.base import VIEWS
from hinflow.errors import HinflowError
from hinflow.experts import check_state_expert, expert_from_state
from hinflow.tracking.geometry import backproject, invert, pixel_index, project, transform
from hinflow.tracking.label import FLOW_HORIZON

ORACLE = "oracle"


def is_oracle(planner) -> bool:
    """Whether a planner argument (a checkpoint path, or the word `oracle`) names the oracle."""
    return planner is not None and str(planner) == ORACLE


class OraclePlanner:
    is_oracle = True

    def __init__(self, env, horizon: int = FLOW_HORIZON, sapien_arm: bool = True):
        """sapien_arm=False: the camera-free scene keeps ManiSkill's own arm controller (to measure what
        hinflow.envs.maniskill_fast_arm saves)."""
        if not hasattr(env, "physics_copy"):
            raise HinflowError(f"{env.spec_.name}: oracle flows need a simulator whose state can be copied "
                               f"(ManiSkill and LIBERO tasks)")
        check_state_expert(env.spec_.name)
        self.env, self.horizon = env, horizon
        self.physics = env.physics_copy() if sapien_arm else env.physics_copy(sapien_arm=False)
        self.mounts = {view: env.camera_mount(view) for view in VIEWS}
        self.rng = np.random.default_rng(0)  # the expert runs without video diversity: nothing is drawn from it
        # plans made, plans with no expert (zero motion), seconds spent planning
        self.stats = {"plans": 0, "no_expert": 0, "seconds": 0.0}
        self.last_gripper = None  # the expert's gripper command at each step of the last plan (None: no expert)

    def predict_from_obs(self, obs: dict, points: np.ndarray) -> np.ndarray:
        """Query points (V, N, 2) in [0, 1] of the observation `obs` just returned by the env -> their positions
        over the next `horizon` expert steps, (V, horizon, N, 2) in [0, 1]."""
        self.stats["plans"] += 1
        out, gripper = self.rollout(obs, points, hold_gripper=False)
        self.stats["no_expert"] += gripper is None
        self.last_gripper = gripper
        return out

    def plan_holding(self, obs: dict, points: np.ndarray) -> np.ndarray:
        """The plan had the expert held its gripper command of the first step for the whole horizon: where a grasp
        or release lies ahead, the continuation without it (hinflow.planner.perturbed's `blur`). Not counted
        as a plan; `last_gripper` stays the acting plan's."""
        return self.rollout(obs, points, hold_gripper=True)[0]

    def rollout(self, obs: dict, points: np.ndarray, hold_gripper: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """The expert played on from the env's state: (plan (V, horizon, N, 2) in [0, 1], its gripper command at
        each step, or None where no expert goes on from this state and the plan is zero motion)."""
        start = time.perf_counter()
        self.physics.copy_from(self.env)
        expert = expert_from_state(self.env.spec_.name, self.physics.sim, self.rng)
        if expert is None:
            out, gripper = np.repeat(points[:, None], self.horizon, 1).astype(np.float32), None
        else:
            actions = []

            def act():  # the expert's action, kept: its gripper commands tell where the plan's events are
                action = np.array(expert.act(), copy=True)
                if hold_gripper and actions:
                    action[-1] = actions[0][-1]
                actions.append(action)
                return action

            poses = self.physics.play(act, self.horizon)
            gripper = np.array([a[-1] for a in actions], np.float32)
            out = np.stack([carry_points(obs, view, points[v], poses, self.mounts[view]) for v, view in enumerate(VIEWS)])
        self.stats["seconds"] += time.perf_counter() - start
        return out, gripper

    # what the agent calls on any planner
    def to(self, device) -> "OraclePlanner":
        return self

    def eval(self) -> "OraclePlanner":
        return self

    def close(self) -> None:
        self.physics.close()


def carry_points(obs: dict, view: str, points: np.ndarray, poses: np.ndarray, mount: int | None) -> np.ndarray:
    """Query points (N, 2) in [0, 1] of `view` in the observation `obs`, carried by the bodies' poses over the
    steps after it, (H, B, 4, 4) -> (H, N, 2) in [0, 1]. Each point is lifted with the rendered depth and attached
    to the body its segmentation id names; `mount` is the body the camera rides on (None: a fixed camera)."""
    depth, seg = obs["depth"][view], obs["seg"][view]
    K, E = obs["cams"][view]["K"], obs["cams"][view]["E"]
    size = depth.shape[1]
    q = points.astype(np.float64) * size
    row, col, inside = pixel_index(q, *depth.shape)
    z0, body = depth[row, col].astype(np.float64), seg[row, col].astype(np.int64)
    poses0 = obs["body_poses"].astype(np.float64)
    local = transform(invert(poses0[body]), backproject(q, z0, K, E))  # (N, 3) in each point's body frame
    world = transform(poses[:, body], local[None])  # (H, N, 3)
    if mount is not None:  # the camera moves with its body: E_t = E_0 . mount_0 . mount_t^-1
        E4 = np.vstack([E, [0, 0, 0, 1]])
        E = (E4 @ poses0[mount] @ invert(poses[:, mount]))[:, :3]
    uv, _ = project(world, K, E)
    valid = inside & (z0 > 0)  # no depth at the query (nothing hit): the point stays where it was asked
    uv = np.where(valid[None, :, None], uv, q[None])
    return (uv / size).astype(np.float32)
