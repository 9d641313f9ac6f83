"""A fully connected graph network over slots (C-SWM style, as in OCDreamer): every
ordered pair of different slots sends a message edge_mlp([src, dst, action]), each slot
sums the messages it receives, and node_mlp([node, messages, action]) gives its output.
Nothing depends on the slots' order: permuting the input permutes the output."""

from __future__ import annotations

import torch
from torch import nn


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int) -> nn.Sequential:
    """``layers`` hidden layers of Linear -> LayerNorm -> SiLU (DreamerV3's), then a
    linear output; ``layers=0`` is one linear map."""
    mods, width = [], in_dim
    for _ in range(layers):
        mods += [nn.Linear(width, hidden), nn.LayerNorm(hidden), nn.SiLU()]
        width = hidden
    return nn.Sequential(*mods, nn.Linear(width, out_dim))


class SlotGNN(nn.Module):
    """(B, K, F) nodes [+ (B, A) action, copied to every node and edge] -> (B, K, out)."""

    def __init__(self, node_dim: int, out_dim: int, hidden: int = 128, action_dim: int = 0,
                 node_layers: int = 2):
        super().__init__()
        self.node_dim, self.action_dim = node_dim, action_dim
        # the edge MLP's first layer reads [src, dst, action]; being linear, it is applied
        # per node and per action and broadcast over the K x K pairs (the same map)
        self.edge_in = nn.Linear(2 * node_dim + action_dim, hidden)
        self.edge_out = nn.Sequential(nn.LayerNorm(hidden), nn.SiLU(), nn.Linear(hidden, hidden))
        self.node = mlp(node_dim + hidden + action_dim, hidden, out_dim, node_layers)

    def messages(self, nodes: torch.Tensor, action: torch.Tensor | None) -> torch.Tensor:
        """(B, K, hidden): each slot's sum of the messages from every other slot."""
        f = self.node_dim
        w, b = self.edge_in.weight, self.edge_in.bias
        src = nodes @ w[:, :f].T
        dst = nodes @ w[:, f:2 * f].T + b
        pre = src.unsqueeze(2) + dst.unsqueeze(1)  # [b, i, j]: the message i -> j
        if action is not None:
            pre = pre + (action @ w[:, 2 * f:].T)[:, None, None]
        norm, act, out = self.edge_out
        hidden = act(norm(pre))
        # every sender's but the slot's own (no self-edges); the last linear layer of the
        # edge MLP commutes with the sum, so it runs once per slot, not per pair
        summed = hidden.sum(1) - hidden.diagonal(dim1=1, dim2=2).transpose(1, 2)
        return summed @ out.weight.T + (nodes.shape[1] - 1) * out.bias

    def forward(self, nodes: torch.Tensor, action: torch.Tensor | None = None) -> torch.Tensor:
        if nodes.dim() != 3 or nodes.shape[-1] != self.node_dim:
            raise ValueError(f"SlotGNN expects nodes (B, K, {self.node_dim}), got "
                             f"{tuple(nodes.shape)}")
        if (action is None) != (self.action_dim == 0) or (
                action is not None and action.shape != (len(nodes), self.action_dim)):
            raise ValueError(f"SlotGNN expects an action (B, {self.action_dim}), got "
                             f"{None if action is None else tuple(action.shape)}")
        parts = [nodes, self.messages(nodes, action)]
        if action is not None:
            parts.append(action.unsqueeze(1).expand(-1, nodes.shape[1], -1))
        return self.node(torch.cat(parts, -1))
