"""RandomObjs (OCRL ``random-N5C4S4S2``): single-frame scenes for slot-extractor pretraining.

Five objects of any colour, shape (square, triangle, star_4, circle) and scale
(0.15 or 0.22), overlapping allowed as long as centres are 0.15 apart; no agent.
Every episode is one frame long: ``step`` terminates, so a random-policy collection
yields one fresh scene per step. Segmentation masks are on by default.
"""

from __future__ import annotations

import numpy as np

from comet.envs.shapes2d import WALL_MARGIN, Shapes2DEnv
from comet.envs.sprites import COLOURS, SHAPES

NUM_OBJECTS = 5
SCALES = (0.15, 0.22)
MIN_CENTRE_DISTANCE = 0.15


class RandomObjsEnv(Shapes2DEnv):
    has_agent = False

    def __init__(self, masks: bool = True, **kwargs):
        super().__init__(masks=masks, **kwargs)

    def _sample_scene(self) -> None:
        rng = self.np_random
        self.colour = rng.integers(len(COLOURS), size=NUM_OBJECTS)
        self.shape = rng.integers(len(SHAPES), size=NUM_OBJECTS)
        self.scale = np.asarray(SCALES)[rng.integers(len(SCALES), size=NUM_OBJECTS)]
        low = self.scale / 2 + WALL_MARGIN
        self.pos = self._place(np.zeros(NUM_OBJECTS), low, 1 - low, MIN_CENTRE_DISTANCE, None)
        self.target = -1

    def _move(self, action: int) -> tuple[float, bool, bool]:
        return 0.0, True, False
