"""ManiSkill's end-effector position controller with its pose arithmetic done by SAPIEN, for the camera-free scene.

At num_envs=1 on the CPU, most of a `pd_ee_delta_pos` control step is not physics but ManiSkill's batched torch
quaternion arithmetic: each pose product or inverse is some 80 tiny tensor ops, and a step makes five of them
(the end effector's pose in the base frame twice, the target pose once). SAPIEN's own pose product gives the same
poses to float32 rounding (2e-6) in microseconds, and the target pose's arithmetic is ManiSkill's bit for bit.
The oracle planner steps the camera-free scene 16 times per planning step, so there the arithmetic decides its
cost (benchmarks/oracle_flows.py cost). The env the policy acts in keeps ManiSkill's controller untouched.
"""
from __future__ import annotations

import torch
from mani_skill.agents.controllers.pd_ee_pose import PDEEPosController, PDEEPosControllerConfig
from mani_skill.utils.structs.pose import Pose


def _standardized(q: torch.Tensor) -> torch.Tensor:
    """The quaternion with a non-negative real part, as ManiSkill's quaternion_multiply returns it."""
    return torch.where(q[..., :1] < 0, -q, q)


class SapienPoseArm(PDEEPosController):
    """Never built: a PDEEPosController's class is swapped to this one (`use_sapien_pose_arithmetic`), which keeps
    its state and every other method."""

    @property
    def ee_pose_at_base(self) -> Pose:
        root, ee = self.root_link._objs[0].entity_pose, self.ee_link._objs[0].entity_pose
        pose = root.inv() * ee
        p = torch.tensor(pose.p, dtype=torch.float32)[None]
        return Pose.create_from_pq(p, _standardized(torch.tensor(pose.q, dtype=torch.float32)[None]))

    def compute_target_pose(self, prev_ee_pose_at_base: Pose, action) -> Pose:
        # ManiSkill's Pose(action) * prev for a translation `action` in the root frame: an identity rotation times
        # prev's is prev's (standardized), and the identity rotation moves prev's position not at all; bit for bit
        return Pose.create_from_pq(action + prev_ee_pose_at_base.p, _standardized(prev_ee_pose_at_base.q))


def _fits(arm) -> bool:
    # only the case whose arithmetic SapienPoseArm replicates: delta translation in the root frame on the CPU sim,
    # one env, the IK solved from the target pose
    cfg = arm.config
    return (type(arm) is PDEEPosController and type(cfg) is PDEEPosControllerConfig and cfg.use_delta
            and cfg.frame == "root_translation" and not cfg.use_target and not arm.scene.gpu_sim_enabled
            and arm.scene.num_envs == 1)


def use_sapien_pose_arithmetic(controller) -> int:
    """Swap every PDEEPosController in `controller` (an agent's controller, combined or not) that `_fits` for
    SapienPoseArm, in place; the number swapped. Others are left as they are."""
    parts = getattr(controller, "controllers", {"arm": controller})
    swapped = 0
    for part in parts.values():
        if _fits(part):
            part.__class__ = SapienPoseArm
            swapped += 1
    return swapped
