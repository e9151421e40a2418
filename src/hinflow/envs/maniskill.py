"""ManiSkill3 backend: two cameras, segmentation, depth, camera parameters and body poses per step."""
from __future__ import annotations

import logging

import gymnasium as gym
import numpy as np
import sapien
import torch

from hinflow.envs.base import check_image_size
from hinflow.envs.light_panda import register_light_panda, register_stock_panda
from hinflow.envs.maniskill_variants import VARIANTS, register_variants
from hinflow.tasks import TaskSpec

# Warnings mani-skill prints for what this backend does on purpose: it re-registers panda_wristcam with the light
# meshes, and the stock PlaceSphere builds its sphere and bin without an initial pose (harmless on a CPU scene
# of one env). They would bury every command's output.
_EXPECTED_WARNINGS = ("Overriding registered agent", "No initial pose set for actor builder")


class _DropExpectedWarnings(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(_EXPECTED_WARNINGS)


def quiet_mani_skill() -> None:
    """Drop mani-skill's expected warnings; every other message still shows. Idempotent."""
    from mani_skill.utils.logging_utils import logger

    if not any(isinstance(f, _DropExpectedWarnings) for f in logger.filters):
        logger.addFilter(_DropExpectedWarnings())


def _np(x):
    return x.detach().cpu().numpy()[0] if hasattr(x, "detach") else np.asarray(x)[0]


def _pose7_to_mat(raw: np.ndarray) -> np.ndarray:
    """(N, 7) [x y z qw qx qy qz] -> (N, 4, 4)."""
    p, q = raw[:, :3], raw[:, 3:] / np.linalg.norm(raw[:, 3:], axis=1, keepdims=True)
    w, x, y, z = q.T
    m = np.zeros((len(raw), 4, 4), np.float64)
    m[:, 0, 0] = 1 - 2 * (y * y + z * z)
    m[:, 0, 1] = 2 * (x * y - z * w)
    m[:, 0, 2] = 2 * (x * z + y * w)
    m[:, 1, 0] = 2 * (x * y + z * w)
    m[:, 1, 1] = 1 - 2 * (x * x + z * z)
    m[:, 1, 2] = 2 * (y * z - x * w)
    m[:, 2, 0] = 2 * (x * z - y * w)
    m[:, 2, 1] = 2 * (y * z + x * w)
    m[:, 2, 2] = 1 - 2 * (x * x + y * y)
    m[:, :3, 3] = p
    m[:, 3, 3] = 1
    return m


PROPRIO_FIELDS = {"tcp_pose": 7, "gripper_opening": 1}  # TCP xyz + wxyz quaternion; sum of both finger joints


def sensor_configs(spec: TaskSpec, image_size: int) -> dict:
    """ManiSkill `sensor_configs`: every camera at `image_size`, and the task's own camera poses where it sets them."""
    cfg: dict = dict(width=image_size, height=image_size)
    if spec.third_camera_pose is not None:
        from mani_skill.utils import sapien_utils

        eye, target, fov = spec.third_camera_pose
        pose = sapien_utils.look_at(eye=list(eye), target=list(target))
        cfg[spec.third_camera] = dict(pose=pose.raw_pose[0].tolist(), fov=float(fov))
    if spec.wrist_camera_offset is not None:
        cfg[spec.wrist_camera] = dict(pose=[*map(float, spec.wrist_camera_offset), 1.0, 0.0, 0.0, 0.0])
    return cfg


class ManiSkillEnv(gym.Env):
    """gymnasium env over one ManiSkill3 task at num_envs=1 on the CPU physics and renderer."""

    metadata = {"render_modes": []}

    def __init__(self, spec: TaskSpec, image_size: int = 128, light_robot: bool = True, record_poses: bool = True):
        """record_poses=False drops `body_poses` from observations (only to measure what tracking costs)."""
        torch.set_num_threads(1)  # ManiSkill's tensor glue is ~2x slower with more threads on 2 cores
        import mani_skill.envs  # noqa: F401  (registers the tasks)

        quiet_mani_skill()
        register_light_panda() if light_robot else register_stock_panda()
        register_variants()
        self.spec_ = spec
        self.record_poses = record_poses
        self.image_size = check_image_size(image_size)
        self._env = gym.make(
            spec.env_id,
            obs_mode="rgb+depth+segmentation",
            control_mode=spec.control_mode,
            sim_backend="physx_cpu",
            render_backend="cpu",
            num_envs=1,
            robot_uids="panda_wristcam",
            sensor_configs=sensor_configs(spec, self.image_size),
            max_episode_steps=spec.horizon,
            # Rebuild the scene at every reset: PhysX keeps solver state across a plain reset that no state
            # setter clears, and episodes then depend on the ones run before them in the same env (a PullCubeTool
            # expert episode failed first and succeeded after 19 others). Costs ~0.25-0.4 s per reset; see
            # docs/reliability.md.
            reconfiguration_freq=1,
            **({"layout": spec.layout} if spec.env_id in VARIANTS else {}),
        )
        self.u = self._env.unwrapped
        self._check_proprio()
        if spec.hide_camera_body:
            self._hide_camera_body()
        self._cams = {"third": spec.third_camera, "wrist": spec.wrist_camera}
        low, high = self._env.action_space.low, self._env.action_space.high
        self.action_space = gym.spaces.Box(np.asarray(low).reshape(-1), np.asarray(high).reshape(-1), dtype=np.float32)
        self._t = 0
        self._index_bodies()

    def _check_proprio(self):
        unknown = [f for f in self.spec_.proprio if f not in PROPRIO_FIELDS]
        if unknown:
            raise ValueError(f"task {self.spec_.name}: unknown proprio fields {unknown}; ManiSkill gives {list(PROPRIO_FIELDS)}")

    def _hide_camera_body(self) -> bool:
        """Make the wrist camera's housing invisible to every camera (and to segmentation). True if it was shown."""
        import sapien

        changed = False
        for obj in self.u.agent.robot.links_map["camera_link"]._objs:
            body = obj.entity.find_component_by_type(sapien.render.RenderBodyComponent)
            if body is not None and body.visibility != 0.0:
                body.visibility, changed = 0.0, True
        return changed

    # -- segmentation ids -> bodies --------------------------------------------------------------
    def _index_bodies(self):
        id_map = self.u.segmentation_id_map
        n = max(id_map) + 1
        self.body_names = ["background"] * n
        self._body_objs = [None] * n
        for i, obj in id_map.items():
            self.body_names[i] = obj.name
            self._body_objs[i] = obj

    def seg_ids(self, names) -> list[int]:
        """Segmentation ids of the bodies called `names` (exact names as ManiSkill gives them)."""
        missing = [nm for nm in names if nm not in self.body_names]
        if missing:
            raise KeyError(f"bodies {missing} not in this scene; present: {sorted(set(self.body_names))}")
        return [i for i, nm in enumerate(self.body_names) if nm in names]

    def _body_poses(self) -> np.ndarray:
        raw = np.stack([_np(o.pose.raw_pose) if o is not None else np.array([0, 0, 0, 1, 0, 0, 0.0])
                        for o in self._body_objs])
        return _pose7_to_mat(raw).astype(np.float32)

    # -- observation ---------------------------------------------------------------------------
    def _convert(self, raw) -> dict:
        obs = {"rgb": {}, "depth": {}, "seg": {}, "cams": {}}
        for view, cam in self._cams.items():
            d = raw["sensor_data"][cam]
            obs["rgb"][view] = _np(d["rgb"])
            obs["depth"][view] = _np(d["depth"])[..., 0].astype(np.float32) / 1000.0  # int16 mm -> m
            obs["seg"][view] = _np(d["segmentation"])[..., 0].astype(np.int32)
            p = raw["sensor_param"][cam]
            obs["cams"][view] = {"K": _np(p["intrinsic_cv"]).astype(np.float64), "E": _np(p["extrinsic_cv"]).astype(np.float64)}
        fields = {"tcp_pose": lambda: _np(raw["extra"]["tcp_pose"]).astype(np.float32),
                  "gripper_opening": lambda: _np(raw["agent"]["qpos"]).astype(np.float32)[-2:].sum(keepdims=True)}
        obs["proprio"] = np.concatenate([fields[f]() for f in self.spec_.proprio])
        obs["qpos"] = _np(raw["agent"]["qpos"]).astype(np.float32)  # recorded for exports (ATM's extra_states)
        obs["tcp_pos"] = fields["tcp_pose"]()[:3]  # for diagnosis only, whatever the proprio holds
        obs["gripper_opening"] = float(fields["gripper_opening"]()[0])
        if self.record_poses:
            obs["body_poses"] = self._body_poses()
        return obs

    def _apply_init_yaw(self):
        agent = self.u.agent
        qpos = agent.robot.get_qpos().clone()
        # Joint 7 turns the hand about its own axis, which points straight down at the rest pose.
        qpos[..., 6] = torch.clamp(qpos[..., 6] + self.spec_.init_gripper_yaw, -2.8973, 2.8973)
        agent.reset(qpos)
        agent.controller.reset()

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        raw, info = self._env.reset(seed=seed, options=options)
        names = self.body_names
        self._index_bodies()  # the rebuilt scene has new body objects (the same names at the same ids)
        if self.body_names != names:
            raise RuntimeError(f"{self.spec_.name}: the rebuilt scene numbers its bodies differently")
        if self.spec_.hide_camera_body and self._hide_camera_body():  # only after a reconfigure rebuilt it
            raw = self.u.get_obs()
        if self.spec_.init_gripper_yaw:
            self._apply_init_yaw()
            raw = self.u.get_obs()
        self._t = 0
        return self._convert(raw), {"success": bool(_np(info["success"])) if "success" in info else False}

    @property
    def elapsed_steps(self) -> int:
        """Steps since the last reset."""
        return self._t

    def step(self, action):
        action = np.asarray(action, np.float32).reshape(1, -1)
        raw, _reward, _terminated, _truncated, info = self._env.step(action)
        self._t += 1
        truncated = self._t >= self.spec_.horizon
        success = bool(_np(info["success"]))
        return self._convert(raw), 0.0, False, truncated, {"success": success}

    # -- privileged state, for scripted experts only ---------------------------------------------
    @property
    def sim(self):
        """The raw ManiSkill env (privileged state). Experts may read it; learners must not."""
        return self.u

    def camera_mount(self, view: str) -> int | None:
        """Segmentation id of the body `view`'s camera rides on (the wrist camera's link), None for a fixed camera."""
        mount = self.u._sensors[self._cams[view]].config.mount
        return None if mount is None else self.body_names.index(mount.name)

    def physics_copy(self, sapien_arm: bool = True) -> "ManiSkillPhysics":
        """A second scene of this task with no cameras, to step copies of this one's state (hinflow.planner.oracle).
        sapien_arm: its arm controller's pose arithmetic done by SAPIEN (hinflow.envs.maniskill_fast_arm)."""
        return ManiSkillPhysics(self, sapien_arm)

    def close(self):
        self._env.close()


class ManiSkillPhysics:
    """The task's scene without cameras, observations or success checks: physics and the controller only, so a
    state copied from a ManiSkillEnv steps ahead at a fraction of an env step's cost. Built once; `copy_from`
    overwrites its state (robot, objects, velocities), which is all a scene of a fixed-geometry task holds."""

    def __init__(self, env: ManiSkillEnv, sapien_arm: bool = True):
        spec = env.spec_
        self._env = gym.make(spec.env_id, obs_mode="none", control_mode=spec.control_mode, sim_backend="physx_cpu",
                             render_backend="none", num_envs=1, robot_uids="panda_wristcam",
                             reconfiguration_freq=0, **({"layout": spec.layout} if spec.env_id in VARIANTS else {}))
        self._env.reset(seed=0)
        self.sim = self._env.unwrapped
        id_map = self.sim.segmentation_id_map
        self._body_objs = [id_map.get(i) for i in range(len(env.body_names))]
        names = ["background" if o is None else o.name for o in self._body_objs]
        if names != env.body_names:
            raise RuntimeError(f"{spec.name}: the camera-free copy numbers its bodies differently")
        # SAPIEN's own objects (num_envs=1): their poses read ~3x faster than through ManiSkill's batched structs
        self._sapien = [None if o is None else o._objs[0] for o in self._body_objs]
        if sapien_arm:
            from hinflow.envs.maniskill_fast_arm import use_sapien_pose_arithmetic

            use_sapien_pose_arithmetic(self.sim.agent.controller)

    def copy_from(self, env: ManiSkillEnv) -> None:
        self.sim.set_state_dict(env.sim.get_state_dict())

    def step(self, action: np.ndarray) -> None:
        # ManiSkill's own control step (set the action, run the physics substeps) without the observation, reward
        # and success evaluation that env.step adds.
        self.sim._step_action(torch.as_tensor(np.asarray(action, np.float32).reshape(1, -1)))

    def play(self, act, steps: int) -> np.ndarray:
        """Step `act()`'s action `steps` times from the current state: the bodies' poses after each step,
        (steps, num_ids, 4, 4)."""
        poses = []
        for _ in range(steps):
            self.step(act())
            poses.append(self.body_poses())
        return np.stack(poses)

    def body_poses(self) -> np.ndarray:
        """(num_ids, 4, 4) float64 body -> world, indexed like ManiSkillEnv's segmentation ids."""
        raw = np.zeros((len(self._sapien), 7))
        raw[:, 3] = 1  # identity for the background
        for i, o in enumerate(self._sapien):
            if o is not None:
                pose = o.pose if isinstance(o, sapien.Entity) else o.entity_pose  # actor entity / articulation link
                raw[i, :3], raw[i, 3:] = pose.p, pose.q
        return _pose7_to_mat(raw)

    def close(self) -> None:
        self._env.close()
