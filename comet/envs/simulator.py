"""What the wrapped simulators' tasks share (Object Reaching, Block Lifting, Cube
Pushing): the argument checks, an RGB observation of ``render_size`` square, the newest
frame as ``render()``, a ``close()`` that shuts the simulator (``self.sim_env``) once,
and ``pixels=False``: no camera in the steps, the oracle object table as the
observation (all that oracle slots read; rendering is most of a simulator's step), and
``render()`` rendering the camera on demand."""

from __future__ import annotations

import abc

import gymnasium as gym
import numpy as np


class SimulatorEnv(gym.Env, abc.ABC):
    sim_env = None

    def __init__(self, render_size: int, masks: bool, max_steps: int,
                 render_mode: str | None, pixels: bool, table_rows: int):
        if not isinstance(render_size, (int, np.integer)) or render_size < 16:
            raise ValueError(f"render_size must be an integer >= 16, got {render_size!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        if masks and not pixels:
            raise ValueError("masks come from the camera's segmentation: pixels=False "
                             "renders none")
        self.render_size, self.return_masks = int(render_size), bool(masks)
        self.max_steps, self.render_mode, self.pixels = int(max_steps), render_mode, bool(pixels)
        self.observation_space = (
            gym.spaces.Box(0, 255, (self.render_size,) * 2 + (3,), np.uint8) if self.pixels
            else gym.spaces.Box(-np.inf, np.inf, (table_rows, 6), np.float32))
        self.steps = 0
        self._last = None

    def render(self):
        if self._last is None:
            return None
        return self._last[0] if self.pixels else self._frame()

    @abc.abstractmethod
    def _frame(self) -> np.ndarray:
        """The camera's picture of the current state, (H, W, 3) uint8 (each task's own
        camera call; a task without one cannot be built)."""

    def close(self) -> None:
        if self.sim_env is not None:  # gymnasium allows closing twice
            self.sim_env.close()
            self.sim_env = None
