"""The world model's small networks: the action-slot fusion MLP, prediction heads and
the policy/value decision networks."""

from __future__ import annotations

import torch
from torch import nn

from comet.model.causal_attention import ObjectCausalTransformer


def mlp(width_in: int, hidden: int, width_out: int, zero_last: bool = False) -> nn.Sequential:
    """LN -> Linear -> LN -> GELU -> Linear, the shape every head and the fusion use."""
    last = nn.Linear(hidden, width_out)
    if zero_last:  # the first predictions are 0 (uniform policy, zero value and reward)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
    return nn.Sequential(nn.LayerNorm(width_in), nn.Linear(width_in, hidden), nn.LayerNorm(hidden),
                         nn.GELU(), last)


def prediction_head(width: int, width_out: int, lightzero: bool = False,
                    zero_last: bool = False) -> nn.Sequential:
    """A head on E-wide token outputs: the release's shape, ``mlp(E, 4E, out)``, or with
    ``lightzero`` LightZero's UniZero head, Linear(E, E) -> GELU (tanh) -> Linear."""
    if not lightzero:
        return mlp(width, 4 * width, width_out, zero_last)
    last = nn.Linear(width, width_out)
    if zero_last:
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
    return nn.Sequential(nn.Linear(width, width), nn.GELU(approximate="tanh"), last)


def last_linear(head: nn.Sequential) -> nn.Linear:
    """A head's output layer (a normalisation such as SimNorm may follow it)."""
    return next(m for m in reversed(head) if isinstance(m, nn.Linear))


class ShortSoftmax(torch.autograd.Function):
    """Softmax over a short last dimension from elementwise kernels: ATen's CPU softmax
    over 8 values takes 5x as long, its forward and backward 3x (docs/decisions.md,
    "Speed")."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        e = (x - x.amax(-1, keepdim=True)).exp()
        p = e / e.sum(-1, keepdim=True)
        ctx.save_for_backward(p)
        return p

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (p,) = ctx.saved_tensors
        return p * (grad - (grad * p).sum(-1, keepdim=True))


class SimNorm(nn.Module):
    """Softmax over groups of ``group`` features (UniZero's latent normalisation)."""

    def __init__(self, group: int = 8):
        super().__init__()
        self.group = group

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shape = x.shape
        groups = x.reshape(*shape[:-1], -1, self.group)
        # a GPU's softmax is one kernel where these are four
        p = ShortSoftmax.apply(groups) if x.device.type == "cpu" else groups.softmax(-1)
        return p.reshape(shape)


class ActionEmbedding(nn.Module):
    """e(a): a table for discrete actions, a two-layer MLP for continuous ones."""

    def __init__(self, num_actions: int, width: int, continuous: bool):
        super().__init__()
        self.continuous = continuous
        self.num_actions = num_actions
        if continuous:
            self.net = nn.Sequential(nn.Linear(num_actions, width), nn.GELU(),
                                     nn.Linear(width, width))
        else:
            self.net = nn.Embedding(num_actions, width)

    def forward(self, action: torch.Tensor) -> torch.Tensor:
        if self.continuous:
            if action.shape[-1] != self.num_actions:
                raise ValueError(f"continuous actions must end in dimension {self.num_actions}, "
                                 f"got {tuple(action.shape)}")
            return self.net(action.to(self.net[0].weight.dtype))
        if action.dtype.is_floating_point:
            raise ValueError("discrete actions must be an integer tensor")
        # a data-dependent check would split a compiled graph; the compiled search's
        # actions are its own tree's, always in range
        if (not torch.compiler.is_compiling() and action.numel()
                and (action.min() < 0 or action.max() >= self.num_actions)):
            raise ValueError(f"discrete actions must lie in [0, {self.num_actions})")
        return self.net(action)


class DecisionNetwork(nn.Module):
    """Maps a block's slot-token outputs (B, K, E) to one prediction (policy logits or
    value logits): through an object-causal transformer with its target token, or, for
    the monolithic variant, an MLP on the mean token."""

    def __init__(self, width: int, out: int, object_causal: bool, heads: int, layers: int,
                 dropout: float, lightzero_head: bool = False):
        super().__init__()
        self.causal = (ObjectCausalTransformer(width, heads, layers, dropout)
                       if object_causal else None)
        self.head = prediction_head(width, out, lightzero_head, zero_last=True)

    def forward(self, slots: torch.Tensor, alpha: torch.Tensor | None) -> torch.Tensor:
        x = slots.mean(dim=1) if self.causal is None else self.causal(slots, alpha)
        return self.head(x)
