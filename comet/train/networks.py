"""The trained networks of each algorithm behind one face: ``encode(states)`` gives the
world model's state tokens (B, ..., K, D); ``world_model`` is a WorldModel."""

from __future__ import annotations

import gymnasium as gym
import torch
from torch import nn

from comet.model import WorldModel, WorldModelConfig
from comet.model.unizero import UniZeroModel, unizero_config
from comet.train.config import ModelConfig


class CometNet(nn.Module):
    """COMET: the states are slots from the frozen extractor, so they are the tokens."""

    def __init__(self, config: WorldModelConfig):
        super().__init__()
        self.world_model = WorldModel(config)

    def encode(self, states: torch.Tensor) -> torch.Tensor:
        return states.float()


def action_shape(space: gym.Space) -> tuple[bool, int]:
    """(continuous, number of actions or action dimension)."""
    if isinstance(space, gym.spaces.Discrete):
        return False, int(space.n)
    if isinstance(space, gym.spaces.Box) and len(space.shape) == 1:
        return True, int(space.shape[0])
    raise ValueError(f"unsupported action space {space}")


def build_network(algo: str, m: ModelConfig, observation_space: gym.Space,
                  action_space: gym.Space, num_slots: int, slot_dim: int | None) -> nn.Module:
    """The sizes from ``m``, the rest from the task (its actions) and the slots."""
    continuous, num_actions = action_shape(action_space)
    sizes = dict(embed_dim=m.embed_dim, num_layers=m.num_layers, num_heads=m.num_heads,
                 dropout=m.dropout, max_blocks=m.max_blocks, continuous=continuous,
                 num_actions=num_actions, value_support_size=m.support_size,
                 reward_support_size=m.support_size, decision_layers=m.decision_layers,
                 decision_heads=m.decision_heads)
    if algo == "unizero":
        return UniZeroModel(unizero_config(**sizes), observation_space, m.encoder_channels)
    return CometNet(WorldModelConfig(num_slots=num_slots, slot_dim=slot_dim,
                                     residual_slots=m.residual_slots, **sizes))
