"""ViLT-style flow-conditioned policy (the paper's low-level policy), LeRobot-like interface.

Per frame, each view is encoded into patch tokens; the tokens of all views and a learned spatial CLS token go
through a spatial transformer, and the CLS output summarises the frame. Per frame, [spatial CLS, proprio, action
CLS] tokens are interleaved over the frame stack and a causal temporal transformer mixes them. The MLP head
reads the current action CLS concatenated with the flattened flows of every view and outputs a chunk of
actions in [-1, 1] (tanh).

    forward(batch) -> (loss, info)        batch from PolicyDataset
    predict_chunk(batch) -> (B, K, A)
    select_action(obs) -> (A,)            one step, with temporal ensembling
    reset()                               forget the ensemble (call at episode start)
Input shapes: images (B, V, F, 3, H, W) uint8; proprio (B, F, P); flows (B, V, L+1, N, 2) in [0, 1].
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

from hinflow.data.datasets import VIEW_ORDER
from hinflow.layers import transformer
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.ensemble import TemporalEnsembler


def _transformer(dim, depth, heads, dropout):
    return transformer(dim, depth, heads, 4 * dim, dropout)


class ConvStem(nn.Module):
    """64 px -> 4x4 tokens with three cheap strided convs (a 4x4 patchify, then two 2x2 merges)."""

    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        c = cfg.conv_channels
        self.net = nn.Sequential(nn.Conv2d(3, c, 4, 4), nn.GELU(), nn.Conv2d(c, 2 * c, 2, 2), nn.GELU(),
                                 nn.Conv2d(2 * c, cfg.dim, 2, 2))
        self.tokens = (cfg.image_size // 16) ** 2

    def forward(self, x):
        return self.net(x).flatten(2).transpose(1, 2)


class PatchStem(nn.Module):
    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.net = nn.Conv2d(3, cfg.dim, cfg.patch_size, cfg.patch_size)
        self.tokens = (cfg.image_size // cfg.patch_size) ** 2

    def forward(self, x):
        return self.net(x).flatten(2).transpose(1, 2)


def flow_features(flows: torch.Tensor, cfg: PolicyConfig) -> torch.Tensor:
    """(..., L+1, N, 2) positions in [0, 1] -> head inputs of the same shape (see PolicyConfig.flow_encoding)."""
    if cfg.flow_encoding == "positions":
        return flows * 2 - 1
    if cfg.flow_encoding == "displacement":
        start = flows[..., :1, :, :]
        return torch.cat([start * 2 - 1, (flows[..., 1:, :, :] - start) * cfg.flow_disp_scale], -3)
    raise ValueError(f"unknown flow_encoding {cfg.flow_encoding!r}; choose displacement or positions")


class FlowPolicy(nn.Module):
    def __init__(self, cfg: PolicyConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.dim
        stem = {"conv": ConvStem, "patch": PatchStem}[cfg.encoder]
        self.stems = nn.ModuleList(stem(cfg) for _ in range(cfg.views))
        n_tok = self.stems[0].tokens
        self.spatial_pos = nn.Parameter(torch.zeros(1, cfg.views * n_tok, d))
        self.spatial_cls = nn.Parameter(torch.zeros(1, 1, d))
        self.spatial = _transformer(d, cfg.spatial_depth, cfg.heads, cfg.dropout)
        self.proprio = nn.Linear(cfg.proprio_dim, d)
        self.action_cls = nn.Parameter(torch.zeros(1, 1, d))
        self.temporal_pos = nn.Parameter(torch.zeros(1, cfg.frame_stack, 1, d))
        self.temporal = _transformer(d, cfg.temporal_depth, cfg.heads, cfg.dropout)
        n = 3 * cfg.frame_stack
        self.register_buffer("causal", torch.triu(torch.full((n, n), float("-inf")), 1), persistent=False)
        flow_dim = cfg.views * cfg.flow_positions * cfg.points_per_view * 2
        self.head = nn.Sequential(nn.Linear(d + flow_dim, cfg.head_hidden), nn.GELU(),
                                  nn.Linear(cfg.head_hidden, cfg.head_hidden), nn.GELU(),
                                  nn.Linear(cfg.head_hidden, cfg.chunk * cfg.action_dim))
        for p in (self.spatial_pos, self.spatial_cls, self.action_cls, self.temporal_pos):
            nn.init.normal_(p, std=0.02)
        self.ensembler = TemporalEnsembler(cfg.chunk, cfg.ensemble_m)

    # -- model -------------------------------------------------------------------------------------
    def predict_chunk(self, batch: dict) -> torch.Tensor:
        cfg = self.cfg
        images, proprio, flows = batch["images"], batch["proprio"], batch["flows"]
        B, V, F_ = images.shape[:3]
        x = images.float() / 127.5 - 1.0 if images.dtype == torch.uint8 else images * 2 - 1
        tokens = [self.stems[v](x[:, v].reshape(B * F_, *x.shape[3:])) for v in range(V)]  # each (B*F, n, d)
        tok = torch.cat(tokens, 1) + self.spatial_pos
        tok = torch.cat([self.spatial_cls.expand(B * F_, -1, -1), tok], 1)
        cls = self.spatial(tok)[:, 0].reshape(B, F_, 1, -1)
        seq = torch.cat([cls, self.proprio(proprio)[:, :, None], self.action_cls.expand(B, F_, 1, -1)], 2)
        seq = (seq + self.temporal_pos).reshape(B, 3 * F_, -1)
        out = self.temporal(seq, mask=self.causal)
        act_tok = out[:, -1]  # the action CLS of the current (last) frame
        f = flow_features(flows, cfg)
        if not cfg.use_flows:
            f = torch.zeros_like(f)
        elif len(set(cfg.flow_views)) < V:  # views left out read zeros, as plain BC reads for all
            keep = torch.tensor([v in cfg.flow_views for v in VIEW_ORDER[:V]], dtype=f.dtype, device=f.device)
            f = f * keep[None, :, None, None, None]
        f = f.reshape(B, -1)
        return torch.tanh(self.head(torch.cat([act_tok, f], 1))).reshape(B, cfg.chunk, cfg.action_dim)

    def forward(self, batch: dict) -> tuple[torch.Tensor, dict]:
        pred = self.predict_chunk(batch)
        err = ((pred - batch["actions"]) ** 2).mean(-1)  # (B, K)
        mask = batch.get("action_mask")
        loss = err.mean() if mask is None else (err * mask).sum() / mask.sum().clamp(min=1)
        return loss, {"action_mse": loss.item()}

    # -- acting ------------------------------------------------------------------------------------
    def reset(self) -> None:
        self.ensembler.reset()

    @torch.no_grad()
    def select_action(self, obs: dict) -> np.ndarray:
        """obs: one step's model inputs without the batch dim (images (V, F, 3, H, W), proprio, flows)."""
        dev = self.action_cls.device
        batch = {k: torch.as_tensor(v)[None].to(dev) for k, v in obs.items()}
        chunk = self.predict_chunk(batch)[0].float().cpu().numpy()
        return self.ensembler.update(chunk).astype(np.float32)
