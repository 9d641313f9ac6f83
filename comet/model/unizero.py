"""The monolithic UniZero baseline (SPEC §9): an observation encoder producing one
state token per step, then the same world model with one token of each kind per block,
the plain causal mask and MLP decision heads."""

from __future__ import annotations

import gymnasium as gym
import torch
from torch import nn

from comet.model.config import WorldModelConfig
from comet.model.heads import SimNorm
from comet.model.transformer import Context
from comet.model.world_model import Dynamics, Prediction, SequenceOutput, WorldModel


class ImageEncoder(nn.Module):
    """uint8 (..., H, W, 3) images -> (..., E): strided convolutions to 4x4, then linear."""

    def __init__(self, image_size: int, width: int, channels: tuple[int, ...] = (32, 64, 128, 128)):
        super().__init__()
        if image_size % 2 ** len(channels):
            raise ValueError(f"image size {image_size} must be divisible by {2 ** len(channels)}")
        layers, c_in = [], 3
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 4, stride=2, padding=1), nn.GroupNorm(8, c_out),
                       nn.GELU()]
            c_in = c_out
        self.conv = nn.Sequential(*layers)
        side = image_size // 2 ** len(channels)
        self.out = nn.Linear(c_in * side * side, width)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead = obs.shape[:-3]
        x = obs.reshape(-1, *obs.shape[-3:]).permute(0, 3, 1, 2).float() / 255.0
        return self.out(self.conv(x).flatten(1)).reshape(*lead, -1)


class VectorEncoder(nn.Module):
    """Flat (..., N) observations -> (..., E), an MLP as LightZero uses for CartPole."""

    def __init__(self, obs_dim: int, width: int, hidden: int = 128):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.LayerNorm(hidden),
                                 nn.GELU(), nn.Linear(hidden, width))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.float())


def unizero_config(**overrides) -> WorldModelConfig:
    """A WorldModelConfig for the UniZero variant; ``slot_dim`` follows ``embed_dim``."""
    values = dict(num_slots=1, action_fusion=False, object_causal=False,
                  actions_see_past_actions=True, simnorm_groups=8, lightzero_heads=True)
    values.update(overrides)
    values["slot_dim"] = values.get("embed_dim", WorldModelConfig.embed_dim)
    return WorldModelConfig(**values)


class UniZeroModel(nn.Module):
    def __init__(self, config: WorldModelConfig, observation_space: gym.spaces.Box,
                 encoder_channels: tuple[int, ...] = (32, 64, 128, 128)):
        super().__init__()
        if config.num_slots != 1 or config.slot_dim != config.embed_dim:
            raise ValueError("UniZero needs num_slots=1 and slot_dim == embed_dim "
                             "(build the config with unizero_config)")
        shape = observation_space.shape
        if len(shape) == 3 and shape[-1] == 3:
            if shape[0] != shape[1]:
                raise ValueError(f"image observations must be square, got {shape}")
            encoder = ImageEncoder(shape[0], config.embed_dim, tuple(encoder_channels))
        elif len(shape) == 1:
            encoder = VectorEncoder(shape[0], config.embed_dim)
        else:
            raise ValueError(f"UniZero takes (H, W, 3) images or flat vectors, got {shape}")
        self.obs_ndim = len(shape)
        self.encoder = nn.Sequential(encoder, SimNorm(config.simnorm_groups))
        self.world_model = WorldModel(config)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations (..., *obs_shape) -> state tokens (..., 1, E)."""
        return self.encoder(obs).unsqueeze(-2)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor,
                start_block: torch.Tensor | int = 0) -> tuple[SequenceOutput, torch.Tensor]:
        """obs (B, H, *obs_shape) -> (outputs, the encoded states (B, H, 1, E)); the
        next-state target for training is the target network's encoding."""
        states = self.encode(obs)
        return self.world_model(states, actions, start_block), states

    def initial_inference(self, obs: torch.Tensor, actions: torch.Tensor | None = None,
                          lengths: torch.Tensor | None = None
                          ) -> tuple[Prediction, Context, torch.Tensor]:
        """Like WorldModel.initial_inference from observations (B, L, *obs_shape); also
        returns the current state token (B, 1, E) that recurrent_inference starts from."""
        states = self.encode(obs)
        prediction, context = self.world_model.initial_inference(states, actions, lengths)
        return prediction, context, states[:, -1]

    def recurrent_inference(self, context: Context, state: torch.Tensor, action: torch.Tensor
                            ) -> tuple[Dynamics, Prediction, Context]:
        return self.world_model.recurrent_inference(context, state, action)
