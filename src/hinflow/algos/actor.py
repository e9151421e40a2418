"""FlowActor: env observation -> action, the way the method acts at test time.

Keeps the frame stack, samples query points (task-centric on the third-person view, grid on the wrist, or grid
on both for ATM (grid)), asks the frozen planner for their next 16 positions, hands the first `flow_len` of
them to the policy, and returns its temporally ensembled action. Optional Gaussian exploration noise is added
for online rollouts.
"""
from __future__ import annotations

from collections import deque

import cv2
import numpy as np
import torch

from hinflow.compute import autocast
from hinflow.envs.base import VIEWS
from hinflow.tracking.label import default_samplers
from hinflow.tracking.samplers import GridSampler


def resize(img: np.ndarray, size: int) -> np.ndarray:
    return img if img.shape[0] == size else cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)


def make_query_samplers(method, spec, body_names, image_size: int) -> dict:
    """The paper's samplers (task-centric third view, grid wrist); ATM (grid) puts the grid on the third view too."""
    samplers = default_samplers(spec, body_names, image_size)
    if method.third_query == "grid":
        samplers["third"] = GridSampler(image_size)
    return samplers


class FlowActor:
    def __init__(self, policy, planner, samplers: dict, task_id: int, rng: np.random.Generator,
                 noise_std: float = 0.0, env_image_size: int = 128, gripper_flip_prob: float = 0.0,
                 gripper_hold: int = 10, sticky_gripper: int = 0):
        self.policy, self.planner, self.samplers = policy.eval(), planner, samplers
        self.cfg = policy.cfg
        self.task_id = task_id
        self.rng = rng
        self.noise_std = noise_std
        self.env_size = env_image_size
        # Gripper exploration (paper, Appendix "Exploration Noise"): Gaussian noise barely moves a +-1 gripper
        # command, so with this probability per step the command is flipped and held for `gripper_hold` steps.
        self.gripper_flip_prob, self.gripper_hold = gripper_flip_prob, gripper_hold
        self._held_gripper, self._hold_left = 0.0, 0
        # Sticky gripper (paper, same appendix): once the command changes sign it is held for `sticky_gripper`
        # steps, so exploration noise cannot chatter the fingers open and shut.
        self.sticky_gripper = sticky_gripper
        self._sticky_state, self._sticky_left = 0.0, 0
        self.last_flows = None  # (V, L+1, N, 2) in [0, 1], for drawing
        self.last_inputs = None  # the policy's inputs at the last step (diagnostics ask it counterfactuals)
        self.precision = "fp32"  # of the planner's and the policy's forward passes (hinflow.compute.acting_precision)
        self.reset()

    def reset(self) -> None:
        self.frames = {v: deque(maxlen=self.cfg.frame_stack) for v in VIEWS}
        self.proprio = deque(maxlen=self.cfg.frame_stack)
        for s in self.samplers.values():
            s.reset()
        self.policy.reset()
        self._hold_left = 0
        self._sticky_state, self._sticky_left = 0.0, 0

    def _push(self, obs) -> None:
        for v in VIEWS:
            img = resize(obs["rgb"][v], self.cfg.image_size)
            while len(self.frames[v]) < self.cfg.frame_stack - 1:  # start of an episode: repeat the first frame
                self.frames[v].append(img)
            self.frames[v].append(img)
        while len(self.proprio) < self.cfg.frame_stack - 1:
            self.proprio.append(obs["proprio"])
        self.proprio.append(obs["proprio"])

    @torch.no_grad()
    def plan(self, obs) -> np.ndarray:
        """(V, L+1, N, 2) in [0, 1]: query points and the planner's first flow_len predicted positions."""
        L = self.cfg.flow_len
        pts = np.stack([self.samplers[v].sample(obs["seg"].get(v), self.rng) for v in VIEWS]) / self.env_size
        if not self.cfg.use_flows or self.planner is None:
            return np.zeros((len(VIEWS), L + 1, pts.shape[1], 2), np.float32)  # plain BC sees no flows
        size = self.planner.cfg.image_size
        img = torch.from_numpy(np.stack([resize(obs["rgb"][v], size).transpose(2, 0, 1) for v in VIEWS]))
        pred = self.planner.predict(img, torch.from_numpy(pts).float(), torch.full((len(VIEWS),), self.task_id),
                                    torch.arange(len(VIEWS))).numpy()
        return np.concatenate([pts[:, None], pred[:, :L]], 1).astype(np.float32)

    def model_inputs(self, flows: np.ndarray) -> dict:
        """The policy's inputs for the current step (frame stack, proprio stack) with the given flows."""
        return {
            "images": np.stack([np.stack(self.frames[v]).transpose(0, 3, 1, 2) for v in VIEWS]),
            "proprio": np.stack(self.proprio).astype(np.float32),
            "flows": flows,
        }

    def __call__(self, obs) -> np.ndarray:
        self._push(obs)
        with autocast(self.policy.action_cls.device, self.precision):
            flows = self.plan(obs)
            self.last_flows = flows
            self.last_inputs = self.model_inputs(flows)
            a = self.policy.select_action(self.last_inputs)
        if self.noise_std > 0:
            a = a + self.rng.normal(0, self.noise_std, a.shape).astype(np.float32)
        if self.gripper_flip_prob > 0:
            if self._hold_left == 0 and self.rng.random() < self.gripper_flip_prob:
                self._held_gripper, self._hold_left = (-1.0 if a[-1] > 0 else 1.0), self.gripper_hold
            if self._hold_left > 0:
                a[-1] = self._held_gripper
                self._hold_left -= 1
        if self.sticky_gripper > 0:
            if self._sticky_left > 0:
                a[-1] = self._sticky_state
                self._sticky_left -= 1
            else:
                state = 1.0 if a[-1] > 0 else -1.0
                if self._sticky_state != 0.0 and state != self._sticky_state:
                    a[-1] = state
                    self._sticky_left = self.sticky_gripper - 1
                self._sticky_state = state
        return np.clip(a, -1, 1)
