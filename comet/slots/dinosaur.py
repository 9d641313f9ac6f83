"""DINOSAUR (Seitzer et al., 2023): Slot Attention over frozen ViT patch features, trained
to reconstruct those features with an MLP decoder and per-slot alpha masks."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from comet.config import check_fraction, check_positive
from comet.slots.backbones import build_backbone
from comet.slots.decoders import MLPDecoder, PatchPixels, SoftPositionEmbedding, feature_projection
from comet.slots.extractor import SlotExtractor, to_images
from comet.slots.slot_attention import SlotAttention

# measured, not adopted and removed -> the value at which they did nothing
REMOVED_OPTIONS = {"decoder": "mlp", "bilevel": False, "encoder_channels": None,
                   "slot_scales": False, "decoder_octaves": 0}


def drop_removed(data: dict, removed: dict) -> dict:
    """``data`` without the removed options, which must hold their neutral values."""
    for key, neutral in removed.items():
        if key in data and data[key] != neutral:
            raise ValueError(f"{key}={data[key]!r} was removed (measured and not adopted, see "
                             f"docs/decisions.md)")
    return {k: v for k, v in data.items() if k not in removed}


@dataclass
class FeatureSlotConfig:
    """What DINOSAUR and Slot Contrast share: a frozen backbone's features, Slot Attention
    and a feature decoder; DINOSAUR's defaults."""
    num_slots: int = 5
    slot_dim: int = 64
    image_size: int = 224
    iterations: int = 3
    backbone: str = "vit_base_patch8_224.dino"
    backbone_weights: str | None = None
    backbone_vit: dict | None = None  # ViTConfig overrides (small test backbones)
    decoder_hidden: list[int] = field(default_factory=lambda: [1024, 1024, 1024])
    init: str = "gaussian"
    pixel_masks: bool = False  # raw-patch backbones: one alpha per pixel, not per patch
    slot_positions: bool = False  # slots carry a position; inputs and decoder relative to it
    # "median": raw patches of the frame minus the training frames' per-pixel median, for
    # fixed cameras over a static scene (docs/decisions.md#background)
    background: str = "none"
    # pretraining (paper's appendix)
    steps: int = 500_000
    batch_size: int = 64
    lr: float = 4e-4
    warmup_steps: int = 10_000
    half_life: int = 100_000  # exponential decay after warm-up
    grad_clip: float = 1.0
    decode_fraction: float = 1.0  # < 1: each step reconstructs a random subset of patches

    # extractor checkpoints saved before the removed options (docs/decisions.md) load
    upgrade = staticmethod(lambda data: drop_removed(data, REMOVED_OPTIONS))

    def __post_init__(self):
        check_positive(self, "num_slots", "slot_dim", "image_size", "iterations", "steps",
                       "batch_size", "lr", "half_life", "grad_clip")
        check_fraction(self, "decode_fraction")


@dataclass
class DinosaurConfig(FeatureSlotConfig):
    eval_iterations: int | None = None  # when not training (encode, RL); default: iterations
    restarts: int = 1  # when not training: draws of the slot prior per first frame, best kept

    def __post_init__(self):
        super().__post_init__()
        check_positive(self, "restarts")
        if self.restarts > 1 and self.init != "gaussian":
            raise ValueError("restarts draw the slot prior again: they need init: gaussian "
                             f"(init {self.init!r} starts the same way every time)")
        if self.eval_iterations is not None:
            check_positive(self, "eval_iterations")


