"""Small building blocks shared by the world model's modules."""

from torch import nn


def maybe_dropout(p: float) -> nn.Module:
    """Dropout, or nothing at p = 0 (a module call per token block saved in the search)."""
    return nn.Dropout(p) if p > 0 else nn.Identity()
