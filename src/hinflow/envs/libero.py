"""LIBERO backend (robosuite 1.4 on MuJoCo 3): the same observation format as ManiSkill (see envs/base.py).

We render ourselves instead of through robosuite's camera observables: one pass gives RGB and depth of a camera,
one more pass its geom segmentation, mapped to MuJoCo *body* ids so the ground-truth tracker can carry a pixel
with its body. Rendering is triangle-bound on llvmpipe, so by default heavy visual-only meshes are decimated in
memory (envs/mujoco_decimate.py), MSAA is off (4x MSAA roughly doubles the cost), each pass draws only the geoms
in its camera's view and the fixed camera draws the scene's static geoms once (envs/mujoco_render.py: the same
pixels as robosuite's full passes, fewer triangles); resets are soft
(`hard_reset=False`: 0.3-2 s instead of 6-12 s, the scene XML is not reloaded).

Initial states: seeds 0..49 are LIBERO's shipped init states of the task (its evaluation protocol); any other
seed resets with the BDDL's own random object placement, seeded, so collected videos and demos never reuse the
evaluation states.

Actions follow the ManiSkill convention: translation in [-1, 1] (x 5 cm per step, OSC_POSE's scale), then the
task's allowed rotation DoFs (x 0.5 rad), then the gripper (+1 open, -1 closed; robosuite's sign is the opposite).
"""
from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from hinflow.envs.base import VIEWS, EnvConfigError, check_image_size
from hinflow.envs.libero_setup import prepare
from hinflow.envs.mujoco_decimate import decimate_visual_meshes
from hinflow.envs.mujoco_render import SceneCamera
from hinflow.runlog import load_data
from hinflow.tasks import TaskSpec

_ROT_AXES = {"roll": 3, "pitch": 4, "yaw": 5}  # indices into OSC_POSE's 6-D delta (world-frame axis-angle)
NUM_INIT_STATES = 50  # LIBERO ships 50 init states per task
PASSES = ("rgb", "seg")  # per camera: RGB with depth (one pass), and body segmentation
SETTLE_STEPS = 5  # zero-action physics steps after a reset so objects come to rest (LIBERO's own practice)


