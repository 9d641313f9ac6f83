"""Common engine of the four 2D shape tasks (SPEC §2.1, after the OCRL benchmark).

A scene is a table of sprites (colour, shape, scale, x, y) in drawing order; the agent,
when there is one, is the last row and is drawn on top. Subclasses say how a scene is
sampled and what a step does; this class owns rendering, the object table, seeding
through gymnasium's ``np_random``, and the 100-step time limit.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np

from comet.envs import sprites
from comet.envs.sprites import COLOURS, SHAPES

SCALE = 0.15
AGENT_START = (0.5, 0.5)
AGENT = (COLOURS.index("red"), SHAPES.index("circle"), SCALE)
STEP_SIZE = 0.05
# Action -> (dx, dy): 0 up, 1 left, 2 down, 3 right (y points up).
MOVES = np.array([(0.0, STEP_SIZE), (-STEP_SIZE, 0.0), (0.0, -STEP_SIZE), (STEP_SIZE, 0.0)])
AGENT_BOUNDS = (0.075, 0.925)
CONTACT_DISTANCE = 0.15
WALL_MARGIN = 0.08
OBJECT_GAP = 0.08
MAX_STEPS = 100
MAX_PLACEMENT_TRIES = 10_000


class Shapes2DEnv(gym.Env, ABC):
    """Base class. ``render_size`` sets the image side (default 64); ``masks=True`` adds
    ``info["masks"]``, binary (N+1, H, W) segmentation masks with background first and
    then one per row of ``info["objects"]``."""

    # object_categories: how many ids the table's colour and shape columns take (what
    # oracle slots one-hot); an env of other objects declares its own
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10,
                "object_categories": {"colour": len(COLOURS), "shape": len(SHAPES)}}
    has_agent = True
    agent_start = AGENT_START

    def __init__(
        self,
        render_size: int = 64,
        masks: bool = False,
        max_steps: int = MAX_STEPS,
        render_mode: str | None = "rgb_array",
    ):
        if not isinstance(render_size, (int, np.integer)) or render_size < 16:
            raise ValueError(f"render_size must be an integer >= 16, got {render_size!r}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_size = int(render_size)
        self.return_masks = bool(masks)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0, 255, (self.render_size,) * 2 + (3,), np.uint8)
        self.action_space = gym.spaces.Discrete(4)
        # Scene state: integer attributes and float positions, one row per sprite.
        self.colour = np.zeros(0, dtype=np.int64)
        self.shape = np.zeros(0, dtype=np.int64)
        self.scale = np.zeros(0)
        self.pos = np.zeros((0, 2))
        self.target = -1
        self.steps = 0
        self._background: np.ndarray | None = None  # static sprites, rendered once a scene
        self._masks: tuple[bytes, np.ndarray] | None = None  # (positions, masks) last computed

    # ----- subclass hooks -------------------------------------------------------------
    @abstractmethod
    def _sample_scene(self) -> None:
        """Fill colour, shape, scale, pos (agent last if any) and target."""

    @abstractmethod
    def _move(self, action: int) -> tuple[float, bool, bool]:
        """Apply an action; return (reward, terminated, is_success)."""

    # ----- gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.steps = 0
        self._sample_scene()
        self._background = None
        self._masks = None
        return self._observation(), self._info(False)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r} for {self.action_space}")
        reward, terminated, success = self._move(int(action))
        self.steps += 1
        truncated = not terminated and self.steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, self._info(success)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        return self._observation()

    # ----- scene helpers ---------------------------------------------------------------
    @property
    def num_static(self) -> int:
        """Rows drawn into the cached background: everything but the agent."""
        return len(self.pos) - int(self.has_agent)

    def _place(self, radii: np.ndarray, low: np.ndarray, high: np.ndarray, gap: float,
               avoid, avoid_distance: float = 0.0) -> np.ndarray:
        """Rejection-sample centres one by one, uniform in [low_i, high_i]^2, at least
        r_i + r_j + gap apart and at least ``avoid_distance`` from ``avoid``."""
        centres = np.zeros((len(radii), 2))
        for i in range(len(radii)):
            for _ in range(MAX_PLACEMENT_TRIES):
                c = self.np_random.uniform(low[i], high[i], size=2)
                d = np.hypot(*(centres[:i] - c).T)
                if np.all(d >= radii[:i] + radii[i] + gap) and (
                    avoid is None or np.hypot(*(c - avoid)) >= avoid_distance
                ):
                    centres[i] = c
                    break
            else:
                raise RuntimeError("could not place the objects; the scene is too crowded")
        return centres

    def _place_objects(self, num: int, low: float, high: float) -> np.ndarray:
        """Task placement: margins from the walls, gaps between objects, clear of the agent."""
        radii = np.full(num, SCALE / 2)
        agent_clearance = SCALE / 2 + AGENT_BOUNDS[0] + OBJECT_GAP
        return self._place(radii, np.full(num, low), np.full(num, high), OBJECT_GAP,
                           self.agent_start, agent_clearance)

    def _set_scene(self, colour, shape, positions, target: int) -> None:
        """Store the objects and append the agent at its start position."""
        colour = list(colour) + [AGENT[0]]
        shape = list(shape) + [AGENT[1]]
        self.colour = np.asarray(colour, dtype=np.int64)
        self.shape = np.asarray(shape, dtype=np.int64)
        self.scale = np.full(len(colour), SCALE)
        self.pos = np.vstack([positions, self.agent_start])
        self.target = int(target)

    def _agent_step(self, action: int) -> None:
        self.pos[-1] = np.clip(self.pos[-1] + MOVES[action], *AGENT_BOUNDS)

    def _first_contact(self, candidates: range, point: np.ndarray, distance: float) -> int:
        """Index of the first candidate whose centre is closer than ``distance``, or -1."""
        for i in candidates:
            if np.hypot(*(self.pos[i] - point)) < distance:
                return i
        return -1

    # ----- observation and info ----------------------------------------------------------
    def _sprite(self, i: int):
        return SHAPES[self.shape[i]], self.scale[i], self.pos[i, 0], self.pos[i, 1]

    def _observation(self) -> np.ndarray:
        if self._background is None:
            self._background = np.zeros((self.render_size, self.render_size, 3), np.float32)
            for i in range(self.num_static):
                sprites.draw(self._background, self.colour[i], *self._sprite(i))
        image = self._background.copy()
        for i in range(self.num_static, len(self.pos)):
            sprites.draw(image, self.colour[i], *self._sprite(i))
        return sprites.to_uint8(image)

    def objects(self) -> np.ndarray:
        """The oracle table: one row per sprite (colour idx, shape idx, scale, x, y)."""
        return np.column_stack([self.colour, self.shape, self.scale, self.pos]).astype(np.float32)

    def _info(self, success: bool) -> dict[str, Any]:
        info = {"is_success": bool(success), "objects": self.objects(), "target": self.target}
        if self.return_masks:
            key = self.pos.tobytes()
            if self._masks is None or self._masks[0] != key:
                masks = sprites.segmentation_masks(
                    [self._sprite(i) for i in range(len(self.pos))], self.render_size)
                self._masks = (key, masks)
            info["masks"] = self._masks[1].copy()
        return info


class ContactTask(Shapes2DEnv):
    """Static objects; the episode ends when the agent touches any object, with reward 1
    if that object is the target (Object Goal, Object and Property Comparison)."""

    def _move(self, action: int) -> tuple[float, bool, bool]:
        self._agent_step(action)
        hit = self._first_contact(range(self.num_static), self.pos[-1], CONTACT_DISTANCE)
        if hit < 0:
            return 0.0, False, False
        success = hit == self.target
        return float(success), True, success
