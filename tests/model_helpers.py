"""Small world models for tests."""

import torch

from comet.model import WorldModel, WorldModelConfig


def small_config(**overrides):
    base = dict(num_slots=3, slot_dim=12, embed_dim=32, num_heads=4, decision_heads=4,
                dropout=0.0, max_blocks=16, value_support_size=21, reward_support_size=21)
    base.update(overrides)
    return WorldModelConfig(**base)


def randomise(model):
    """Make the zero-initialised last layers random, so every output depends on its
    inputs (zero heads would let tests of the outputs pass trivially)."""
    with torch.no_grad():
        for p in model.parameters():
            if not p.any():
                p.normal_(0, 0.3)
    return model.eval()


def random_model(**overrides):
    return randomise(WorldModel(small_config(**overrides)))
