"""Flow-conditioned policy configuration. Defaults are the CPU size; `paper()` is the paper's."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import tyro


@dataclass
class PolicyConfig:
    image_size: int = 64  # input pixels (square); frames are resized
    views: int = 2  # cameras: third-person and wrist
    frame_stack: tyro.conf.Suppress[int] = 2  # set by the method (see hinflow.methods)
    proprio_dim: tyro.conf.Suppress[int] = 8  # read from the demos by pretrain (ManiSkill 8, LIBERO 9)
    action_dim: tyro.conf.Suppress[int] = 4  # read from the demos (translation + allowed rotations + gripper)
    chunk: int = 5  # action chunk (paper: 5)
    flow_len: tyro.conf.Suppress[int] = 8  # future flow steps the head reads (paper: 8 of the planner's 16)
    points_per_view: tyro.conf.Suppress[int] = 32  # read from the data
    use_flows: tyro.conf.Suppress[bool] = True  # False = plain BC (flows zeroed in training and acting)
    # How the head reads a flow. "displacement": each point's start position and its scaled motion since the
    # start (the same information, but the motion that carries the action is no longer a small difference of
    # two large inputs; benchmarks/results/flow_inverse_dynamics.json). "positions": raw positions (ATM's way).
    flow_encoding: Literal["displacement", "positions"] = "displacement"
    # The cameras whose flows the head reads (the paper: both); a view left out has its flows zeroed in training
    # and acting, as plain BC has all of them. Views are in hinflow.data.datasets.VIEW_ORDER.
    flow_views: tuple[Literal["third", "wrist"], ...] = ("third", "wrist")
    flow_disp_scale: float = 10.0  # displacements in image-width units are ~0.01-0.1; scale them to ~0.1-1
    encoder: str = "conv"  # "conv": strided-conv stem (CPU); "patch": ViT patch embedding (paper)
    patch_size: int = 16  # for encoder="patch"
    conv_channels: int = 32  # width of the image stem
    dim: int = 64  # transformer width
    spatial_depth: int = 2  # layers mixing one step's image, flow and proprio tokens
    temporal_depth: int = 1  # layers mixing the frame stack's steps
    heads: int = 4  # attention heads
    head_hidden: int = 256  # hidden width of the action head
    dropout: float = 0.0  # in attention and MLPs
    ensemble_m: float = 0.01  # temporal ensemble weights exp(-m * i), i = 0 for the oldest prediction

    @classmethod
    def paper(cls) -> "PolicyConfig":
        """ViLT-style policy of the paper/ATM: 128 px, patch 16, dim 128, 7 spatial + 4 temporal layers."""
        return cls(image_size=128, encoder="patch", patch_size=16, dim=128, spatial_depth=7, temporal_depth=4,
                   heads=8, head_hidden=1024)

    @property
    def flow_positions(self) -> int:
        return self.flow_len + 1  # the query position plus flow_len future positions
