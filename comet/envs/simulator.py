"""What the wrapped robotics simulators' tasks share (Block Lifting, Cube Pushing): the
argument checks, an RGB observation of ``render_size`` square, the newest frame as
``render()``, and a ``close()`` that shuts the simulator (``self.sim_env``) once."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class SimulatorEnv(gym.Env):
    sim_env = None

    def __init__(self, render_size: int, masks: bool, max_steps: int,
                 render_mode: str | None):
        if not isinstance(render_size, (int, np.integer)) or render_size < 16:
            raise ValueError(f"render_size must be an integer >= 16, got {render_size!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.render_size, self.return_masks = int(render_size), bool(masks)
        self.max_steps, self.render_mode = int(max_steps), render_mode
        self.observation_space = gym.spaces.Box(0, 255, (self.render_size,) * 2 + (3,), np.uint8)
        self.steps = 0
        self._last = None

    def render(self):
        return self._last[0] if self._last is not None else None

    def close(self) -> None:
        if self.sim_env is not None:  # gymnasium allows closing twice
            self.sim_env.close()
            self.sim_env = None
