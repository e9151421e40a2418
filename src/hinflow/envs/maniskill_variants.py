"""The paper's ManiSkill task variants (PlaceSphere-v2, PullCubeTool-v2, PokeCube-v2) on stock mani-skill.

The paper's authors ran their own `-v2` versions of three stock tasks. Each variant here subclasses the stock
`-v1` env and changes only what differs: the randomised object ranges (the `layout` the task registry passes
in), for PullCubeTool a goal disc drawn around the robot base and for PokeCube a larger cube; neither variant
turns its cube about z (the stock envs do). Success rules are the stock ones. Cameras, the wrist-camera mount
and the proprio are task-registry data applied by hinflow.envs.maniskill, so they are not here.

Importing this module registers the variants with ManiSkill and gymnasium, so any program can build the paper's
tasks with stock calls: `import hinflow.envs.maniskill_variants` then `gym.make("PlaceSphere-v2", obs_mode=...)`
(no extra kwargs: the ranges default to the task registry's).
"""
from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.envs.tasks.tabletop.place_sphere import PlaceSphereEnv
from mani_skill.envs.tasks.tabletop.poke_cube import PokeCubeEnv
from mani_skill.envs.tasks.tabletop.pull_cube_tool import PullCubeToolEnv
from mani_skill.utils.building import actors
from mani_skill.utils.registration import REGISTERED_ENVS, register_env
from mani_skill.utils.structs import Pose
from transforms3d.euler import euler2quat

from hinflow.tasks import TASKS

_FLAT = euler2quat(0, np.pi / 2, 0)  # ManiSkill's target discs are built along x: this lays them on the table


def _uniform(lo_hi, b: int) -> torch.Tensor:
    lo, hi = lo_hi
    return torch.rand(b) * (hi - lo) + lo


def _place(actor, xy: torch.Tensor, z: float, q=(1, 0, 0, 0)) -> torch.Tensor:
    """Put `actor` at (xy, z) in every sub-scene, unrotated unless `q` says otherwise; returns the positions."""
    p = torch.zeros((len(xy), 3))
    p[:, :2] = xy
    p[:, 2] = z
    actor.set_pose(Pose.create_from_pq(p=p, q=q))
    return p


class _Layout:
    """Takes the task registry's {body: ((x_min, x_max), (y_min, y_max))} ranges as the env's `layout` kwarg, before
    the stock env's constructor builds the scene. Mixed in ahead of the stock env class."""

    SUPPORTED_ROBOTS = ["panda", "panda_wristcam"]

    def __init__(self, *args, layout=(), **kwargs):
        self.layout = {body: (tuple(x), tuple(y)) for body, (x, y) in dict(layout or registry_layout(type(self))).items()}
        super().__init__(*args, **kwargs)

    def _xy(self, body: str, b: int) -> torch.Tensor:
        (x, y) = self.layout[body]
        return torch.stack([_uniform(x, b), _uniform(y, b)], -1)


class PlaceSphereV2Env(_Layout, PlaceSphereEnv):
    """Sphere and bin closer together and nearer the robot's centre line than in v1; same success rule."""

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.table_scene.initialize(env_idx)
            _place(self.obj, self._xy("sphere", b), self.radius)
            _place(self.bin, self._xy("bin", b), self.block_half_size[0])


class PullCubeToolV2Env(_Layout, PullCubeToolEnv):
    """The cube starts 0.67-0.77 m from the robot base (v1: up to 0.9 m, at the edge of the arm's reach), not turned
    about z; success as in v1 (its xy within 0.6 m of the base), shown as a red/white disc of that radius."""

    goal_radius = 0.6

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self.goal_region = actors.build_red_white_target(
            self.scene, radius=self.goal_radius, thickness=1e-5, name="goal_region", add_collision=False,
            body_type="kinematic", initial_pose=sapien.Pose(p=[0, 0, 1e-3]))

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.scene_builder.initialize(env_idx)
            base = self.agent.robot.get_links()[0].pose.p[0]
            _place(self.goal_region, base[:2].expand(b, 2), 1e-3, _FLAT)
            _place(self.l_shape_tool, self._xy("l_shape_tool", b), self.height / 2)
            _place(self.cube, self._xy("cube", b), self.cube_half_size)


class PokeCubeV2Env(_Layout, PokeCubeEnv):
    """A 5 cm cube (v1: 4 cm) not turned about z; same placement rule (cube 0.22 m beyond the peg's centre, goal
    0.1 m beyond the cube) and the same success rule (cube in the goal region, robot static)."""

    cube_half_size = 0.025
    CUBE_BEYOND_PEG = PokeCubeEnv.peg_half_length + 0.1

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.table_scene.initialize(env_idx)
            peg = _place(self.peg, self._xy("peg", b), self.peg_half_width)
            cube_xy = torch.stack([peg[:, 0] + self.CUBE_BEYOND_PEG, _uniform(self.layout["cube"][1], b)], -1)
            _place(self.cube, cube_xy, self.cube_half_size)
            _place(self.goal_region, cube_xy + torch.tensor([0.05 + self.goal_radius, 0]), 1e-3, _FLAT)


VARIANTS = {"PlaceSphere-v2": (PlaceSphereV2Env, 150), "PullCubeTool-v2": (PullCubeToolV2Env, 250),
            "PokeCube-v2": (PokeCubeV2Env, 200)}


def registry_layout(cls) -> tuple:
    """The task registry's object ranges for the variant `cls`: what a plain `gym.make("PlaceSphere-v2")` builds."""
    env_id = next(i for i, (c, _) in VARIANTS.items() if c is cls)
    return next(spec.layout for spec in TASKS.values() if spec.env_id == env_id)


def register_variants() -> None:
    """Register the variants with ManiSkill (idempotent). Refuses to shadow an env of the same id from elsewhere."""
    for env_id, (cls, horizon) in VARIANTS.items():
        current = REGISTERED_ENVS.get(env_id)
        if current is not None:
            if current.cls is not cls:
                raise RuntimeError(f"an env {env_id!r} is already registered ({current.cls}); hinflow's would shadow it")
            continue
        register_env(env_id, max_episode_steps=horizon)(cls)


# `import hinflow.envs.maniskill_variants` is all another program needs before gym.make("PlaceSphere-v2").
register_variants()
