"""Slot Attention (Locatello et al., 2020), with three ways to start the slots.

Slots compete for input features through a softmax over slots; each iteration updates
them with a GRU and a residual MLP. Initial slots come from a learned Gaussian
("gaussian": fresh samples each call), fixed learned vectors ("learned"), or are given
(``init_slots``: temporal seeding with the previous frame's slots).

``bilevel`` (BO-QSA, Jia et al., 2023): gradients flow only through the last iteration,
and straight through from its input to the initial slots, so learned initial slots are
trained as the queries the iterations start from.
"""

from __future__ import annotations

import torch
from torch import nn

INIT_MODES = ("gaussian", "learned")


class SlotAttention(nn.Module):
    def __init__(self, num_slots: int, slot_dim: int, input_dim: int, iterations: int = 3,
                 mlp_hidden: int | None = None, init: str = "gaussian", eps: float = 1e-8,
                 bilevel: bool = False):
        super().__init__()
        if init not in INIT_MODES:
            raise ValueError(f"init must be one of {INIT_MODES}, got {init!r}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        self.num_slots, self.slot_dim, self.iterations = num_slots, slot_dim, iterations
        self.init, self.eps, self.bilevel = init, eps, bilevel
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

    def initial_slots(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        if self.init == "learned":
            return self.slots_init.expand(batch, -1, -1)
        noise = torch.randn(batch, self.num_slots, self.slot_dim, generator=generator,
                            device=self.mu.device, dtype=self.mu.dtype)
        return self.mu + self.log_sigma.exp() * noise

    def forward(self, inputs: torch.Tensor, init_slots: torch.Tensor | None = None,
                iterations: int | None = None, generator: torch.Generator | None = None):
        """inputs (B, N, input_dim) -> (slots (B, K, D), attention (B, K, N)); the
        attention is the last iteration's, normalised over slots (a soft segmentation)."""
        b = inputs.shape[0]
        if init_slots is None:
            slots = self.initial_slots(b, generator)
        else:
            if init_slots.shape != (b, self.num_slots, self.slot_dim):
                raise ValueError(f"init_slots must be {(b, self.num_slots, self.slot_dim)}, "
                                 f"got {tuple(init_slots.shape)}")
            slots = init_slots
        inputs = self.norm_inputs(inputs)
        k, v = self.to_k(inputs), self.to_v(inputs)
        scale = self.slot_dim**-0.5
        start = slots
        n = iterations or self.iterations
        for i in range(n):
            if self.bilevel and i == n - 1:
                slots = slots.detach() + start - start.detach()
            previous = slots
            q = self.to_q(self.norm_slots(slots))
            attn = torch.softmax(torch.einsum("bkd,bnd->bkn", q, k) * scale, dim=1)
            weights = attn / (attn.sum(dim=-1, keepdim=True) + self.eps)
            updates = torch.einsum("bkn,bnd->bkd", weights, v)
            slots = self.gru(updates.reshape(-1, self.slot_dim),
                             previous.reshape(-1, self.slot_dim)).view(b, -1, self.slot_dim)
            slots = slots + self.mlp(self.norm_mlp(slots))
        return slots, attn
