"""Frozen feature backbones for DINOSAUR and Slot Contrast."""

from __future__ import annotations

from torch import nn

from comet.slots.decoders import PatchPixels
from comet.slots.vit import PRESETS, ViT, ViTConfig, load_vit


def build_backbone(name: str, image_size: int, weights: str | None = None,
                   vit: dict | None = None, load_weights: bool = True,
                   background: str = "none") -> tuple[nn.Module, int]:
    """(backbone, patches per side). ``name``: "patches:P" for raw P x P pixel patches,
    or a ViT preset (timm spelling); ``vit`` overrides the preset's shape (e.g. a small
    randomly initialised ViT); ``weights`` a local checkpoint. With ``load_weights``
    False the ViT is built empty (its weights then come from an extractor checkpoint).
    ``background`` "median": raw patches of the image minus the training frames'
    median (PatchPixels)."""
    if background not in ("none", "median"):
        raise ValueError(f"background must be 'none' or 'median', got {background!r}")
    if background != "none" and not name.startswith("patches:"):
        raise ValueError(f"background {background!r} needs a raw-patch backbone "
                         f"(\"patches:P\"), not {name!r}")
    if name.startswith("patches:"):
        size = name.split(":", 1)[1]
        if not size.isdigit() or int(size) < 1:
            raise ValueError(f"backbone {name!r}: the patch size must be a positive integer")
        patch = int(size)
        backbone = PatchPixels(patch, image_size if background != "none" else None)
    else:
        base = PRESETS.get(name, ViTConfig())
        config = ViTConfig(**{**base.to_dict(), "image_size": image_size, **(vit or {})})
        if load_weights and (weights is not None or vit is None):
            backbone = load_vit(name, weights, config)
        else:
            backbone = ViT(config)
        patch = config.patch_size
    if image_size % patch:
        raise ValueError(f"image_size {image_size} is not divisible by the patch size {patch}")
    for p in backbone.parameters():
        p.requires_grad_(False)
    return backbone.eval(), image_size // patch
