"""Slot Contrast (Manasyan et al., 2025): fixed learned initial slots, Slot Attention over
frozen DINOv2 features (3 iterations on a clip's first frame, 2 after), a 1-layer
transformer predictor from the slots of t to the initial slots of t+1, an MLP feature
decoder, and an optional slot-slot contrastive loss (off in the paper's setting)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from comet.config import check_positive
from comet.slots.dinosaur import FeatureSlotConfig, FeatureSlotModel


@dataclass
class SlotContrastConfig(FeatureSlotConfig):
    num_slots: int = 7
    image_size: int = 336
    iterations: int = 2
    backbone: str = "vit_small_patch14_dinov2.lvd142m"
    init: str = "learned"
    steps: int = 100_000  # pretraining (paper's appendix), with the next two
    warmup_steps: int = 2_500
    grad_clip: float = 0.05
    first_iterations: int = 3
    predictor_heads: int = 4
    contrastive_weight: float = 0.0
    contrastive_temperature: float = 0.1
    clip_length: int = 4

    def __post_init__(self):
        super().__post_init__()
        check_positive(self, "first_iterations", "predictor_heads", "contrastive_temperature",
                       "clip_length")


class SlotContrast(FeatureSlotModel):
    name = "slotcontrast"

    def __init__(self, config: SlotContrastConfig, load_weights: bool = True):
        super().__init__(config, load_weights)
        self.predictor = nn.TransformerEncoderLayer(config.slot_dim, config.predictor_heads,
                                                    4 * config.slot_dim, dropout=0.0,
                                                    batch_first=True, norm_first=True)

    def encode_first(self, images):
        # one pass of its own first-frame iterations, not the prior-then-seeded pair
        return self.slots_from_features(self.features(images), None)

    def slots_from_features(self, feats, init_slots):
        if init_slots is None:
            return self._slots(feats, None, self.config.first_iterations)
        return self._slots(feats, self.predict(init_slots))

    def predict(self, slots: torch.Tensor) -> torch.Tensor:
        """The initial slots of t+1 from the slots of t; positions (slot_positions) carry
        over, as Slot Attention moves them to where the object now is."""
        d = self.config.slot_dim
        return torch.cat([self.predictor(slots[..., :d]), slots[..., d:]], dim=-1)

    def loss(self, batch, step):
        """batch: clips (B, T, 3, S, S)."""
        if batch.dim() != 5:
            raise ValueError(f"Slot Contrast trains on clips (B, T, 3, S, S), "
                             f"got {tuple(batch.shape)}")
        b, t = batch.shape[:2]
        feats = self.features(batch.flatten(0, 1)).view(b, t, *self.features_shape)
        recon, all_slots, slots = 0.0, [], None
        for i in range(t):
            if slots is None:
                slots, _ = self._slots(feats[:, i], None,
                                       self.config.first_iterations)
            else:
                slots, _ = self._slots(feats[:, i], self.predict(slots))
            part, _ = self._reconstruction_loss(feats[:, i], slots)
            recon = recon + part / t
            all_slots.append(slots)
        out = {"reconstruction": recon.detach()}
        total = recon
        if self.config.contrastive_weight > 0 and t > 1:
            contrast = self.contrastive_loss(torch.stack(all_slots, dim=1))
            total = total + self.config.contrastive_weight * contrast
            out["contrastive"] = contrast.detach()
        out["loss"] = total
        return out

    @property
    def features_shape(self) -> tuple[int, int]:
        return (self.grid * self.grid, self.backbone.feature_dim)

    def contrastive_loss(self, slots: torch.Tensor) -> torch.Tensor:
        """slots (B, T, K, D): slot k at t should be most similar to slot k at t+1 among
        all slots of the batch at t+1 (cross-entropy over cosine similarities)."""
        z = F.normalize(slots, dim=-1)
        b, t, k, _ = z.shape
        losses = []
        for i in range(t - 1):
            a, c = z[:, i].reshape(b * k, -1), z[:, i + 1].reshape(b * k, -1)
            logits = a @ c.T / self.config.contrastive_temperature
            losses.append(F.cross_entropy(logits, torch.arange(b * k, device=z.device)))
        return torch.stack(losses).mean()
