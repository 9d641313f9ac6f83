"""Object Comparison and Property Comparison (OCRL odd-one-out ``N4C2S2S1``): touch the
one object whose value of some property no other object has."""

from __future__ import annotations

import numpy as np

from comet.envs.shapes2d import SCALE, WALL_MARGIN, ContactTask
from comet.envs.sprites import COLOURS, SHAPES

NUM_OBJECTS = 4
# Property columns and the values each may take (scale has a single value, 0.15).
PROPERTY_VALUES = (
    [COLOURS.index("blue"), COLOURS.index("green")],
    [SHAPES.index("square"), SHAPES.index("triangle")],
)


def fill_at_least_twice(rng: np.random.Generator, cells: list[int], values: list[int],
                        column: np.ndarray) -> None:
    """Give each cell a value so that every value used is held by at least two cells:
    repeatedly pick a value and hand it to k in [2, remaining] random cells; a lone
    leftover cell takes the last value picked."""
    cells = list(cells)
    value = values[0]
    while cells:
        if len(cells) == 1:
            column[cells.pop()] = value
            break
        value = values[rng.integers(len(values))]
        k = int(rng.integers(2, len(cells) + 1))
        chosen = rng.choice(len(cells), size=k, replace=False)
        for j in sorted(chosen.tolist(), reverse=True):
            column[cells.pop(j)] = value


class OddOneOutEnv(ContactTask):
    """``object_comparison=True``: the three others are identical and the odd object
    differs from them in exactly one property. ``False`` (Property Comparison): the
    other properties vary, yet only the odd object holds a value unique in its column."""

    object_comparison = True

    def _sample_scene(self) -> None:
        rng = self.np_random
        odd = int(rng.integers(NUM_OBJECTS))
        varied = int(rng.integers(len(PROPERTY_VALUES)))
        table = np.zeros((len(PROPERTY_VALUES), NUM_OBJECTS), dtype=np.int64)
        others = [i for i in range(NUM_OBJECTS) if i != odd]
        for p, values in enumerate(PROPERTY_VALUES):
            if p == varied:
                unique = values[rng.integers(len(values))]
                table[p, odd] = unique
                fill_at_least_twice(rng, others, [v for v in values if v != unique], table[p])
            elif self.object_comparison:
                table[p] = values[rng.integers(len(values))]
            else:
                fill_at_least_twice(rng, list(range(NUM_OBJECTS)), values, table[p])
        r = SCALE / 2
        positions = self._place_objects(NUM_OBJECTS, r + WALL_MARGIN, 1 - r - WALL_MARGIN)
        self._set_scene(table[0], table[1], positions, odd)


class ObjectComparisonEnv(OddOneOutEnv):
    object_comparison = True


class PropertyComparisonEnv(OddOneOutEnv):
    object_comparison = False
