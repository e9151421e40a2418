"""Exploration for the online phase only: the deployed agent acts without it.

Gaussian noise on every action dimension (paper: 0.1), and the paper's two gripper rules (Appendix
"Exploration Noise"): Gaussian noise barely moves a +-1 gripper command, so with `gripper_flip_prob` per step the
command is flipped and held for `gripper_hold` steps; and once the noisy command changes sign it is held for
`sticky_gripper` steps, so noise cannot chatter the fingers open and shut. The noise is drawn from the agent's
own generator after its query points, so one seed fixes an exploring episode.
"""
from __future__ import annotations

import numpy as np


class ExploringAgent:
    def __init__(self, agent, noise_std: float = 0.0, gripper_flip_prob: float = 0.0, gripper_hold: int = 10,
                 sticky_gripper: int = 0):
        self.agent = agent
        self.noise_std = noise_std
        self.gripper_flip_prob, self.gripper_hold = gripper_flip_prob, gripper_hold
        self.sticky_gripper = sticky_gripper
        self._held_gripper, self._hold_left = 0.0, 0
        self._sticky_state, self._sticky_left = 0.0, 0

    @property
    def rng(self) -> np.random.Generator:
        return self.agent.rng

    @rng.setter
    def rng(self, value: np.random.Generator) -> None:
        self.agent.rng = value

    def __getattr__(self, name):  # everything else is the agent's (policy, planner, last_flows, precision, ...)
        if name == "agent":
            raise AttributeError(name)
        return getattr(self.agent, name)

    def __setattr__(self, name, value):
        if name in ("agent", "rng", "noise_std", "gripper_flip_prob", "gripper_hold", "sticky_gripper") or \
                name.startswith("_"):
            object.__setattr__(self, name, value)
        else:  # precision and the like belong to the agent
            setattr(self.agent, name, value)

    def reset(self) -> None:
        self.agent.reset()
        self._hold_left = 0
        self._sticky_state, self._sticky_left = 0.0, 0

    def select_action(self, obs) -> np.ndarray:
        a = self.agent.policy_action(obs)
        rng = self.agent.rng
        if self.noise_std > 0:
            a = a + rng.normal(0, self.noise_std, a.shape).astype(np.float32)
        if self.gripper_flip_prob > 0:
            if self._hold_left == 0 and rng.random() < self.gripper_flip_prob:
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

    def __call__(self, obs) -> np.ndarray:
        return self.select_action(obs)


def with_exploration(agent, noise_std: float = 0.0, gripper_flip_prob: float = 0.0, gripper_hold: int = 10,
                     sticky_gripper: int = 0):
    """The agent itself where nothing explores, else wrapped."""
    if noise_std == 0 and gripper_flip_prob == 0 and sticky_gripper == 0:
        return agent
    return ExploringAgent(agent, noise_std, gripper_flip_prob, gripper_hold, sticky_gripper)
