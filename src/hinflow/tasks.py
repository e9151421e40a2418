"""Task registry: every task-specific fact lives here as data, never as a code path.

A task names its simulator backend and env id, the paper's horizon, the controller, which bodies the
task-centric sampler puts points on (and how many), which rotation DoFs the policy may use, and an initial
gripper yaw. Backends read these fields; nothing else in the code branches on a task name.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from hinflow.errors import HinflowError


@dataclass(frozen=True)
class BodyPoints:
    """`count` query points sampled uniformly inside the union of the segmentation masks of `seg_names`."""

    name: str
    seg_names: tuple[str, ...]
    count: int


@dataclass(frozen=True)
class TaskSpec:
    name: str
    backend: str  # "maniskill" | "libero"
    env_id: str
    horizon: int  # the paper's episode length, not the simulator's default time limit
    control_mode: str
    bodies: tuple[BodyPoints, ...]  # third-person query points, in this order
    rotation_dofs: tuple[str, ...] = ()  # subset of ("roll", "pitch", "yaw") the policy may command
    init_gripper_yaw: float = 0.0  # radians about world z, applied after every reset
    third_camera: str = "base_camera"
    wrist_camera: str = "hand_camera"
    wrist_points: int = 32  # fixed double grid on the wrist view
    description: str = ""
    aliases: tuple[str, ...] = field(default=())
    token: int = -1  # the planner's task token; fixed per task so adding tasks never renumbers recorded data
    # Online exploration: once the (noisy) gripper command changes sign, hold the new state this many steps
    # (the paper's sticky gripper: opening or closing takes several consistent frames). LIBERO only, as in the paper.
    sticky_gripper: int = 0

    @property
    def third_points(self) -> int:
        return sum(b.count for b in self.bodies)


# Gripper = hand + both fingers (the links a person would call "the gripper" in the third-person view).
_MS_GRIPPER = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
_LIBERO_GRIPPER = ("gripper0_right_gripper", "gripper0_leftfinger", "gripper0_finger_joint1_tip",
                   "gripper0_rightfinger", "gripper0_finger_joint2_tip")


def _libero(name: str, bddl: str, horizon: int, bodies: tuple[BodyPoints, ...], token: int, description: str,
            rotation_dofs: tuple[str, ...] = ()) -> TaskSpec:
    """A LIBERO task: a shipped libero_90 BDDL file, OSC_POSE control, agentview + eye-in-hand cameras."""
    return TaskSpec(name=f"libero/{name}", backend="libero", env_id=f"libero_90/{bddl}", horizon=horizon,
                    control_mode="OSC_POSE", bodies=(BodyPoints("gripper", _LIBERO_GRIPPER, 16),) + bodies,
                    rotation_dofs=rotation_dofs, third_camera="agentview", wrist_camera="robot0_eye_in_hand",
                    description=description, aliases=(name,), token=token, sticky_gripper=5)


TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in [
        TaskSpec(
            name="maniskill/place-sphere",
            backend="maniskill",
            env_id="PlaceSphere-v1",
            horizon=150,
            control_mode="pd_ee_delta_pos",
            bodies=(
                BodyPoints("gripper", _MS_GRIPPER, 16),
                BodyPoints("sphere", ("sphere",), 10),
                BodyPoints("bin", ("bin",), 6),
            ),
            description="pick up the sphere and release it inside the bin",
            aliases=("PlaceSphere-v1", "place-sphere"),
            token=0,
        ),
        TaskSpec(
            name="maniskill/pull-cube-tool",
            backend="maniskill",
            env_id="PullCubeTool-v1",
            horizon=250,
            control_mode="pd_ee_delta_pos",
            bodies=(
                BodyPoints("gripper", _MS_GRIPPER, 16),
                BodyPoints("tool", ("l_shape_tool",), 8),
                BodyPoints("cube", ("cube",), 8),
            ),
            # At rest the fingers close along world x and the tool handle lies along x: with translation-only
            # control it can only be grasped across its width after a quarter turn.
            init_gripper_yaw=math.pi / 2,
            description="use the L-shaped tool to pull the cube towards the robot",
            aliases=("PullCubeTool-v1", "pull-cube-tool"),
            token=2,
        ),
        TaskSpec(
            name="maniskill/poke-cube",
            backend="maniskill",
            env_id="PokeCube-v1",
            horizon=200,
            control_mode="pd_ee_delta_pos",
            bodies=(
                BodyPoints("gripper", _MS_GRIPPER, 10),
                BodyPoints("peg", ("peg",), 8),
                BodyPoints("cube", ("cube",), 8),
                BodyPoints("goal", ("goal_region",), 6),
            ),
            init_gripper_yaw=math.pi / 2,  # the peg lies along x too
            description="grasp the peg and poke the cube into the goal region",
            aliases=("PokeCube-v1", "poke-cube"),
            token=1,
        ),
        # The paper's LIBERO tasks, on the closest BDDL files the package ships (libero_90 scenes).
        _libero("place-butter", "LIVING_ROOM_SCENE2_pick_up_the_butter_and_put_it_in_the_basket", 250,
                (BodyPoints("butter", ("butter_1_main",), 16),), token=3,
                description="pick up the butter and put it in the basket"),
        _libero("place-book", "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_left_compartment_of_the_caddy",
                200, (BodyPoints("book", ("black_book_1_main",), 16),), token=4, rotation_dofs=("yaw",),
                description="pick up the book and place it in the left compartment of the caddy"),
        _libero("hide-chocolate",
                "KITCHEN_SCENE10_put_the_chocolate_pudding_in_the_top_drawer_of_the_cabinet_and_close_it", 300,
                (BodyPoints("chocolate", ("chocolate_pudding_1_main",), 8),
                 BodyPoints("drawer", ("wooden_cabinet_1_cabinet_top",), 8)), token=5,
                description="put the chocolate pudding in the top drawer of the cabinet and close it"),
        _libero("close-microwave", "KITCHEN_SCENE6_close_the_microwave", 300,
                (BodyPoints("mug", ("white_yellow_mug_1_main",), 8),
                 BodyPoints("door", ("microwave_1_microdoorroot",), 8)), token=6,
                description="move the mug out of the way and close the microwave"),
    ]
}
assert sorted(t.token for t in TASKS.values()) == list(range(len(TASKS))), "task tokens must be 0..n-1, unique"


class UnknownTaskError(HinflowError, ValueError):
    pass


def get_task(name: str) -> TaskSpec:
    """Look a task up by its name or an alias; an unknown name lists every valid choice."""
    if name in TASKS:
        return TASKS[name]
    for spec in TASKS.values():
        if name in spec.aliases:
            return spec
    choices = ", ".join(sorted(TASKS))
    raise UnknownTaskError(f"unknown task {name!r}; valid tasks: {choices}")


def task_index(name: str) -> int:
    """Stable integer id of a task: the planner's task token (fixed in the registry, see TaskSpec.token)."""
    return get_task(name).token


def task_embedding(name: str) -> "np.ndarray":
    import numpy as np

    emb = np.zeros(len(TASKS), np.float32)
    emb[task_index(name)] = 1.0
    return emb
