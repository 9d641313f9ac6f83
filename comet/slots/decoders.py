"""Pieces shared by the feature-reconstruction extractors (DINOSAUR, Slot Contrast)."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from comet.slots.slot_attention import POSITION_DIMS, grid_coordinates, relative_features


def feature_projection(in_dim: int, out_dim: int) -> nn.Sequential:
    """LayerNorm + two-layer MLP from backbone features to Slot Attention inputs."""
    return nn.Sequential(nn.LayerNorm(in_dim), nn.Linear(in_dim, out_dim), nn.ReLU(),
                         nn.Linear(out_dim, out_dim))


def sub_patch_cells(feature_dim: int, alphas_per_patch: int) -> int:
    """Checks that a patch's features split into one group per alpha."""
    if feature_dim % alphas_per_patch:
        raise ValueError(f"{feature_dim} features do not split into {alphas_per_patch} "
                         f"sub-patch cells")
    return alphas_per_patch


class MLPDecoder(nn.Module):
    """Decodes each slot at every patch position (slot + learned position embedding ->
    MLP -> features and alpha logits); a softmax over slots turns the alphas into
    masks, and the reconstruction is the mask-weighted sum of the slots' features.

    With ``alphas_per_patch`` = A > 1 each patch gets A alphas, and its F features are
    read as F / A channels of A sub-patch cells (the channel-major order of
    ``nn.Unfold``), each cell mixed with its own alpha: raw pixel patches then get
    pixel-resolution masks at the cost of a wider last layer.

    ``relative`` (slots with positions, from Slot Attention's ``grid``): the position
    embedding is a learned linear map of each patch's position relative to the slot's
    (its ``relative_features``), so a slot draws its object in its own frame: one
    template per shape, wherever the object is, where absolute positions make the MLP
    learn each shape at every place."""

    def __init__(self, slot_dim: int, feature_dim: int, num_patches: int,
                 hidden: tuple[int, ...] = (1024, 1024, 1024), alphas_per_patch: int = 1,
                 relative: bool = False):
        super().__init__()
        self.alphas = sub_patch_cells(feature_dim, alphas_per_patch)
        self.relative = relative
        if relative:
            grid = math.isqrt(num_patches)
            self.register_buffer("coords", grid_coordinates(grid), persistent=False)
            self.pos = nn.Linear(5,
                                 hidden[0] if hidden else feature_dim + alphas_per_patch,
                                 bias=False)
        else:
            self.pos = nn.Parameter(torch.randn(1, 1, num_patches, slot_dim) * 0.02)
        layers, width = [], slot_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, feature_dim + alphas_per_patch))
        self.mlp = nn.Sequential(*layers)

    def forward(self, slots: torch.Tensor, patches: torch.Tensor | None = None):
        """slots (B, K, D) -> (reconstruction (B, N, F), masks (B, K, N, A)), A the
        alphas per patch; ``patches`` (n,) decodes only those patch positions (N = n):
        each position is decoded on its own, so this equals indexing the full output."""
        return mix(self.mlp[1:](self._first_layer(slots, patches)), self.alphas)

    def masks(self, slots: torch.Tensor) -> torch.Tensor:
        """forward's masks alone: the last layer's alpha rows, not its feature rows
        (a quarter of the decoder's cost at the 2D extractor's sizes)."""
        out = self._first_layer(slots)
        if len(self.mlp) == 1:  # the first layer is the last
            alphas = out[..., -self.alphas:]
        else:
            last = self.mlp[-1]
            alphas = F.linear(self.mlp[1:-1](out), last.weight[-self.alphas:],
                              last.bias[-self.alphas:])
        return torch.softmax(alphas, dim=1)

    def _first_layer(self, slots: torch.Tensor, patches: torch.Tensor | None = None):
        """The first layer's output (B, K, N, width) at each patch position."""
        # the first layer is affine, so W(slot + pos) = W slot + W pos: it runs on K slots
        # and N positions instead of K x N sums
        first = self.mlp[0]
        if self.relative:
            coords = self.coords if patches is None else self.coords[patches]
            slots, positions = slots[..., :-POSITION_DIMS], slots[..., -POSITION_DIMS:]
            return first(slots)[:, :, None] + self.pos(relative_features(coords, positions))
        pos = self.pos if patches is None else self.pos[:, :, patches]
        return first(slots)[:, :, None] + F.linear(pos, first.weight)


def mix(out: torch.Tensor, alphas: int):
    """Per-slot decoder outputs (B, K, N, F + A) -> (reconstruction (B, N, F), masks
    (B, K, N, A)): a softmax over slots of the A alpha logits, each mixing its own F / A
    channels of the features (the channel-major cell order of ``nn.Unfold``)."""
    masks = torch.softmax(out[..., -alphas:], dim=1)
    feats = out[..., :-alphas].unflatten(-1, (-1, alphas))  # (B, K, N, F / A, A)
    recon = (masks[..., None, :] * feats).sum(dim=1).flatten(-2)
    return recon, masks


class PatchPixels(nn.Module):
    """A parameter-free "backbone" for CPU-sized experiments where no pretrained ViT is at
    hand: each patch's raw pixels as its feature vector. Unlike a ViT's, these features
    carry no position, so the model adds a learned position embedding to them.

    ``image_size`` given: the patches are of the image minus a fixed background image
    (a buffer, saved with the weights; zeros until ``fit_background``). A fixed camera's
    static scene then reads as zero, as the 2D tasks' flat backgrounds do, and cannot
    be reconstructed from positions alone."""

    has_position = False

    def __init__(self, patch_size: int, image_size: int | None = None):
        super().__init__()
        self.patch_size = patch_size
        self.unfold = nn.Unfold(patch_size, stride=patch_size)
        self.register_buffer("background", None if image_size is None
                             else torch.zeros(3, image_size, image_size))

    @property
    def feature_dim(self) -> int:
        return 3 * self.patch_size**2

    def fit_background(self, images: torch.Tensor) -> None:
        """The per-pixel median of ``images`` (N, 3, S, S) becomes the background."""
        if self.background is None:
            raise ValueError("this backbone subtracts no background")
        if images.shape[1:] != self.background.shape:
            raise ValueError(f"background images must be (N, *{tuple(self.background.shape)}), "
                             f"got {tuple(images.shape)}")
        # numpy's median averages the middle two of an even count; torch's takes the lower
        median = np.median(images.detach().cpu().numpy(), axis=0)
        self.background.copy_(torch.from_numpy(median))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if self.background is not None:
            images = images - self.background
        return self.unfold(images).transpose(1, 2)

    def pixels(self, features: torch.Tensor, size: int) -> torch.Tensor:
        """The inverse of ``forward``: (B, N, F) patch features -> (B, 3, size, size)."""
        images = F.fold(features.transpose(1, 2), (size, size), self.patch_size,
                        stride=self.patch_size)
        return images if self.background is None else images + self.background


class SoftPositionEmbedding(nn.Module):
    """Slot Attention's position embedding: a learned linear map of each grid cell's
    (x, y, 1 - x, 1 - y), added to its features; without it, objects of one colour would
    be indistinguishable to raw-pixel features."""

    def __init__(self, grid: int, dim: int):
        super().__init__()
        ramp = torch.linspace(0.0, 1.0, grid)
        y, x = torch.meshgrid(ramp, ramp, indexing="ij")
        self.register_buffer("ramps", torch.stack([x, y, 1 - x, 1 - y], -1).reshape(-1, 4),
                             persistent=False)
        self.linear = nn.Linear(4, dim)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return features + self.linear(self.ramps)
