"""A small trainable CNN beside a frozen backbone, for the feature-reconstruction
extractors: raw pixel patches say nothing about the shape an object makes beyond its
patch (RandomObjs' same-coloured objects merge, its larger ones split), so Slot
Attention also reads CNN features whose receptive field spans a whole object. The
reconstruction target stays the frozen backbone's features, so nothing can collapse."""

from __future__ import annotations

import torch
from torch import nn


class ContextCNN(nn.Module):
    """images (B, 3, S, S) -> features (B, (S / P)^2, C) on the backbone's P x P patch
    grid. ``channels`` lists the layers' widths: a 5x5 conv, then 3x3 convs; the first
    log2(P) layers have stride 2, the rest stride 1 (more layers, wider context)."""

    def __init__(self, channels: list[int], patch_size: int):
        super().__init__()
        downsamples = patch_size.bit_length() - 1
        if patch_size < 1 or 2**downsamples != patch_size:
            raise ValueError(f"encoder_channels needs a power-of-two patch size, got {patch_size}")
        if len(channels) < max(downsamples, 1):
            raise ValueError(f"encoder_channels needs at least {max(downsamples, 1)} layers to "
                             f"reach {patch_size}x{patch_size} patches, got {channels}")
        layers, c_in = [], 3
        for i, c in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c, k, stride=2 if i < downsamples else 1,
                                 padding=k // 2), nn.ReLU()]
            c_in = c
        self.cnn = nn.Sequential(*layers)
        self.feature_dim = c_in

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.cnn(images).flatten(2).transpose(1, 2)
