"""COMET: object-centric model-based RL with Monte Carlo Tree Search."""

__version__ = "0.1.0"