def _mj_to_opencv_world_to_cam(pos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """MuJoCo cameras look along -z with y up; OpenCV along +z with y down. Returns (3, 4) world -> camera."""
    r = xmat.reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # camera -> world rotation, OpenCV axes
    return np.concatenate([r.T, (-r.T @ pos)[:, None]], axis=1)


class LiberoEnv(gym.Env):
    """gymnasium env over one LIBERO task (a BDDL file) with two 128² cameras, depth and body segmentation."""

    metadata = {"render_modes": []}

    def __init__(self, spec: TaskSpec, image_size: int = 128, record_poses: bool = True, msaa: bool = False,
                 mesh_keep: float | None = 0.25, exact_culling: bool = True):
        """mesh_keep: fraction of faces kept in heavy visual-only meshes (None = the original meshes).
        exact_culling: draw only what can reach each picture (envs/mujoco_render.py; the same pixels as robosuite's
        full passes, which False renders with)."""
        root = prepare()
        from libero.libero.envs import OffScreenRenderEnv

        self.spec_ = spec
        self.record_poses = record_poses
        self.image_size = check_image_size(image_size)
        bddl = root / "bddl_files" / f"{spec.env_id}.bddl"
        if not bddl.exists():
            raise FileNotFoundError(f"task {spec.name!r}: BDDL file {bddl} not found in the LIBERO install")
        self._init_states = _load_init_states(root / "init_files" / f"{spec.env_id}.pruned_init")
        self._cams = {"third": spec.third_camera, "wrist": spec.wrist_camera}
        self._env = OffScreenRenderEnv(
            bddl_file_name=str(bddl), camera_names=list(self._cams.values()), camera_heights=self.image_size,
            camera_widths=self.image_size, use_camera_obs=False, hard_reset=False, horizon=10 * spec.horizon,
            ignore_done=True, controller="OSC_POSE",
        )
        self._env.reset()  # builds the scene and the GL context
        self._sim = self._env.env.sim
        model = self._sim.model
        self.mesh_stats = None
        if mesh_keep is not None:
            self.mesh_stats = decimate_visual_meshes(model._model, keep=mesh_keep)
        if not msaa:
            model.vis.quality.offsamples = 0
        if mesh_keep is not None or not msaa:  # the GL context holds the meshes and the MSAA buffers: rebuild it
            ctx = self._sim._render_context_offscreen
            ctx.gl_ctx.make_current()
            ctx.con.free()
            ctx._set_mujoco_context_and_buffers()
        self._cam_ids = {v: model.camera_name2id(c) for v, c in self._cams.items()}
        self._geom_body = np.asarray(model.geom_bodyid, np.int32)
        self._render_passes = {v: PASSES for v in VIEWS}
        self._passes = None
        if exact_culling:
            ctx = self._sim._render_context_offscreen
            if self.image_size > min(ctx.con.offWidth, ctx.con.offHeight):
                ctx.update_offscreen_size(self.image_size, self.image_size)
            self._passes = {v: SceneCamera(model._model, self._sim.data._data, ctx, cid, self.image_size)
                            for v, cid in self._cam_ids.items()}
        self.body_names = [model.body_id2name(i) for i in range(model.nbody)]
        self.body_names[0] = "background"  # the world body: floor, walls and the static scene
        extent = float(model.stat.extent)
        self._near, self._far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        self._rot_idx = [_ROT_AXES[d] for d in spec.rotation_dofs]
        n = 3 + len(self._rot_idx) + 1
        self.action_space = gym.spaces.Box(-np.ones(n, np.float32), np.ones(n, np.float32), dtype=np.float32)
        self._t = 0

    # -- segmentation ids -> bodies --------------------------------------------------------------
    def seg_ids(self, names) -> list[int]:
        """Segmentation ids (MuJoCo body ids) of the bodies called `names`."""
        missing = [nm for nm in names if nm not in self.body_names]
        if missing:
            raise KeyError(f"bodies {missing} not in this scene; present: {self.body_names}")
        return [i for i, nm in enumerate(self.body_names) if nm in names]

    # -- rendering -------------------------------------------------------------------------------
    def _context(self):
        ctx = self._sim._render_context_offscreen
        # robosuite draws into whichever GL context is current: another scene made or closed in this process since
        # would leave ours drawing into that one, or into none (black images, depth from nowhere).
        ctx.gl_ctx.make_current()
        return ctx

    def _render_rgb_depth(self, view: str) -> tuple[np.ndarray, np.ndarray]:
        """One camera's RGB (H, W, 3) uint8 and depth (H, W) float32 metres, top row first."""
        ctx, s = self._context(), self.image_size
        if self._passes is not None:
            rgb, z = self._passes[view].rgb_depth()
        else:
            ctx.render(s, s, camera_id=self._cam_ids[view], segmentation=False)
            rgb, z = ctx.read_pixels(s, s, depth=True)
        depth = self._near / (1.0 - z * (1.0 - self._near / self._far))  # normalised z-buffer -> metres
        depth = np.where(z < 1.0, depth, 0.0).astype(np.float32)  # nothing hit -> 0, as in ManiSkill
        # MuJoCo reads pixels bottom row first; OpenCV images (and our K, E) are top row first.
        return rgb[::-1].copy(), depth[::-1].copy()

    def _render_segmentation(self, view: str) -> np.ndarray:
        """One camera's (H, W) int32 body ids (0: background, nothing or a site), top row first."""
        ctx, s = self._context(), self.image_size
        if self._passes is not None:
            return self._passes[view].segmentation(self._geom_body)[::-1].copy()
        ctx.render(s, s, camera_id=self._cam_ids[view], segmentation=True)
        objtype_id = ctx.read_pixels(s, s, segmentation=True)
        geom = np.where(objtype_id[..., 0] == 5, objtype_id[..., 1], -1)  # mjOBJ_GEOM = 5
        return np.where(geom >= 0, self._geom_body[np.maximum(geom, 0)], 0).astype(np.int32)[::-1].copy()

    def render_only(self, passes: dict[str, tuple[str, ...]] | None = None) -> None:
        """Render just these passes from now on, {view: ("rgb", "seg")} ("rgb": RGB and depth, one pass); None: all
        (the default). Observations then hold only what was rendered, so a reader of an image not rendered fails
        at once instead of reading an old one. Experts and success read the simulator, not images: an expert's
        episode is the same with nothing rendered."""
        passes = {v: PASSES for v in VIEWS} if passes is None else dict(passes)
        bad = [f"{v}:{p}" for v, ps in passes.items() for p in ps if v not in VIEWS or p not in PASSES]
        if bad:
            raise EnvConfigError(f"unknown render passes {', '.join(bad)}; views: {', '.join(VIEWS)}, "
                                 f"passes: {', '.join(PASSES)}")
        self._render_passes = {v: tuple(ps) for v, ps in passes.items()}

    def _observation(self) -> dict:
        data = self._sim.data
        obs = {"rgb": {}, "depth": {}, "seg": {}, "cams": {}}
        s = self.image_size
        for view, cam_id in self._cam_ids.items():
            wanted = self._render_passes.get(view, ())
            if "rgb" in wanted:
                obs["rgb"][view], obs["depth"][view] = self._render_rgb_depth(view)
            if "seg" in wanted:  # both views by default: the wrist grid's points also need the body they sit on
                obs["seg"][view] = self._render_segmentation(view)
            f = 0.5 * s / np.tan(np.radians(self._sim.model.cam_fovy[cam_id]) / 2)
            K = np.array([[f, 0, s / 2], [0, f, s / 2], [0, 0, 1]], np.float64)
            E = _mj_to_opencv_world_to_cam(np.array(data.cam_xpos[cam_id]), np.array(data.cam_xmat[cam_id]))
            obs["cams"][view] = {"K": K, "E": E}
        robot = self._env.env.robots[0]
        joints = np.array(data.qpos[robot._ref_joint_pos_indexes], np.float32)
        fingers = np.array(data.qpos[robot._ref_gripper_joint_pos_indexes], np.float32)
        obs["proprio"] = np.concatenate([joints, fingers])  # joint state (7) + gripper state (2), as the paper
        obs["qpos"] = obs["proprio"]
        if self.record_poses:
            poses = np.zeros((len(self.body_names), 4, 4), np.float32)
            poses[:, :3, :3] = np.asarray(data.xmat).reshape(-1, 3, 3)
            poses[:, :3, 3] = data.xpos
            poses[:, 3, 3] = 1
            obs["body_poses"] = poses
        return obs

    # -- gymnasium API ---------------------------------------------------------------------------
    def _osc_action(self, action: np.ndarray) -> np.ndarray:
        a = np.zeros(7)
        a[:3] = action[:3]
        for k, i in enumerate(self._rot_idx):
            a[i] = action[3 + k]
        a[6] = -action[-1]  # robosuite closes at +1
        return a

    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        seed = 0 if seed is None else int(seed)
        # robosuite draws the robot's initial joint noise and the object placement from numpy's global RNG; the
        # noise also sets the controller's first goal, so seed it even when an init state overrides the scene.
        np.random.seed(seed % 2**32)
        self._env.reset()
        # robosuite's grippers ramp their command (`current_action`) and only a hard reset (6-12 s) clears it: left
        # as the last episode ended, the settling steps open the gripper by a different amount, and an episode
        # would depend on the one before it in this env
        for robot in self._env.env.robots:
            if getattr(robot, "has_gripper", False):
                robot.gripper.current_action = np.zeros_like(robot.gripper.current_action)
        if 0 <= seed < min(NUM_INIT_STATES, len(self._init_states)):
            self._env.set_init_state(self._init_states[seed])
        for _ in range(SETTLE_STEPS):
            self._env.step(self._osc_action(np.r_[np.zeros(self.action_space.shape[0] - 1), 1.0]))
        self._t = 0
        return self._observation(), {"success": bool(self._env.check_success())}

    def step(self, action):
        action = np.clip(np.asarray(action, np.float64).reshape(-1), -1, 1)
        if action.shape != self.action_space.shape:
            raise ValueError(f"{self.spec_.name}: action of shape {action.shape}, expected {self.action_space.shape}")
        self._env.step(self._osc_action(action))
        self._t += 1
        truncated = self._t >= self.spec_.horizon
        return self._observation(), 0.0, False, truncated, {"success": bool(self._env.check_success())}

    # -- privileged state, for scripted experts only ---------------------------------------------
    @property
    def sim(self):
        """The raw robosuite env (privileged state). Experts may read it; learners must not."""
        return self._env.env

    def camera_mount(self, view: str) -> int | None:
        """Segmentation id (MuJoCo body id) of the body `view`'s camera rides on, None for a camera fixed in the world."""
        body = int(self._sim.model.cam_bodyid[self._cam_ids[view]])
        return None if self._sim.model.body_weldid[body] == 0 else body

    def physics_copy(self) -> "LiberoPhysics":
        """This scene's state played ahead and put back (hinflow.planner.oracle, the event metrics)."""
        from hinflow.envs.libero_physics import LiberoPhysics

        return LiberoPhysics(self)

    def close(self):
        # robosuite frees the render context's GL objects (textures, framebuffers, meshes: small integer names, the
        # same in every context) in whichever GL context is current when the context object is collected. Make it
        # ours and hold no reference that would put the collection off: freed later, with another scene's context
        # current, it deleted that scene's textures and framebuffer instead (wrong colours, then garbage).
        self._context()
        self._passes = None
        self._env.close()


def _load_init_states(path: Path) -> np.ndarray:
    if not path.exists():
        return np.zeros((0,))
    return np.asarray(load_data(path))  # LIBERO's pickled init states, read as data
