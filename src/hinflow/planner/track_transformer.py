"""Flow planner: an ATM-style track transformer.

Tokens: image patches (with 50 % of them replaced by a mask token during training, for the auxiliary
reconstruction loss), track patches (each = one query point over `track_patch` future steps; the input holds
only the query position, as in ATM's "mask track as first"), and one task+view token. A transformer mixes them;
track tokens decode to the points' next `horizon` positions, image tokens to the patch pixels.

Shapes: image (B, 3, H, W) uint8 (with `frames` > 1: (B, frames, 3, H, W), oldest first, the last one the
current frame); points (B, N, 2) in [0, 1]; returns tracks (B, horizon, N, 2) in [0, 1].
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F
from einops import rearrange

from hinflow.layers import transformer


@dataclass
class PlannerConfig:
    # The defaults are the CPU planner: 64 image tokens, sized by measurement to train 18,000 updates in under an
    # hour on one core (benchmarks/planner_sizing.py; docs/experiments/2026-12-15-place-sphere-planner-128px.md).
    image_size: int = 128  # input pixels (square); frames are resized
    patch_size: int = 16  # pixels per image patch token (image_size / patch_size squared tokens)
    horizon: int = 16  # future positions predicted per point
    track_patch: int = 16  # future steps per track token (paper/ATM: 4)
    num_points: int = 32  # query points per view and sample
    dim: int = 128  # transformer width
    depth: int = 4  # transformer layers
    heads: int = 4  # attention heads
    mlp_ratio: float = 4.0  # MLP hidden width / dim
    dropout: float = 0.0  # in attention and MLPs (paper: 0.2)
    num_tasks: int = 8  # task-embedding rows (at least the registered tasks)
    num_views: int = 2  # camera-embedding rows
    mask_ratio: float = 0.5  # share of image patches masked for the reconstruction loss (ATM)
    lambda_track: float = 10.0  # weight of the track loss
    lambda_image: float = 1.0  # weight of the masked-image reconstruction loss
    invisible_weight: float = 0.1  # ATM weights the loss of occluded positions by 0.1
    # input frames: 1 = the current one (paper, ATM); 2 = also the previous one, stacked as channels of each patch
    # (the same tokens, so nearly the same cost). One frame cannot show how fast the points move right now.
    frames: int = 1

    @classmethod
    def small(cls) -> "PlannerConfig":
        """The 64 px planner (16 image tokens), half the time per update: the demo and tiny presets'."""
        return cls(image_size=64)

    @classmethod
    def paper(cls) -> "PlannerConfig":
        """The paper's size (ATM; the authors' planner config): 128 px, patch 16, track patch 4, dim 384, depth 8,
        8 heads, dropout 0.2. For GPUs."""
        return cls(image_size=128, patch_size=16, track_patch=4, dim=384, depth=8, heads=8, dropout=0.2)


def _sincos_1d(n: int, dim: int) -> torch.Tensor:
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-torch.log(torch.tensor(10000.0)) / dim))
    pe = torch.zeros(n, dim)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq)
    return pe


