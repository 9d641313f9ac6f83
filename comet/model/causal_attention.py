"""Object-causal attention (SPEC §5, after STICA) and the small transformer that uses it
for the policy and value predictions.

Each token carries a group-membership row: w = [1, 0, 0] for the target token and
[0, alpha_k, 1 - alpha_k] for slot k (causal / non-causal). With the group graph
G = [[1, 1, 0], [0, 1, 0], [0, 0, 1]], C = W G W^T scales the attention probabilities;
rows are then renormalised. Only the target token's output is read.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from comet.model.layers import maybe_dropout

GROUP_GRAPH = torch.tensor([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
RENORM_EPS = 1e-8


def causal_weights(alpha: torch.Tensor) -> torch.Tensor:
    """C = W G W^T, (B, K+1, K+1) with the target token first, from alpha (B, K) in [0, 1]."""
    if alpha.dim() != 2:
        raise ValueError(f"alpha must be (B, K), got {tuple(alpha.shape)}")
    batch = alpha.shape[0]
    target = alpha.new_tensor([1.0, 0.0, 0.0]).expand(batch, 1, 3)
    slots = torch.stack([torch.zeros_like(alpha), alpha, 1 - alpha], dim=-1)
    w = torch.cat([target, slots], dim=1)  # (B, K+1, 3)
    return w @ GROUP_GRAPH.to(alpha) @ w.transpose(1, 2)


def object_causal_probs(q: torch.Tensor, k: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """softmax(q k^T / sqrt(d)) * C, rows renormalised: (B, heads, Q, K+1) for the
    queries of the first Q tokens (all K+1, or only the target token's)."""
    scores = q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])
    probs = torch.softmax(scores, dim=-1) * causal_weights(alpha)[:, None, :q.shape[-2]]
    return probs / (probs.sum(dim=-1, keepdim=True) + RENORM_EPS)


def object_causal_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor,
                            alpha: torch.Tensor) -> torch.Tensor:
    """q, k, v (B, heads, K+1, d), alpha (B, K) -> (B, heads, K+1, d). No dropout here."""
    return object_causal_probs(q, k, alpha) @ v


class ObjectCausalSelfAttention(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not divisible by {heads} heads")
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.attn_dropout = maybe_dropout(dropout)
        self.resid_dropout = maybe_dropout(dropout)

    def forward(self, x: torch.Tensor, alpha: torch.Tensor, target_only: bool = False
                ) -> torch.Tensor:
        """x (B, K+1, E) -> (B, K+1, E), or with ``target_only`` the target token's
        output alone (B, 1, E)."""
        b, t, e = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.heads, e // self.heads).permute(2, 0, 3, 1, 4)
        if target_only:
            q, t = q[:, :, :1], 1
        probs = self.attn_dropout(object_causal_probs(q, k, alpha))
        y = (probs @ v).transpose(1, 2).reshape(b, t, e)
        return self.resid_dropout(self.proj(y))


class ObjectCausalTransformer(nn.Module):
    """[target token ; h^1..h^K] through pre-LN blocks with object-causal attention;
    returns the target token's output (B, E)."""

    def __init__(self, width: int, heads: int, layers: int, dropout: float):
        super().__init__()
        self.target = nn.Parameter(torch.zeros(width))
        nn.init.normal_(self.target, std=0.02)
        self.blocks = nn.ModuleList()
        for _ in range(layers):
            self.blocks.append(nn.ModuleDict({
                "ln_1": nn.LayerNorm(width),
                "attn": ObjectCausalSelfAttention(width, heads, dropout),
                "ln_2": nn.LayerNorm(width),
                "mlp": nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(),
                                     nn.Linear(4 * width, width), maybe_dropout(dropout)),
            }))
        self.ln_f = nn.LayerNorm(width)

    def forward(self, slots: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        """slots (B, K, E), alpha (B, K) -> (B, E)."""
        x = torch.cat([self.target.expand(slots.shape[0], 1, -1), slots], dim=1)
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            # only the target token's output is read, so the last block computes its row
            # alone: the same result with a seventh of the MLP's work at K = 6
            a = block["attn"](block["ln_1"](x), alpha, target_only=i == last)
            x = (x[:, :1] if i == last else x) + a
            x = x + block["mlp"](block["ln_2"](x))
        return self.ln_f(x[:, 0])
