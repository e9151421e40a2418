"""A waypoint follower in the policy's own action space (end-effector translation + gripper).

An expert is a list of `Waypoint`s whose targets are functions of privileged simulator state, evaluated every
step (so a push follows the object it pushes). The follower turns the error to the current target into a
clipped, speed-capped delta-position action. Diversity for video collection comes from a per-episode random
speed scale, random pauses between waypoints and small random offsets chosen by the task's expert. With
`fixed_timing` the speed scale and pauses are still drawn (so the offsets and every later draw of an episode stay
those of the randomised expert) but not used: the same paths, at one speed, without pauses.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

OPEN, CLOSED = 1.0, -1.0
ACTION_SCALE = 0.1  # metres of target offset per unit action, unless the backend says otherwise


@dataclass
class Waypoint:
    target: Callable[[], np.ndarray]  # -> world xyz the TCP should reach
    gripper: float = OPEN
    tol: float = 0.006  # metres: reached when the TCP is this close
    speed: float = 0.05  # metres per step cap
    hold: int = 0  # extra steps to stay once reached (e.g. to let the fingers close)
    max_steps: int = 60  # give up on a target that cannot be reached and go on
    rotation: Callable[[], np.ndarray] | None = None  # -> actions of the task's rotation DoFs (e.g. yaw), if any
    patience: int | None = None  # ... or sooner, after this many steps without getting 1 mm closer (out of reach)


class WaypointFollower:
    def __init__(self, waypoints: list[Waypoint], tcp: Callable[[], np.ndarray], rng: np.random.Generator,
                 diverse: bool = False, gain: float = 1.0, action_scale: float = ACTION_SCALE, rotation_dofs: int = 0,
                 fixed_timing: bool = False):
        self.wps = waypoints
        self.rotation_dofs = rotation_dofs  # actions between translation and gripper (zero unless a waypoint turns)
        self.action_scale = action_scale  # metres of target offset per unit action
        self.tcp = tcp
        self.rng = rng
        self.gain = gain
        self.speed_scale = rng.uniform(0.6, 1.0) if diverse else 1.0
        self.pauses = rng.integers(0, 4, len(waypoints)) if diverse else np.zeros(len(waypoints), int)
        if fixed_timing:
            self.speed_scale, self.pauses = 1.0, np.zeros(len(waypoints), int)
        self.i = 0
        self._held = 0
        self._steps = 0
        self._best = np.inf  # closest distance to the current target so far, and when it was last improved
        self._best_step = 0
        self.done = False

    def act(self) -> np.ndarray:
        if self.i >= len(self.wps):
            self.done = True
            last = self.wps[-1].gripper if self.wps else OPEN
            return np.array([0, 0, 0] + [0] * self.rotation_dofs + [last], np.float32)
        wp = self.wps[self.i]
        err = wp.target() - self.tcp()
        dist = float(np.linalg.norm(err))
        self._steps += 1
        if dist < self._best - 0.001:
            self._best, self._best_step = dist, self._steps
        stalled = wp.patience is not None and self._steps - self._best_step > wp.patience
        if dist < wp.tol or stalled or self._steps > wp.max_steps:
            self._held += 1
            if self._held > wp.hold + self.pauses[self.i]:
                self.i, self._held, self._steps = self.i + 1, 0, 0
                self._best, self._best_step = np.inf, 0
        step = self.gain * err
        cap = wp.speed * self.speed_scale
        n = np.linalg.norm(step)
        if n > cap:
            step *= cap / n
        a = np.clip(step / self.action_scale, -1, 1)
        rot = np.zeros(self.rotation_dofs)
        if wp.rotation is not None:
            rot = np.clip(np.asarray(wp.rotation(), np.float64).reshape(self.rotation_dofs), -1, 1)
        return np.concatenate([a, rot, [wp.gripper]]).astype(np.float32)
