"""Object Interaction (OCRL ``push-N3C4S1S1``): push the blue square onto the goal patch.

Rows of the scene: the three movable squares (the target, index 0, then two non-blue
distractors), the goal patch (a copy of the target fixed in the bottom-left corner),
then the agent. The agent pushes every movable object it would overlap by its own
displacement, unless that object is at a wall or would then overlap another movable
object (no chain pushing); a blocked push stops the agent too.
"""

from __future__ import annotations

import numpy as np

from comet.envs.shapes2d import AGENT_BOUNDS, MOVES, SCALE, Shapes2DEnv
from comet.envs.sprites import COLOURS, SHAPES

NUM_MOVABLE = 3
GOAL_POSITION = (0.075, 0.075)
MOVABLE_RANGE = (0.225, 0.775)
DISTRACTOR_COLOURS = [COLOURS.index(c) for c in ("green", "yellow", "red")]
# Overlap tests carry OCRL's 1e-6 slack, so that touching (distance exactly 0.15) is not overlap.
OVERLAP_SLACK = 1e-6
RADIUS = SCALE / 2
OBJECT_BOUNDS = (RADIUS, 1 - RADIUS)


class ObjectInteractionEnv(Shapes2DEnv):
    def __init__(self, agent_start: tuple[float, float] = (0.5, 0.5), **kwargs):
        """``agent_start`` (0.5, 0.5) is OCRL's hard mode; (0.75, 0.75) its normal mode."""
        super().__init__(**kwargs)
        self.agent_start = tuple(float(v) for v in agent_start)

    @property
    def num_static(self) -> int:
        return 0  # the squares move, so nothing is cached as background

    @property
    def goal(self) -> int:
        return NUM_MOVABLE

    def _sample_scene(self) -> None:
        rng = self.np_random
        colour = [COLOURS.index("blue")]
        colour += [DISTRACTOR_COLOURS[rng.integers(len(DISTRACTOR_COLOURS))]
                   for _ in range(NUM_MOVABLE - 1)]
        colour.append(COLOURS.index("blue"))  # the goal patch looks exactly like the target
        shape = [SHAPES.index("square")] * (NUM_MOVABLE + 1)
        positions = self._place_objects(NUM_MOVABLE, *MOVABLE_RANGE)
        self._set_scene(colour, shape, np.vstack([positions, GOAL_POSITION]), target=0)

    def _overlaps(self, i: int, point: np.ndarray) -> bool:
        return np.hypot(*(self.pos[i] - point)) + OVERLAP_SLACK < 2 * RADIUS

    def _push(self, i: int, axis: int, delta: float) -> float:
        """Try to move movable object i by delta along axis; return how far it moved."""
        old = self.pos[i, axis]
        at_wall = old >= OBJECT_BOUNDS[1] if delta > 0 else old <= OBJECT_BOUNDS[0]
        if at_wall:
            return 0.0
        self.pos[i, axis] = old + delta
        if any(self._overlaps(j, self.pos[i]) for j in range(NUM_MOVABLE) if j != i):
            self.pos[i, axis] = old
            return 0.0
        self.pos[i, axis] = np.clip(self.pos[i, axis], *OBJECT_BOUNDS)
        return self.pos[i, axis] - old

    def _move(self, action: int) -> tuple[float, bool, bool]:
        agent = self.pos[-1]
        axis = int(np.flatnonzero(MOVES[action])[0])
        proposed = agent.copy()
        proposed[axis] = np.clip(agent[axis] + MOVES[action, axis], *AGENT_BOUNDS)
        delta = proposed[axis] - agent[axis]
        moved = [delta]
        for i in range(NUM_MOVABLE):
            if self._overlaps(i, proposed):
                moved.append(self._push(i, axis, delta))
        # The agent advances only as far as the least-moved object it pushed.
        agent[axis] += min(moved) if delta > 0 else max(moved)
        on_goal = self._first_contact(range(NUM_MOVABLE), self.pos[self.goal],
                                      2 * RADIUS - OVERLAP_SLACK)
        if on_goal < 0:
            return 0.0, False, False
        success = on_goal == self.target
        return float(success), True, success
