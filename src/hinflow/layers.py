"""Model building blocks shared by the planner and the policy."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class EncoderLayer(nn.TransformerEncoderLayer):
    """nn.TransformerEncoderLayer (same parameters, same state-dict keys, so older checkpoints load) whose
    self-attention runs in fp32 under CPU autocast: the projections and MLP take bf16, the softmax(QK^T)V core
    does not, because CPU flash attention in bf16 is several times slower than in fp32 (hinflow.compute).
    Outside CPU autocast it is nn.TransformerEncoderLayer unchanged. Expects batch_first=True."""

    def _sa_block(self, x, attn_mask, key_padding_mask, is_causal=False):
        if x.device.type != "cpu" or not torch.is_autocast_enabled("cpu"):
            return super()._sa_block(x, attn_mask, key_padding_mask, is_causal)
        if key_padding_mask is not None:
            raise NotImplementedError("EncoderLayer: key_padding_mask is not supported under CPU autocast")
        a = self.self_attn
        B, L, D = x.shape
        qkv = F.linear(x, a.in_proj_weight, a.in_proj_bias)
        q, k, v = (t.reshape(B, L, a.num_heads, D // a.num_heads).transpose(1, 2) for t in qkv.chunk(3, -1))
        if attn_mask is not None and attn_mask.dtype == torch.bool:  # nn.MultiheadAttention: True = masked out
            attn_mask = torch.zeros(attn_mask.shape, device=x.device).masked_fill(attn_mask, float("-inf"))
        with torch.autocast("cpu", enabled=False):
            o = F.scaled_dot_product_attention(q.float(), k.float(), v.float(),
                                               attn_mask=None if attn_mask is None else attn_mask.float(),
                                               dropout_p=a.dropout if self.training else 0.0, is_causal=False)
        return self.dropout1(a.out_proj(o.transpose(1, 2).reshape(B, L, D)))


def transformer(dim: int, depth: int, heads: int, mlp_dim: int, dropout: float) -> nn.TransformerEncoder:
    """Pre-norm GELU transformer encoder over (B, L, dim) sequences."""
    layer = EncoderLayer(dim, heads, mlp_dim, dropout, activation="gelu", batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, depth, enable_nested_tensor=False)
