"""A plain Vision Transformer whose parameter names follow timm's, so DINO and DINOv2
checkpoints in timm layout load into it from a local file; with timm installed, a hub
name works too. The backbone is frozen inside the extractors; it returns patch features.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from comet.errors import CometError


@dataclass(frozen=True)
class ViTConfig:
    image_size: int = 224
    patch_size: int = 16
    dim: int = 384
    depth: int = 12
    heads: int = 6
    layer_scale: bool = False  # DINOv2 scales each residual branch by a learned vector
    mlp_ratio: float = 4.0

    def to_dict(self) -> dict:
        return asdict(self)


# timm names of the backbones the paper uses, and their shapes.
PRESETS = {
    "vit_small_patch16_224.dino": ViTConfig(224, 16, 384, 12, 6),
    "vit_small_patch8_224.dino": ViTConfig(224, 8, 384, 12, 6),
    "vit_base_patch16_224.dino": ViTConfig(224, 16, 768, 12, 12),
    "vit_base_patch8_224.dino": ViTConfig(224, 8, 768, 12, 12),
    "vit_small_patch14_dinov2.lvd142m": ViTConfig(518, 14, 384, 12, 6, layer_scale=True),
    "vit_base_patch14_dinov2.lvd142m": ViTConfig(518, 14, 768, 12, 12, layer_scale=True),
}


class LayerScale(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), 1e-5))

    def forward(self, x):
        return x * self.gamma


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        return self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, config: ViTConfig):
        super().__init__()
        d = config.dim
        self.norm1 = nn.LayerNorm(d, eps=1e-6)
        self.attn = Attention(d, config.heads)
        self.ls1 = LayerScale(d) if config.layer_scale else nn.Identity()
        self.norm2 = nn.LayerNorm(d, eps=1e-6)
        self.mlp = Mlp(d, int(d * config.mlp_ratio))
        self.ls2 = LayerScale(d) if config.layer_scale else nn.Identity()

    def forward(self, x):
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class PatchEmbed(nn.Module):
    def __init__(self, config: ViTConfig):
        super().__init__()
        self.proj = nn.Conv2d(3, config.dim, config.patch_size, stride=config.patch_size)

    def forward(self, x):
        return self.proj(x).flatten(2).transpose(1, 2)


IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class ViT(nn.Module):
    """Images (B, 3, H, W) in [0, 1] -> patch features (B, N, dim) of the last block
    (after the final norm). Position embeddings are interpolated to other image sizes."""

    has_position = True  # its features carry position (see PatchPixels)

    def __init__(self, config: ViTConfig):
        super().__init__()
        self.config = config
        grid = config.image_size // config.patch_size
        self.patch_embed = PatchEmbed(config)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, config.dim))
        self.pos_embed = nn.Parameter(torch.randn(1, grid * grid + 1, config.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(config) for _ in range(config.depth))
        self.norm = nn.LayerNorm(config.dim, eps=1e-6)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def feature_dim(self) -> int:
        return self.config.dim

    def _pos_embed(self, grid: int) -> torch.Tensor:
        cls, patches = self.pos_embed[:, :1], self.pos_embed[:, 1:]
        old = int(round(patches.shape[1] ** 0.5))
        if old != grid:
            patches = patches.reshape(1, old, old, -1).permute(0, 3, 1, 2)
            patches = F.interpolate(patches, size=(grid, grid), mode="bicubic", align_corners=False)
            patches = patches.permute(0, 2, 3, 1).reshape(1, grid * grid, -1)
        return torch.cat([cls, patches], dim=1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        p = self.config.patch_size
        if images.shape[-1] % p or images.shape[-2] != images.shape[-1]:
            raise ValueError(f"images must be square with a side divisible by {p}, "
                             f"got {tuple(images.shape)}")
        x = self.patch_embed((images - self.mean) / self.std)
        x = torch.cat([self.cls_token.expand(len(x), -1, -1), x], dim=1)
        x = x + self._pos_embed(images.shape[-1] // p)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 1:]


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Tensors from a .safetensors file or a torch checkpoint (loaded with
    weights_only=True: no arbitrary objects are unpickled)."""
    path = Path(path)
    if not path.is_file():
        raise CometError(f"backbone checkpoint {path} does not exist")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # corrupt or foreign files raise many kinds of errors
        raise CometError(f"could not read backbone checkpoint {path}: {e}") from e
    for key in ("model", "state_dict", "teacher"):  # common wrappers
        if isinstance(state, dict) and key in state and isinstance(state[key], dict):
            state = state[key]
    if not isinstance(state, dict):
        raise CometError(f"{path} does not hold a state dict")
    return {k.removeprefix("module.").removeprefix("backbone."): v for k, v in state.items()}


def load_vit(name: str, weights: str | Path | None = None, config: ViTConfig | None = None) -> ViT:
    """A ViT by preset name (timm spelling) with weights from a local ``weights`` file;
    without a file, timm (if installed) fetches the named weights from its hub.
    ``config`` overrides the preset (for other or small architectures)."""
    if config is None:
        if name not in PRESETS:
            raise CometError(f"unknown ViT {name!r}: pass a config, or one of {sorted(PRESETS)}")
        config = PRESETS[name]
    model = ViT(config)
    if weights is not None:
        state = read_state_dict(weights)
    else:
        try:
            import timm
        except ImportError as e:
            raise CometError(f"no local weights given for {name!r} and timm is not installed "
                             "to fetch them: pass a checkpoint file") from e
        state = timm.create_model(name, pretrained=True, num_classes=0).state_dict()
    try:
        # timm models may carry extras we do not use (heads, register tokens): not strict
        missing, _ = model.load_state_dict(state, strict=False)
    except RuntimeError as e:  # shape mismatches
        raise CometError(f"ViT weights do not fit {name!r}: {e}") from e
    if missing:
        raise CometError(f"ViT weights do not match {name!r}: missing {sorted(missing)[:5]}"
                         f"{'...' if len(missing) > 5 else ''}")
    return model
