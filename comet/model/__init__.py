"""The COMET world model, its object-causal policy/value heads and value supports."""

from comet.model.config import WorldModelConfig
from comet.model.transformer import Context
from comet.model.world_model import Dynamics, Prediction, SequenceOutput, WorldModel

__all__ = ["Context", "Dynamics", "Prediction", "SequenceOutput", "WorldModel", "WorldModelConfig"]
