"""Scalar <-> categorical value and reward encoding (SPEC §6, after MuZero/UniZero).

h(x) = sign(x)(sqrt(|x| + 1) - 1) + eps x squashes scalars; the squashed value is
two-hot encoded over an integer support (601 bins [-300, 300] for discrete tasks, 101
bins [-50, 50] for continuous). Decoding is the softmax expectation, then h^-1.
"""

from __future__ import annotations

import torch

EPS = 0.001


def scalar_transform(x: torch.Tensor, eps: float = EPS) -> torch.Tensor:
    return torch.sign(x) * (torch.sqrt(torch.abs(x) + 1) - 1) + eps * x


def inverse_scalar_transform(y: torch.Tensor, eps: float = EPS) -> torch.Tensor:
    """Closed-form inverse of ``scalar_transform``: solves eps u^2 + u - (|y| + 1 + eps) = 0
    for u = sqrt(|x| + 1), written without the cancellation of (sqrt(.) - 1) / (2 eps)."""
    c = torch.abs(y) + 1 + eps
    root = 2 * c / (torch.sqrt(1 + 4 * eps * c) + 1)
    return torch.sign(y) * (root**2 - 1)


def support(size: int, device=None) -> torch.Tensor:
    """The integer bins of an odd-sized support centred on 0, e.g. 601 -> [-300, 300]."""
    if size < 3 or size % 2 == 0:
        raise ValueError(f"support size must be odd and >= 3, got {size}")
    half = size // 2
    return torch.arange(-half, half + 1, dtype=torch.float32, device=device)


def to_two_hot(x: torch.Tensor, support: torch.Tensor) -> torch.Tensor:
    """Two-hot targets (..., S) for scalars x (...): h(x) split between its two
    neighbouring integer bins. ``support``: the bins, from ``support(size)``."""
    return two_hot(scalar_transform(x), support)


def two_hot(y: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """(..., S) weights on evenly spaced ``bins`` whose expectation is y (...) clipped to
    the bins' range: y's two neighbouring bins share it by distance."""
    width = (bins[-1] - bins[0]) / (len(bins) - 1)
    pos = ((y - bins[0]) / width).clamp(0, len(bins) - 1)
    # a NaN stays NaN in the weights (and so in any loss) instead of indexing garbage
    low = torch.floor(pos.nan_to_num(0.0)).clamp(max=len(bins) - 2)
    frac = pos - low
    idx = low.long().unsqueeze(-1)
    out = torch.zeros(*y.shape, len(bins), dtype=y.dtype, device=y.device)
    out.scatter_(-1, idx, (1 - frac).unsqueeze(-1))
    out.scatter_add_(-1, idx + 1, frac.unsqueeze(-1))
    return out


def from_logits(logits: torch.Tensor, support: torch.Tensor) -> torch.Tensor:
    """Scalars (...) from logits (..., S) over the bins ``support``."""
    return inverse_scalar_transform((torch.softmax(logits, dim=-1) * support).sum(-1))
