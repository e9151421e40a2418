"""Task registry: every task-specific fact lives here as data, never as a code path.

A task names its simulator backend and env id, the paper's horizon, the controller, which bodies the
task-centric sampler puts points on (and how many), which rotation DoFs the policy may use, an initial
gripper yaw, its cameras, the randomised object ranges and the proprio the policy reads. Backends read these
fields; nothing else in the code branches on a task name.

The ManiSkill names without a suffix are the paper's task variants (the authors' `-v2` envs, rebuilt on stock
mani-skill in hinflow.envs.maniskill_variants); the stock ManiSkill tasks keep their `-v1` names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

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
    expert: str = ""  # key of the scripted expert (hinflow.experts); several variants of a task share one
    # Randomised object xy ranges, {body: ((x_min, x_max), (y_min, y_max))} as a tuple of items. For the paper
    # variants they are passed to the env (its `layout`); for stock envs they state what the env does.
    layout: tuple = ()
    # Third-person camera as (eye, target, fov in radians) for `sapien_utils.look_at`; None keeps the env's own.
    # The stock tasks state their env's own camera (applying it changes nothing).
    third_camera_pose: tuple | None = None
    wrist_camera_offset: tuple | None = None  # hand camera position in its mount link's frame; None: the env's
    hide_camera_body: bool = False  # a wrist camera moved behind its housing would look through it
    # What the policy's proprio holds, in order: "tcp_pose" (7: xyz + wxyz quaternion), "gripper_opening" (1),
    # or LIBERO's "joints" (7) + "gripper" (2).
    proprio: tuple[str, ...] = ("tcp_pose", "gripper_opening")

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
                    description=description, aliases=(name,), token=token, sticky_gripper=5,
                    expert=name, proprio=("joints", "gripper"))


def _maniskill_pair(short: str, env_name: str, horizon: int, token_v1: int, token: int, bodies, description: str,
                    expert: str, stock_layout, layout, stock_camera, third_camera_pose, wrist_camera_offset,
                    init_yaw_v1: float = 0.0) -> tuple[TaskSpec, TaskSpec]:
    """A ManiSkill task twice: the paper's variant under the plain name, the stock `-v1` env under `<name>-v1`.

    The paper variant differs in object ranges, cameras (a closer third camera, the wrist camera moved back
    from its housing) and proprio (TCP pose only, as the paper's appendix and the authors' configs); its robot
    rests with the hand turned a quarter turn from the stock wrist-camera Panda's rest pose."""
    common = dict(backend="maniskill", horizon=horizon, control_mode="pd_ee_delta_pos", bodies=bodies,
                  description=description, expert=expert)
    v1 = TaskSpec(name=f"maniskill/{short}-v1", env_id=f"{env_name}-v1", token=token_v1, layout=stock_layout,
                  init_gripper_yaw=init_yaw_v1, third_camera_pose=stock_camera, aliases=(f"{env_name}-v1", f"{short}-v1"), **common)
    paper = TaskSpec(name=f"maniskill/{short}", env_id=f"{env_name}-v2", token=token, layout=layout,
                     init_gripper_yaw=math.pi / 2, third_camera_pose=third_camera_pose,
                     wrist_camera_offset=wrist_camera_offset, hide_camera_body=True, proprio=("tcp_pose",),
                     aliases=(f"{env_name}-v2", short), **common)
    return paper, v1


