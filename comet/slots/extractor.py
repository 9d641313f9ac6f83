"""The interface every slot extractor shares.

    slots, masks = extractor.encode(frames)                   # a first frame
    slots, masks = extractor.encode(next_frames, prev_slots)  # seeded with the last slots

``frames`` are uint8 (B, H, W, 3) or float (B, 3, H, W) in [0, 1]; slots are (B, K, D)
and masks (B, K, h, w) soft assignments (at the extractor's feature resolution). On a
first frame the extractor runs from its prior and then once more seeded with that
result (SPEC §3), so that slot order is settled before the episode's first step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch
import torch.nn.functional as F
from torch import nn


def to_images(frames: torch.Tensor, size: int) -> torch.Tensor:
    """uint8 (B, H, W, 3) or float (B, 3, H, W) -> float (B, 3, size, size) in [0, 1]."""
    if frames.dim() != 4:
        raise ValueError(f"frames must be (B, H, W, 3) uint8 or (B, 3, H, W) float, "
                         f"got {tuple(frames.shape)}")
    if frames.dtype == torch.uint8:
        if frames.shape[-1] != 3:
            raise ValueError(f"uint8 frames must be (B, H, W, 3), got {tuple(frames.shape)}")
        images = frames.permute(0, 3, 1, 2).float() / 255.0
    elif frames.dtype.is_floating_point:
        if frames.shape[1] != 3:
            raise ValueError(f"float frames must be (B, 3, H, W), got {tuple(frames.shape)}")
        images = frames
    else:
        raise ValueError(f"frames must be uint8 or float, got {frames.dtype}")
    if images.shape[-2:] != (size, size):
        images = F.interpolate(images, size=(size, size), mode="bilinear", align_corners=False,
                               antialias=True)
    return images


class SlotExtractor(nn.Module, ABC):
    """Subclasses set ``name`` and ``config`` (a dataclass with num_slots, slot_dim,
    image_size) and implement ``features``, ``slots_from_features`` and ``loss``."""

    name: str
    input_kind = "image"  # what encode() takes: "image" frames or "objects" tables

    @property
    def num_slots(self) -> int:
        return self.config.num_slots

    @property
    def slot_dim(self) -> int:
        return self.config.slot_dim

    @abstractmethod
    def features(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, S, S) in [0, 1] -> what Slot Attention reads (the CNN's or the
        backbone's output)."""

    @abstractmethod
    def slots_from_features(self, features: torch.Tensor, init_slots: torch.Tensor | None):
        """``features`` of B images -> (slots (B, K, D), masks (B, K, h, w)), Slot
        Attention started from ``init_slots`` or, with None, from its prior."""

    def prepare(self, frames: torch.Tensor) -> None:
        """Before training from scratch: statistics of training ``frames`` (as encode()
        takes them) that the extractor keeps fixed (default: none, and nothing read)."""

    def slots_from_images(self, images: torch.Tensor, init_slots: torch.Tensor | None):
        return self.slots_from_features(self.features(images), init_slots)

    @abstractmethod
    def loss(self, batch: torch.Tensor, step: int) -> dict[str, torch.Tensor]:
        """Training loss on a batch of frames (clips (B, T, ...) for video models);
        returns {"loss": total, ...parts}. ``step`` drives schedules."""

    def encode_first(self, images: torch.Tensor):
        # Slot Attention twice, from the prior and then seeded with its result; the
        # features once, since they are most of an encode's cost (a CNN, a ViT)
        features = self.features(images)
        slots, _ = self.slots_from_features(features, None)
        return self.slots_from_features(features, slots)

    def encode(self, frames: torch.Tensor, prev_slots: torch.Tensor | None = None):
        images = to_images(frames, self.config.image_size)
        if prev_slots is None:
            return self.encode_first(images)
        if prev_slots.shape != (len(images), self.num_slots, self.slot_dim):
            raise ValueError(f"prev_slots must be {(len(images), self.num_slots, self.slot_dim)}, "
                             f"got {tuple(prev_slots.shape)}")
        return self.slots_from_images(images, prev_slots)

    def slot_masks(self, slots: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """The segmentation an encode() result stands for (default: its masks)."""
        return masks

    def segmentations(self, frames: torch.Tensor) -> dict[str, torch.Tensor]:
        """Both readings of first frames' slots where they differ: "attention", the Slot
        Attention maps (B, K, h, w) each slot's vector is the mean over (what RL reads),
        and "decoder", the decoder's alpha masks (DINOSAUR's segmentation). They can
        disagree: on Object Reaching the alpha masks lost segmentation over training
        while the attention kept it (docs/decisions.md#attention_fg_ari). An extractor
        whose segmentation is its attention gives "attention" alone."""
        slots, attention = self.encode(frames)
        masks = self.slot_masks(slots, attention)
        if masks is attention:
            return {"attention": attention}
        return {"decoder": masks, "attention": attention}

    def freeze(self) -> SlotExtractor:
        """Evaluation mode, no gradients: how RL uses the extractor."""
        self.eval()
        for p in self.parameters():
            p.requires_grad_(False)
        return self