class FeatureSlotModel(SlotExtractor):
    """Backbone -> projection -> Slot Attention -> MLP decoder (shared with Slot Contrast)."""

    def __init__(self, config: FeatureSlotConfig, load_weights: bool = True):
        super().__init__()
        self.config = c = config
        self.backbone, grid = build_backbone(c.backbone, c.image_size, c.backbone_weights,
                                             c.backbone_vit, load_weights, c.background)
        self.grid = grid
        feat = self.backbone.feature_dim
        # slots with positions see inputs relative to them, so no absolute position here
        absolute = not (self.backbone.has_position or c.slot_positions)
        position = [SoftPositionEmbedding(grid, feat)] if absolute else []
        self.project = nn.Sequential(*position, *feature_projection(feat, c.slot_dim))
        self.slot_attention = SlotAttention(c.num_slots, c.slot_dim, c.slot_dim, c.iterations,
                                            init=c.init,
                                            grid=grid if c.slot_positions else None)
        self.cell = 1  # mask cells per patch side
        if c.pixel_masks:
            if not isinstance(self.backbone, PatchPixels):
                raise ValueError(f"pixel_masks needs a raw-patch backbone (\"patches:P\"), "
                                 f"not {c.backbone!r}: ViT features do not split into pixels")
            self.cell = self.backbone.patch_size
        self.decoder = MLPDecoder(c.slot_dim, feat, grid * grid, tuple(c.decoder_hidden),
                                  alphas_per_patch=self.cell**2, relative=c.slot_positions)

    @property
    def slot_dim(self) -> int:
        """The width of a slot as encode() returns it: with slot_positions, the vector
        and then the slot's (x, y)."""
        return self.slot_attention.state_dim

    def features(self, images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.backbone(images)

    def prepare(self, frames: torch.Tensor) -> None:
        if self.config.background == "median":
            device = self.backbone.background.device
            self.backbone.fit_background(to_images(frames.to(device), self.config.image_size))

    def train(self, mode: bool = True):
        super().train(mode)
        self.backbone.eval()  # frozen, always
        return self

    def _slots(self, feats, init_slots, iterations=None):
        """Slot Attention over the backbone's features ``feats``."""
        slots, attn = self.slot_attention(self.project(feats), init_slots, iterations)
        return slots, attn.view(len(slots), -1, self.grid, self.grid)

    def slots_from_features(self, feats, init_slots):
        return self._slots(feats, init_slots)

    def _reconstruction_loss(self, feats, slots):
        """MSE of the decoded features; while training with ``decode_fraction`` < 1, over
        a random subset of patch positions (an unbiased estimate of the full loss at a
        fraction of the decoder's cost, which dominates a step)."""
        patches = None
        n = feats.shape[-2]
        keep = max(1, round(self.config.decode_fraction * n))
        if self.training and keep < n:
            patches = torch.randperm(n, device=feats.device)[:keep]
            feats = feats[..., patches, :]
        recon, masks = self.decoder(slots, patches)
        return F.mse_loss(recon, feats), masks

    def slot_masks(self, slots: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """The decoder's alpha masks, as DINOSAUR reports its segmentations: (B, K, h, w)
        with h = w = the patch grid, or the image size with ``pixel_masks``."""
        decoded = self.decoder.masks(slots)
        b, k, g, c = len(slots), decoded.shape[1], self.grid, self.cell
        # (B, K, rows, cols, cell rows, cell cols) -> (B, K, rows * cell, cols * cell)
        decoded = decoded.view(b, k, g, g, c, c).permute(0, 1, 2, 4, 3, 5)
        return decoded.reshape(b, k, g * c, g * c)


class Dinosaur(FeatureSlotModel):
    name = "dinosaur"

    def slots_from_features(self, feats, init_slots):
        # more iterations than trained with settle the slots further (Locatello et al.,
        # 2020): on RandomObjs 3 -> 5 raised held-out FG-ARI by 0.013
        # (docs/decisions.md#eval_iterations)
        iterations = None if self.training else self.config.eval_iterations
        return self._slots(feats, init_slots, iterations)

    def encode_first(self, images):
        """With ``restarts`` R > 1 (outside training), R draws of the slot prior per
        image, each settled as usual (prior, then seeded with the result); each image
        keeps the draw whose slots reconstruct its features best. Slot Attention is a
        local search, and a draw that splits one object between two slots or merges two
        usually reconstructs worse (no labels used). The frozen backbone runs once."""
        r = self.config.restarts
        if self.training or r == 1:
            return super().encode_first(images)
        b = len(images)
        feats = self.features(images).repeat(r, 1, 1)  # restart-major
        slots, _ = self._slots(feats, None, self.config.eval_iterations)
        slots, attn = self._slots(feats, slots, self.config.eval_iterations)
        recon, _ = self.decoder(slots)
        error = (recon - feats).pow(2).mean((1, 2)).view(r, b)
        best = error.argmin(0) * b + torch.arange(b, device=error.device)
        return slots[best], attn[best]

    def loss(self, batch, step):
        feats = self.features(batch)
        slots, _ = self._slots(feats, None)
        loss, _ = self._reconstruction_loss(feats, slots)
        return {"loss": loss, "reconstruction": loss.detach()}
