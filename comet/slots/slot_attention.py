"""Slot Attention (Locatello et al., 2020), with three ways to start the slots.

Slots compete for input features through a softmax over slots; each iteration updates
them with a GRU and a residual MLP. Initial slots come from a learned Gaussian
("gaussian": fresh samples each call), fixed learned vectors ("learned"), or are given
(``init_slots``: temporal seeding with the previous frame's slots).

``grid`` (translation frames, after Invariant Slot Attention, Biza et al., 2023): each
slot also carries a position (x, y) in [-1, 1] on the inputs' grid, the attention-weighted
mean of its inputs' positions, and inputs enter a slot's keys and values relative to it
(with no absolute position embedding on the inputs). The slot vector can then say what
an object is and leave where to the position, which a decoder that draws in the slot's
frame (``relative_features``) needs. A slot is then (D + 2,): the vector, then x, y.
Unlike ISA's MLP over per-slot keys, the relative position enters linearly through a few
of its quadratic features, so it costs O(K N) rather than O(K N D) per iteration; the
quadratic terms let a slot prefer inputs near it.
"""

from __future__ import annotations

import torch
from torch import nn

INIT_MODES = ("gaussian", "learned")
POSITION_DIMS = 2
# relative positions are scaled so that an object of these tasks (about a sixth of the
# image) spans about one unit: its quadratic features are then of order one
RELATIVE_SCALE = 4.0


def grid_coordinates(grid: int) -> torch.Tensor:
    """(grid^2, 2) cell centres (x, y) in [-1, 1], row-major like the patch grid."""
    ramp = (torch.arange(grid) + 0.5) / grid * 2 - 1
    y, x = torch.meshgrid(ramp, ramp, indexing="ij")
    return torch.stack([x, y], -1).reshape(-1, 2)


def relative_features(coords: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
    """coords (N, 2), positions (B, K, 2) -> (B, K, N, 5): each cell's (x, y, x^2, y^2,
    xy) relative to each slot's position, in units of 1 / RELATIVE_SCALE."""
    x, y = ((coords - positions[..., None, :]) * RELATIVE_SCALE).unbind(-1)
    return torch.stack([x, y, x * x, y * y, x * y], -1)


class SlotAttention(nn.Module):
    def __init__(self, num_slots: int, slot_dim: int, input_dim: int, iterations: int = 3,
                 mlp_hidden: int | None = None, init: str = "gaussian", eps: float = 1e-8,
                 grid: int | None = None):
        super().__init__()
        if init not in INIT_MODES:
            raise ValueError(f"init must be one of {INIT_MODES}, got {init!r}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        self.num_slots, self.slot_dim, self.iterations = num_slots, slot_dim, iterations
        self.init, self.eps, self.grid = init, eps, grid
        self.state_dim = slot_dim + (POSITION_DIMS if grid else 0)
        if init == "gaussian":
            self.mu = nn.Parameter(torch.randn(1, 1, slot_dim) * slot_dim**-0.5)
            self.log_sigma = nn.Parameter(torch.full((1, 1, slot_dim), -1.0))
        else:
            self.slots_init = nn.Parameter(torch.randn(1, num_slots, slot_dim) * slot_dim**-0.5)
        self.norm_inputs = nn.LayerNorm(input_dim)
        self.norm_slots = nn.LayerNorm(slot_dim)
        self.norm_mlp = nn.LayerNorm(slot_dim)
        self.to_q = nn.Linear(slot_dim, slot_dim, bias=False)
        self.to_k = nn.Linear(input_dim, slot_dim, bias=False)
        self.to_v = nn.Linear(input_dim, slot_dim, bias=False)
        self.gru = nn.GRUCell(slot_dim, slot_dim)
        hidden = mlp_hidden or 4 * slot_dim
        self.mlp = nn.Sequential(nn.Linear(slot_dim, hidden), nn.ReLU(),
                                 nn.Linear(hidden, slot_dim))
        if grid:
            self.register_buffer("coords", grid_coordinates(grid), persistent=False)
            # the relative position's share of every key and value
            self.to_relative = nn.Linear(5, slot_dim, bias=False)
            if init == "learned":
                self.positions_init = nn.Parameter(torch.rand(1, num_slots, 2) * 2 - 1)

    def initial_slots(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        if self.init == "learned":
            slots = self.slots_init.expand(batch, -1, -1)
            if self.grid:
                slots = torch.cat([slots, self.positions_init.expand(batch, -1, -1)], -1)
            return slots
        like = dict(generator=generator, device=self.mu.device, dtype=self.mu.dtype)
        slots = self.mu + self.log_sigma.exp() * torch.randn(batch, self.num_slots,
                                                             self.slot_dim, **like)
        if self.grid:  # positions uniform over the image, fresh like the vectors
            slots = torch.cat([slots, torch.rand(batch, self.num_slots, 2, **like) * 2 - 1], -1)
        return slots

    def forward(self, inputs: torch.Tensor, init_slots: torch.Tensor | None = None,
                iterations: int | None = None, generator: torch.Generator | None = None):
        """inputs (B, N, input_dim) -> (slots (B, K, D) or (B, K, D + 2) with ``grid``,
        attention (B, K, N)); the attention is the last iteration's, normalised over
        slots (a soft segmentation)."""
        b = inputs.shape[0]
        if init_slots is None:
            slots = self.initial_slots(b, generator)
        else:
            if init_slots.shape != (b, self.num_slots, self.state_dim):
                raise ValueError(f"init_slots must be {(b, self.num_slots, self.state_dim)}, "
                                 f"got {tuple(init_slots.shape)}")
            slots = init_slots
        inputs = self.norm_inputs(inputs)
        k, v = self.to_k(inputs), self.to_v(inputs)
        scale = self.slot_dim**-0.5
        for _ in range(iterations or self.iterations):
            previous, positions = slots[..., :self.slot_dim], slots[..., self.slot_dim:]
            q = self.to_q(self.norm_slots(previous))
            logits = torch.einsum("bkd,bnd->bkn", q, k)
            if self.grid:  # key_kn = k_n + W rel_kn, so q.key_kn = q.k_n + (W^T q).rel_kn
                rel = relative_features(self.coords, positions)
                logits = logits + torch.einsum("bkf,bknf->bkn", q @ self.to_relative.weight, rel)
            attn = torch.softmax(logits * scale, dim=1)
            weights = attn / (attn.sum(dim=-1, keepdim=True) + self.eps)
            updates = torch.einsum("bkn,bnd->bkd", weights, v)
            if self.grid:
                updates = updates + self.to_relative(torch.einsum("bkn,bknf->bkf", weights, rel))
            slots = self.gru(updates.reshape(-1, self.slot_dim),
                             previous.reshape(-1, self.slot_dim)).view(b, -1, self.slot_dim)
            slots = slots + self.mlp(self.norm_mlp(slots))
            if self.grid:
                slots = torch.cat([slots, weights @ self.coords], -1)
        return slots, attn
