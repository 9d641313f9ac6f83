"""SOLD's two transformers over slot histories (Mosbach et al. 2024, arXiv 2410.08822):

    OCVPDynamics    the next slots from the last few frames and actions (OCVP-Seq): each
                    layer attends over the objects of one frame (the action as one more
                    token), then over time for each object (causal); sinusoidal time
                    encoding; it predicts the change of every slot
    SlotAggregator  one output per frame from the slot history up to it: a learned output
                    token beside each frame's slots, attention over every token of that
                    frame and of earlier ones, with ALiBi's linear penalty on the distance
                    in time (a head h pays slope_h per frame back)

Neither depends on the slots' order (no slot positions), so permuting the slots
permutes the dynamics' predictions and leaves the aggregator's outputs unchanged.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def alibi_slopes(heads: int) -> torch.Tensor:
    """ALiBi's per-head slopes: the geometric sequence 2^(-8 h / heads), h = 1..heads."""
    return torch.tensor([2.0 ** (-8.0 * (h + 1) / heads) for h in range(heads)])


def alibi_bias(times: torch.Tensor, heads: int) -> torch.Tensor:
    """(heads, N, N) additive attention bias over tokens at ``times`` (N,): token i may
    see token j iff times[j] <= times[i], at a cost slope_h * (times[i] - times[j])."""
    gap = (times[:, None] - times[None, :]).float()
    bias = -alibi_slopes(heads).to(gap.device)[:, None, None] * gap
    return bias.masked_fill(gap < 0, float("-inf"))


def sinusoidal(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """(N, dim) sinusoidal encodings of integer positions (Vaswani et al.)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10_000.0) * torch.arange(half, device=positions.device) / half)
    angles = positions.float()[:, None] * freqs
    out = torch.cat([angles.sin(), angles.cos()], -1)
    return F.pad(out, (0, dim - out.shape[-1]))


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise ValueError(f"token width {dim} is not divisible by {heads} heads")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, bias: torch.Tensor | None = None,
                causal: bool = False) -> torch.Tensor:
        """x (B, N, E); bias (heads, N, N) added to the scores."""
        b, n, e = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, e // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=bias, is_causal=causal)
        return self.out(y.transpose(1, 2).reshape(b, n, e))


class FeedForward(nn.Sequential):
    def __init__(self, dim: int, hidden: int):
        super().__init__(nn.Linear(dim, hidden), nn.SiLU(), nn.Linear(hidden, dim))


class OCVPLayer(nn.Module):
    """Pre-norm: attention over one frame's tokens, then causal attention over time per
    token index, each followed by its feed-forward block."""

    def __init__(self, dim: int, heads: int, ff: int):
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(dim) for _ in range(4))
        self.objects, self.time = Attention(dim, heads), Attention(dim, heads)
        self.ff_objects, self.ff_time = FeedForward(dim, ff), FeedForward(dim, ff)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, n, e = x.shape  # n: the slots and the action token of each frame
        y = x.reshape(b * t, n, e)
        y = y + self.objects(self.norms[0](y))
        y = y + self.ff_objects(self.norms[1](y))
        y = y.view(b, t, n, e).transpose(1, 2).reshape(b * n, t, e)
        y = y + self.time(self.norms[2](y), causal=True)
        y = y + self.ff_time(self.norms[3](y))
        return y.view(b, n, t, e).transpose(1, 2)


class OCVPDynamics(nn.Module):
    def __init__(self, slot_dim: int, action_dim: int, dim: int = 256, layers: int = 4,
                 heads: int = 8, ff: int = 512):
        super().__init__()
        self.dim = dim
        self.slot_in = nn.Linear(slot_dim, dim)
        self.action_in = nn.Linear(action_dim, dim)
        self.layers = nn.ModuleList(OCVPLayer(dim, heads, ff) for _ in range(layers))
        self.norm = nn.LayerNorm(dim)
        self.delta = nn.Linear(dim, slot_dim)

    def forward(self, slots: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """slots (B, T, K, D) and the actions taken there (B, T, A) -> the predicted slots
        of frames 2..T+1 (B, T, K, D): frame t's, plus the change read from its tokens
        (each frame sees itself and earlier ones)."""
        b, t, k, _ = slots.shape
        tokens = torch.cat([self.slot_in(slots), self.action_in(actions).unsqueeze(2)], 2)
        tokens = tokens + sinusoidal(torch.arange(t, device=slots.device), self.dim)[:, None]
        for layer in self.layers:
            tokens = layer(tokens)
        return slots + self.delta(self.norm(tokens[:, :, :k]))


class SlotAggregator(nn.Module):
    """(B, T, K, D) slot history -> (B, T, out): one output per frame."""

    def __init__(self, slot_dim: int, out_dim: int, dim: int = 256, layers: int = 3,
                 heads: int = 8, ff: int = 512):
        super().__init__()
        self.heads = heads
        self.slot_in = nn.Linear(slot_dim, dim)
        self.output_token = nn.Parameter(torch.randn(dim) * 0.02)
        self.blocks = nn.ModuleList(nn.ModuleDict({
            "norm1": nn.RMSNorm(dim), "attn": Attention(dim, heads),
            "norm2": nn.RMSNorm(dim), "ff": FeedForward(dim, ff)}) for _ in range(layers))
        self.norm = nn.RMSNorm(dim)
        self.head = nn.Linear(dim, out_dim)

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        b, t, k, _ = slots.shape
        out = self.output_token.expand(b, t, 1, -1)
        x = torch.cat([self.slot_in(slots), out], 2).reshape(b, t * (k + 1), -1)
        times = torch.arange(t, device=slots.device).repeat_interleave(k + 1)
        bias = alibi_bias(times, self.heads).to(x.dtype)
        for blk in self.blocks:
            x = x + blk["attn"](blk["norm1"](x), bias)
            x = x + blk["ff"](blk["norm2"](x))
        return self.head(self.norm(x.view(b, t, k + 1, -1)[:, :, k]))
