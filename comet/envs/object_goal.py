"""Object Goal (OCRL ``target-N4C4S3S1``, hard, sparse): touch the blue square."""

from __future__ import annotations

from comet.envs.shapes2d import SCALE, WALL_MARGIN, ContactTask
from comet.envs.sprites import COLOURS, SHAPES

NUM_OBJECTS = 4
TARGET = (COLOURS.index("blue"), SHAPES.index("square"))
DISTRACTOR_COLOURS = [COLOURS.index(c) for c in ("blue", "green", "yellow", "red")]
DISTRACTOR_SHAPES = [SHAPES.index(s) for s in ("square", "triangle", "star_4")]


class ObjectGoalEnv(ContactTask):
    """Four objects, one of them (uniform index) the blue square. Distractors take any
    colour and any of square/triangle/star_4 except the target's combination."""

    def _sample_scene(self) -> None:
        rng = self.np_random
        target = int(rng.integers(NUM_OBJECTS))
        colour, shape = [], []
        for i in range(NUM_OBJECTS):
            c, s = TARGET
            while i != target and (c, s) == TARGET:
                c = DISTRACTOR_COLOURS[rng.integers(len(DISTRACTOR_COLOURS))]
                s = DISTRACTOR_SHAPES[rng.integers(len(DISTRACTOR_SHAPES))]
            colour.append(c)
            shape.append(s)
        r = SCALE / 2
        positions = self._place_objects(NUM_OBJECTS, r + WALL_MARGIN, 1 - r - WALL_MARGIN)
        self._set_scene(colour, shape, positions, target)