def _sincos_2d(h: int, w: int, dim: int) -> torch.Tensor:
    ey, ex = _sincos_1d(h, dim // 2), _sincos_1d(w, dim // 2)
    return torch.cat([ey[:, None].expand(h, w, -1), ex[None].expand(h, w, -1)], -1).reshape(h * w, dim)


class TrackTransformer(nn.Module):
    def __init__(self, cfg: PlannerConfig):
        super().__init__()
        if cfg.image_size % cfg.patch_size or cfg.horizon % cfg.track_patch:
            raise ValueError("image_size must be a multiple of patch_size and horizon of track_patch")
        if cfg.frames < 1:
            raise ValueError("frames must be at least 1")
        self.cfg = cfg
        g = cfg.image_size // cfg.patch_size
        self.num_img = g * g
        self.num_tp = cfg.horizon // cfg.track_patch
        d = cfg.dim
        self.patch_embed = nn.Conv2d(3 * cfg.frames, d, cfg.patch_size, cfg.patch_size)
        self.register_buffer("img_pos", _sincos_2d(g, g, d)[None], persistent=False)
        self.register_buffer("track_pos", _sincos_1d(self.num_tp, d)[None, :, None], persistent=False)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, d))
        self.point_embed = nn.Sequential(nn.Linear(2, d), nn.GELU(), nn.Linear(d, d))
        self.task_embed = nn.Embedding(cfg.num_tasks, d)
        self.view_embed = nn.Embedding(cfg.num_views, d)
        self.encoder = transformer(d, cfg.depth, cfg.heads, int(d * cfg.mlp_ratio), cfg.dropout)
        self.norm = nn.LayerNorm(d)
        self.track_head = nn.Linear(d, 2 * cfg.track_patch)
        self.img_head = nn.Linear(d, 3 * cfg.patch_size**2)
        nn.init.normal_(self.mask_token, std=0.02)
        nn.init.zeros_(self.track_head.weight)  # start by predicting "no motion"
        nn.init.zeros_(self.track_head.bias)

    @staticmethod
    def normalise(image: torch.Tensor) -> torch.Tensor:
        return image.float() / 127.5 - 1.0 if image.dtype == torch.uint8 else image * 2 - 1

    def _channels(self, image: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) or (B, frames, 3, H, W) -> (B, 3 frames, H, W), refusing the wrong number of frames."""
        F_ = self.cfg.frames
        if (F_ == 1 and image.dim() == 4) or (image.dim() == 5 and image.shape[1] == F_):
            return image.flatten(1, 2) if image.dim() == 5 else image
        raise ValueError(f"this planner takes {F_} frame(s) per sample: image of shape {tuple(image.shape)}")

    def forward(self, image: torch.Tensor, points: torch.Tensor, task_id: torch.Tensor, view_id: torch.Tensor,
                mask_ratio: float = 0.0):
        """-> tracks (B, horizon, N, 2) in [0, 1], reconstructed patches (B, num_img, 3 p^2), image mask (B, num_img)."""
        B, N, _ = points.shape
        x_img = self.patch_embed(self.normalise(self._channels(image))).flatten(2).transpose(1, 2)  # (B, P, d)
        mask = torch.rand(B, self.num_img, device=image.device) < mask_ratio
        x_img = torch.where(mask[..., None], self.mask_token.expand(B, self.num_img, -1), x_img) + self.img_pos
        x_trk = self.point_embed(points * 2 - 1)[:, None] + self.track_pos  # (B, num_tp, N, d)
        x_trk = rearrange(x_trk, "b t n d -> b (t n) d")
        x_ctx = (self.task_embed(task_id) + self.view_embed(view_id))[:, None]
        x = self.norm(self.encoder(torch.cat([x_trk, x_img, x_ctx], 1)))
        n_trk = self.num_tp * N
        delta = self.track_head(x[:, :n_trk])  # (B, num_tp * N, 2 * track_patch)
        delta = rearrange(delta, "b (t n) (p c) -> b (t p) n c", t=self.num_tp, n=N, c=2)
        # Predict displacements from the query: an untrained model says "nothing moves".
        tracks = points[:, None] + delta
        rec = self.img_head(x[:, n_trk : n_trk + self.num_img])
        return tracks, rec, mask

    def patchify(self, image: torch.Tensor) -> torch.Tensor:
        """The current frame's patches (the reconstruction target)."""
        image = image[:, -1] if image.dim() == 5 else image
        p = self.cfg.patch_size
        return rearrange(self.normalise(image), "b c (h p) (w q) -> b (h w) (p q c)", p=p, q=p)

    def loss(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """batch from PlannerDataset (augmented): image, points, tracks (B, H, N, 2), vis, task_id, view_id."""
        cfg = self.cfg
        pred, rec, mask = self(batch["image"], batch["points"], batch["task_id"], batch["view_id"], cfg.mask_ratio)
        w = torch.where(batch["vis"], 1.0, cfg.invisible_weight)[..., None]
        track_loss = ((pred - batch["tracks"]) ** 2 * w).mean()
        img_loss = F.mse_loss(rec, self.patchify(batch["image"]))
        loss = cfg.lambda_track * track_loss + cfg.lambda_image * img_loss
        return loss, {"track": track_loss.item(), "image": img_loss.item()}

    @torch.no_grad()
    def predict(self, image, points, task_id, view_id) -> torch.Tensor:
        """Tracks (B, horizon, N, 2) in [0, 1] on the CPU, whatever device the model is on."""
        dev = self.patch_embed.weight.device
        return self(image.to(dev), points.to(dev), task_id.to(dev), view_id.to(dev), 0.0)[0].float().cpu()
