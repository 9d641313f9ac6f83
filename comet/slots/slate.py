"""SLATE (Singh et al., 2022) in the OCRL configuration: a CNN encoder with position
embedding feeds Slot Attention; a discrete VAE turns 4x4 patches into tokens; an
autoregressive transformer decoder predicts those tokens from the slots. The RL
representation is the slots; the masks are Slot Attention's attention maps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from comet.config import check_positive
from comet.slots.extractor import SlotExtractor
from comet.slots.slot_attention import SlotAttention


@dataclass
class SlateConfig:
    num_slots: int = 6  # OCRL: 6 for the 2D tasks, 10 for CausalWorld
    slot_dim: int = 192
    image_size: int = 64
    iterations: int = 3
    mlp_hidden: int = 192
    init: str = "gaussian"
    cnn_channels: int = 64
    cnn_stride: int = 1  # OCRL encodes at full resolution; 2 or 4 for CPU-sized runs
    vocab_size: int = 4096
    patch_size: int = 4  # dVAE patches
    dvae_channels: int = 64
    d_model: int = 192
    decoder_layers: int = 4
    decoder_heads: int = 4
    dropout: float = 0.1
    # pretraining (paper's appendix)
    steps: int = 250_000
    batch_size: int = 32
    lr: float = 1e-4  # CNN encoder and Slot Attention
    lr_dvae: float = 3e-4
    lr_decoder: float = 3e-4
    warmup_steps: int = 30_000
    half_life: int = 250_000
    grad_clip: float = 0.05
    tau_start: float = 1.0
    tau_end: float = 0.1
    tau_steps: int = 30_000

    def __post_init__(self):
        check_positive(self, "num_slots", "slot_dim", "image_size", "iterations", "mlp_hidden",
                       "cnn_channels", "vocab_size", "patch_size", "dvae_channels", "d_model",
                       "decoder_layers", "decoder_heads", "steps", "batch_size", "lr",
                       "half_life", "grad_clip")


# Per-layer strides of the 4-layer CNN for each overall downsampling factor.
STRIDES = {1: (1, 1, 1, 1), 2: (2, 1, 1, 1), 4: (2, 2, 1, 1)}


def position_grid(size: int, device=None) -> torch.Tensor:
    """(1, 4, size, size) linear ramps: x, y, 1 - x, 1 - y."""
    ramp = torch.linspace(0.0, 1.0, size, device=device)
    y, x = torch.meshgrid(ramp, ramp, indexing="ij")
    return torch.stack([x, y, 1 - x, 1 - y])[None]


class SlateEncoder(nn.Module):
    def __init__(self, c: SlateConfig):
        super().__init__()
        ch = c.cnn_channels
        if c.cnn_stride not in STRIDES:
            raise ValueError(f"cnn_stride must be one of {sorted(STRIDES)}, got {c.cnn_stride}")
        strides = STRIDES[c.cnn_stride]
        layers, c_in = [], 3
        for i, s in enumerate(strides):
            layers.append(nn.Conv2d(c_in, ch, 5, stride=s, padding=2))
            if i < 3:
                layers.append(nn.ReLU())
            c_in = ch
        self.cnn = nn.Sequential(*layers)
        self.grid = c.image_size // math.prod(strides)
        self.pos = nn.Conv2d(4, ch, 1)
        self.mlp = nn.Sequential(nn.LayerNorm(ch), nn.Linear(ch, ch), nn.ReLU(), nn.Linear(ch, ch))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.cnn(images)
        x = x + self.pos(position_grid(self.grid, x.device))
        return self.mlp(x.flatten(2).transpose(1, 2))


class DiscreteVAE(nn.Module):
    def __init__(self, c: SlateConfig):
        super().__init__()
        ch, v, p = c.dvae_channels, c.vocab_size, c.patch_size
        self.encoder = nn.Sequential(nn.Conv2d(3, ch, p, stride=p), nn.ReLU(),
                                     nn.Conv2d(ch, ch, 1), nn.ReLU(), nn.Conv2d(ch, v, 1))
        self.decoder = nn.Sequential(nn.Conv2d(v, ch, 1), nn.ReLU(),
                                     nn.Conv2d(ch, ch, 3, padding=1), nn.ReLU(),
                                     nn.Conv2d(ch, 3 * p * p, 1), nn.PixelShuffle(p))

    def forward(self, images: torch.Tensor, tau: float):
        """-> (reconstruction, token ids (B, h*w))."""
        logits = self.encoder(images)
        soft = F.gumbel_softmax(logits, tau=tau, hard=False, dim=1)
        return self.decoder(soft), logits.argmax(dim=1).flatten(1)


class Slate(SlotExtractor):
    name = "slate"

    def __init__(self, config: SlateConfig, load_weights: bool = True):
        super().__init__()
        self.config = c = config
        if c.image_size % c.patch_size:
            raise ValueError(f"image_size {c.image_size} must be divisible by patch_size")
        self.encoder = SlateEncoder(c)
        self.slot_attention = SlotAttention(c.num_slots, c.slot_dim, c.cnn_channels, c.iterations,
                                            c.mlp_hidden, c.init)
        self.dvae = DiscreteVAE(c)
        tokens = (c.image_size // c.patch_size) ** 2
        self.token_embed = nn.Embedding(c.vocab_size + 1, c.d_model)  # last id: begin token
        self.token_pos = nn.Parameter(torch.randn(1, tokens, c.d_model) * 0.02)
        self.slot_proj = nn.Linear(c.slot_dim, c.d_model)
        layer = nn.TransformerDecoderLayer(c.d_model, c.decoder_heads, 4 * c.d_model, c.dropout,
                                           batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, c.decoder_layers)
        self.head = nn.Linear(c.d_model, c.vocab_size)
        self.register_buffer("causal", nn.Transformer.generate_square_subsequent_mask(tokens),
                             persistent=False)

    def features(self, images):
        return self.encoder(images)

    def slots_from_features(self, features, init_slots):
        slots, attn = self.slot_attention(features, init_slots)
        g = self.encoder.grid
        return slots, attn.view(len(slots), -1, g, g)

    def param_groups(self) -> list[dict]:
        c = self.config
        dvae = list(self.dvae.parameters())
        ids = {id(p) for p in dvae}
        encoder = list(self.encoder.parameters()) + list(self.slot_attention.parameters())
        ids |= {id(p) for p in encoder}
        decoder = [p for p in self.parameters() if id(p) not in ids]
        return [{"params": dvae, "lr_scale": c.lr_dvae / c.lr},
                {"params": encoder, "lr_scale": 1.0},
                {"params": decoder, "lr_scale": c.lr_decoder / c.lr}]

    def tau(self, step: int) -> float:
        c = self.config
        frac = min(step / max(c.tau_steps, 1), 1.0)
        return c.tau_end + 0.5 * (c.tau_start - c.tau_end) * (1 + math.cos(math.pi * frac))

    def loss(self, batch, step):
        recon, tokens = self.dvae(batch, self.tau(step))
        dvae_mse = F.mse_loss(recon, batch)
        slots, _ = self.slots_from_images(batch, None)
        begin = torch.full_like(tokens[:, :1], self.config.vocab_size)
        inputs = self.token_embed(torch.cat([begin, tokens[:, :-1]], dim=1)) + self.token_pos
        out = self.decoder(inputs, self.slot_proj(slots), tgt_mask=self.causal, tgt_is_causal=True)
        cross_entropy = F.cross_entropy(self.head(out).transpose(1, 2), tokens)
        return {"loss": dvae_mse + cross_entropy, "dvae_mse": dvae_mse.detach(),
                "cross_entropy": cross_entropy.detach()}