TASKS: dict[str, TaskSpec] = {
    t.name: t
    for t in [
        *_maniskill_pair(
            "place-sphere", "PlaceSphere", 150, token_v1=0, token=7, expert="place_sphere",
            bodies=(
                BodyPoints("gripper", _MS_GRIPPER, 16),
                BodyPoints("sphere", ("sphere",), 10),
                BodyPoints("bin", ("bin",), 6),
            ),
            description="pick up the sphere and release it inside the bin",
            stock_layout=(("sphere", ((-0.1, -0.05), (-0.1, 0.1))), ("bin", ((0.0, 0.1), (-0.1, 0.1)))),
            layout=(("sphere", ((-0.05, 0.0), (-0.05, 0.05))), ("bin", ((0.05, 0.1), (-0.05, 0.05)))),
            stock_camera=((0.3, 0.0, 0.2), (-0.1, 0.0, 0.0), math.pi / 2),
            third_camera_pose=((0.35, 0.0, 0.2), (0.0, 0.0, 0.1), 1.0), wrist_camera_offset=(-0.03, 0.0, 0.02),
        ),
        *_maniskill_pair(
            "pull-cube-tool", "PullCubeTool", 250, token_v1=2, token=8, expert="pull_cube_tool",
            bodies=(
                BodyPoints("gripper", _MS_GRIPPER, 16),
                BodyPoints("tool", ("l_shape_tool",), 8),
                BodyPoints("cube", ("cube",), 8),
            ),
            description="use the L-shaped tool to pull the cube towards the robot",
            # At rest the stock robot's fingers close along world x and the tool handle lies along x: with
            # translation-only control it can only be grasped across its width after a quarter turn.
            init_yaw_v1=math.pi / 2,
            stock_layout=(("l_shape_tool", ((-0.3, -0.1), (-0.3, -0.1))), ("cube", ((0.05, 0.25), (-0.25, 0.05)))),
            layout=(("l_shape_tool", ((-0.2, -0.1), (-0.2, -0.1))), ("cube", ((0.05, 0.15), (0.0, 0.1)))),
            stock_camera=((0.3, 0.0, 0.5), (-0.1, 0.0, 0.1), math.pi / 2),
            third_camera_pose=((0.3, 0.2, 0.25), (0.1, 0.0, 0.1), 1.0), wrist_camera_offset=(-0.06, 0.0, 0.05),
        ),
        *_maniskill_pair(
            "poke-cube", "PokeCube", 200, token_v1=1, token=9, expert="poke_cube",
            bodies=(
                BodyPoints("gripper", _MS_GRIPPER, 10),
                BodyPoints("peg", ("peg",), 8),
                BodyPoints("cube", ("cube",), 8),
                BodyPoints("goal", ("goal_region",), 6),
            ),
            description="grasp the peg and poke the cube into the goal region",
            init_yaw_v1=math.pi / 2,  # the peg lies along x too
            # The cube's x is the peg's + 0.22 m and the goal is 0.1 m beyond the cube, in both variants.
            stock_layout=(("peg", ((-0.1, 0.1), (-0.1, 0.1))), ("cube", ((0.12, 0.32), (-0.1, 0.1)))),
            layout=(("peg", ((-0.1, 0.1), (-0.1, 0.1))), ("cube", ((0.12, 0.32), (-0.1, 0.1)))),
            stock_camera=((0.3, 0.0, 0.6), (-0.1, 0.0, 0.1), math.pi / 2),
            third_camera_pose=((0.45, 0.3, 0.25), (0.15, 0.0, 0.1), 1.0), wrist_camera_offset=(-0.08, 0.0, 0.08),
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


class TaskVariantError(HinflowError, ValueError):
    pass


# Before the paper variants took the plain ManiSkill names, those names meant the stock envs, and data and
# checkpoints recorded no env id. Such records belong to the `-v1` tasks.
_ENV_ID_BEFORE_VARIANTS = {"maniskill/place-sphere": "PlaceSphere-v1", "maniskill/pull-cube-tool": "PullCubeTool-v1",
                           "maniskill/poke-cube": "PokeCube-v1"}


def recorded_task(task: str, env_id: str | None, where: str = "") -> str:
    """The registered task that a dataset or checkpoint recorded as (`task`, `env_id`) was made on.

    A record without an env id is from before env ids were recorded (see _ENV_ID_BEFORE_VARIANTS); a task name
    the registry does not know (imported videos of another task) is returned as it is."""
    spec = next((t for t in TASKS.values() if task == t.name or task in t.aliases), None)
    if spec is None:
        return task
    env_id = env_id or _ENV_ID_BEFORE_VARIANTS.get(spec.name, spec.env_id)
    if env_id == spec.env_id:
        return spec.name
    same_env = [t.name for t in TASKS.values() if t.env_id == env_id]
    if same_env:
        return same_env[0]
    raise TaskVariantError(f"{where or 'record'}: made on env {env_id!r}, which no registered task uses "
                           f"(task {spec.name!r} is {spec.env_id!r})")


def check_same_task(found: str, wanted: str, where: str) -> None:
    """One-line error when data of one task (variant) is about to be used for another."""
    if found != wanted:
        a, b = get_task(found), get_task(wanted)
        raise TaskVariantError(f"{where} holds data of {a.name} ({a.env_id}), not of {b.name} ({b.env_id}): "
                               f"use --task {a.name}, or collect data for {b.name} into another folder")


def task_index(name: str) -> int:
    """Stable integer id of a task: the planner's task token (fixed in the registry, see TaskSpec.token)."""
    return get_task(name).token


def task_embedding(name: str) -> "np.ndarray":
    emb = np.zeros(len(TASKS), np.float32)
    emb[task_index(name)] = 1.0
    return emb
