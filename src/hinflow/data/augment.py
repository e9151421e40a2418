"""The paper's augmentation, batched in torch: colour jitter and a random shift that moves the flows with the image.

Applied per sample with probability p (paper: 0.9). A sample's frames (frame stack) share one shift and one
jitter, and its flows move by exactly the shift, so "where the point is" stays true after augmenting.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass
class AugmentConfig:
    aug_prob: float = 0.9  # chance that a sample is augmented (paper: 0.9)
    aug_shift: int = 8  # max random shift in pixels of a 128 px image (scaled to the actual size)
    aug_jitter: float = 0.3  # brightness, contrast and saturation factors drawn from [1 - j, 1 + j]
    augment: bool = True  # --no-augment: train on the images and flows as they are
    # Gaussian noise (pixels of a 128 px image) on the future flow positions the policy trains on. Hindsight
    # flows are exact but the planner's are not; noise keeps the policy from trusting every pixel of a plan.
    # Not in the paper (0 = off); applied to every sample (not gated by aug_prob), off with augment=False.
    flow_noise_px: float = 0.0
    # A drift shared by every point of a sample's view (pixels of a 128 px image at the last flow step read): one
    # draw d ~ N(0, flow_drift_px) per sample and view, position i of L moved by d * i / L. The planner's errors are
    # of this kind (a plan's points err together; on the wrist camera, which rides on the arm, that is a wrong arm
    # motion), which independent noise does not imitate. Not in the paper (0 = off); like flow_noise_px otherwise.
    flow_drift_px: float = 0.0


def flow_noise(flows: torch.Tensor, noise_px: float, gen: torch.Generator | None = None) -> torch.Tensor:
    """flows (..., L+1, N, 2) in [0, 1]: the query points (index 0) stay, positions 1..L get N(0, noise_px/128)."""
    if noise_px <= 0:
        return flows
    # drawn on the CPU generator (the same draws on every device), then moved to the flows' device
    noise = (torch.randn(flows[..., 1:, :, :].shape, generator=gen, dtype=flows.dtype) * (noise_px / 128)).to(flows.device)
    return torch.cat([flows[..., :1, :, :], flows[..., 1:, :, :] + noise], -3)


def flow_drift(flows: torch.Tensor, drift_px: float, gen: torch.Generator | None = None) -> torch.Tensor:
    """flows (B, V, L+1, N, 2) in [0, 1]: position i of each sample's view moves by d * i / L, one d ~ N(0, drift_px/128)
    per sample and view (both coordinates), shared by all its points; the query points (i = 0) stay."""
    if drift_px <= 0:
        return flows
    B, V, L1 = flows.shape[:3]
    d = torch.randn((B, V, 1, 1, 2), generator=gen, dtype=flows.dtype) * (drift_px / 128)
    ramp = (torch.arange(L1, dtype=flows.dtype) / (L1 - 1)).reshape(1, 1, L1, 1, 1)
    return flows + (d * ramp).to(flows.device)


def random_shift(images: torch.Tensor, tracks: list[torch.Tensor], shift_px: torch.Tensor):
    """Shift each sample's images by integer pixels `shift_px` (B, 2) = (dx, dy), edges replicated.

    images (B, ..., C, H, W); tracks: tensors (B, ..., 2) in [0, 1] (x / W, y / H), moved by (dx / W, dy / H).
    Content at (x, y) moves to (x + dx, y + dy).
    """
    B = images.shape[0]
    H, W = images.shape[-2:]
    pad = int(shift_px.abs().max().item()) if B else 0
    if pad == 0:
        return images, tracks
    flat = images.reshape(B, -1, H, W)
    padded = F.pad(flat, (pad, pad, pad, pad), mode="replicate")
    out = torch.empty_like(flat)
    for b in range(B):
        dx, dy = int(shift_px[b, 0]), int(shift_px[b, 1])
        out[b] = padded[b, :, pad - dy : pad - dy + H, pad - dx : pad - dx + W]
    scale = torch.tensor([W, H], dtype=torch.float32, device=images.device)
    moved = []
    for t in tracks:
        s = (shift_px.to(t.device, t.dtype) / scale).reshape((B,) + (1,) * (t.dim() - 2) + (2,))
        moved.append(t + s)
    return out.reshape(images.shape), moved


GREY = (0.299, 0.587, 0.114)  # luma weights; they sum to 1, which the fused form below relies on


def colour_jitter(images: torch.Tensor, factors: torch.Tensor) -> torch.Tensor:
    """images (B, ..., 3, H, W) in [0, 1]; factors (B, 3) = brightness, contrast, saturation multipliers.

    brightness x' = b x; contrast x'' = c (x' - m') + m' with m' the frame's mean; saturation
    y = s x'' + (1 - s) grey(x''). All three are linear, so they run as one 3x3 channel mix per sample plus the
    frame's mean: y = b c M x + b (1 - c) m, with M = s I + (1 - s) 1 w^T (M 1 = 1 because w sums to 1).
    One pass instead of six is ~3x faster, and the policy update spends its time on the model."""
    B = images.shape[0]
    factors = factors.to(images.device, images.dtype)
    b, c, s = factors[:, 0], factors[:, 1], factors[:, 2]
    w = torch.tensor(GREY, dtype=images.dtype, device=images.device)
    eye = torch.eye(3, dtype=images.dtype, device=images.device)
    mix = s[:, None, None] * eye + (1 - s)[:, None, None] * w[None, None, :]
    mix = (b * c)[:, None, None] * mix
    H, W = images.shape[-2:]
    y = torch.matmul(mix[:, None], images.reshape(B, -1, 3, H * W)).reshape(images.shape)
    mean = images.mean(dim=(-1, -2, -3), keepdim=True) * (b * (1 - c)).reshape((B,) + (1,) * (images.dim() - 1))
    return (y + mean).clamp(0, 1)


def augment(images: torch.Tensor, tracks: list[torch.Tensor], cfg: AugmentConfig, gen: torch.Generator | None = None):
    """Augment one view of a batch: images (B, ..., 3, H, W) float in [0, 1]; tracks (B, ..., 2) in [0, 1]."""
    if not cfg.augment or images.shape[0] == 0:
        return images, tracks
    B = images.shape[0]
    W = images.shape[-1]
    on = torch.rand(B, generator=gen) < cfg.aug_prob
    max_shift = max(1, round(cfg.aug_shift * W / 128))
    shift = torch.randint(-max_shift, max_shift + 1, (B, 2), generator=gen) * on[:, None]
    factors = 1 + (torch.rand(B, 3, generator=gen) * 2 - 1) * cfg.aug_jitter
    factors = torch.where(on[:, None], factors, torch.ones_like(factors))
    images, tracks = random_shift(images, tracks, shift)  # random draws stay on the CPU generator, on any device
    return colour_jitter(images, factors), tracks
