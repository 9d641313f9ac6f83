import gymnasium as gym
import numpy as np
import pytest
import torch

import comet.envs  # noqa: F401  (registers the tasks)

# one torch thread, as runs use: with torch's default of one per core, a test beside any
# other busy process slowed 50x or more on a 2-core machine (spinning OpenMP threads)
torch.set_num_threads(1)

FAR = 5.0  # off the arena: a parked object is neither drawn nor touched


def make(task: str, **kwargs):
    """A task's raw env (no gymnasium wrappers), reset with seed 0."""
    env = gym.make(f"comet/{task}-v0", **kwargs).unwrapped
    env.reset(seed=0)
    return env


def place(env, positions: dict[int, tuple[float, float]], park_others: bool = True):
    """Move scene rows to given positions (others parked off the arena) and redraw."""
    for i in range(len(env.pos) - 1):
        if park_others and i not in positions:
            env.pos[i] = (FAR + i, FAR)  # apart from each other too
    for i, p in positions.items():
        env.pos[i] = p
    env._background = None


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
