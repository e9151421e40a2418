"""A LIBERO scene's state played ahead and left as it was: what the oracle planner and the event metrics step.

ManiSkill builds a second, camera-free scene to copy states into. A LIBERO scene takes seconds and a GPU-less GL
context to build, and robosuite keeps part of its state in Python (the OSC controller's goal, the gripper's
command ramp, the robot's history buffers, the step counter), so here the acting scene itself is stepped, on a
copy of its MuJoCo data: robosuite reads and writes the simulator through `sim.data._data`, which `play` points at
the copy and then back. The acting episode's MjData is never written, and the Python state robosuite's step
changes is put back, so an episode with plans made in it is the episode without them, bit for bit (tested).
"""
from __future__ import annotations

import copy

import numpy as np
from robosuite.utils.buffers import Buffer

_PLAIN = (np.ndarray, np.generic, int, float, bool, str, type(None), Buffer)


def _plain_state(obj) -> dict:
    """The attributes of `obj` a step can rebind or change in place: numbers, arrays and robosuite buffers."""
    return {k: copy.deepcopy(v) for k, v in vars(obj).items() if isinstance(v, _PLAIN)}


class LiberoPhysics:
    def __init__(self, env):
        self._env = env
        self.sim = env.sim  # the robosuite env the experts read
        self._saved = None

    def _stateful(self) -> list:
        """The Python objects robosuite's step updates: the env, each robot, its controller and gripper, the object
        states LIBERO updates after each step, and the observables (sampled at every physics substep)."""
        rs = self.sim
        objs = [rs]
        for robot in rs.robots:
            objs += [robot, robot.controller] + ([robot.gripper] if getattr(robot, "has_gripper", False) else [])
        objs += list(getattr(rs, "tracking_object_states_change", []))
        objs += list(getattr(rs, "_observables", {}).values())
        return objs

    def copy_from(self, env) -> None:
        """Take `env`'s state as the start of the next `play` (it must be the env this was made from)."""
        if env is not self._env:
            raise ValueError("a LIBERO scene's state is played ahead in that scene itself; this copy belongs to another")
        self._saved = [(o, _plain_state(o)) for o in self._stateful()], np.random.get_state()

    def step(self, action: np.ndarray) -> None:
        self._env._env.step(self._env._osc_action(np.clip(np.asarray(action, np.float64).reshape(-1), -1, 1)))

    def play(self, act, steps: int) -> np.ndarray:
        """Step `act()`'s action `steps` times from the state copy_from took: the bodies' poses after each step,
        (steps, num_bodies, 4, 4), indexed like the env's segmentation ids. The scene is then as it was."""
        if self._saved is None:
            raise RuntimeError("copy_from first: play starts from the state it took")
        wrapper = self.sim.sim.data
        acting = wrapper._data
        wrapper._data = copy.copy(acting)  # mj_copyData: the copy is the acting state, derived quantities included
        try:
            poses = []
            for _ in range(steps):
                self.step(act())
                poses.append(self.body_poses())
            return np.stack(poses)
        finally:
            wrapper._data = acting
            objs, rng = self._saved
            for obj, state in objs:
                for k, v in state.items():
                    setattr(obj, k, copy.deepcopy(v))
            np.random.set_state(rng)

    def body_poses(self) -> np.ndarray:
        """(num_bodies, 4, 4) float64 body -> world of the state being played, as LiberoEnv's observations record
        them (MuJoCo body ids)."""
        d = self.sim.sim.data._data
        poses = np.zeros((d.xpos.shape[0], 4, 4))
        poses[:, :3, :3] = np.asarray(d.xmat).reshape(-1, 3, 3)
        poses[:, :3, 3] = d.xpos
        poses[:, 3, 3] = 1
        return poses

    def close(self) -> None:
        self._saved = None
