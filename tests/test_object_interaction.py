"""The push rules of Object Interaction."""

import numpy as np
import pytest
from conftest import make, place

UP, LEFT, DOWN, RIGHT = range(4)
GOAL = 3


def push_env(rows):
    env = make("ObjectInteraction")
    place(env, rows)
    env.pos[GOAL] = (0.075, 0.075)
    return env


def test_scene_layout():
    env = make("ObjectInteraction")
    objects = env.objects()
    assert objects.shape == (5, 5)
    assert env.target == 0
    assert objects[0, 0] == 0 and (objects[:4, 1] == 0).all()  # blue target, all squares
    assert (objects[1:3, 0] != 0).all()  # distractors are not blue
    assert tuple(objects[GOAL, :3]) == tuple(objects[0, :3])  # goal looks like the target
    assert np.allclose(objects[GOAL, 3:], (0.075, 0.075))
    assert tuple(objects[4, :2]) == (3, 3)  # red circle agent


def test_push_moves_object_and_agent():
    env = push_env({1: (0.64, 0.5)})
    env.step(RIGHT)  # agent at 0.55 overlaps the object (distance 0.09 < 0.15)
    assert np.allclose(env.pos[1], (0.69, 0.5))
    assert np.allclose(env.pos[-1], (0.55, 0.5))


def test_touching_is_not_overlap():
    env = push_env({1: (0.70, 0.5)})  # after the move the distance is exactly 0.15
    env.step(RIGHT)
    assert np.allclose(env.pos[1], (0.70, 0.5))
    assert np.allclose(env.pos[-1], (0.55, 0.5))


def test_push_blocked_at_wall_stops_the_agent():
    env = push_env({1: (0.925, 0.5)})
    env.pos[-1] = (0.80, 0.5)
    env.step(RIGHT)
    assert np.allclose(env.pos[1], (0.925, 0.5))
    assert np.allclose(env.pos[-1], (0.80, 0.5))


def test_push_clipped_at_wall_moves_both_partially():
    env = push_env({1: (0.90, 0.5)})
    env.pos[-1] = (0.78, 0.5)
    env.step(RIGHT)
    assert env.pos[1, 0] == pytest.approx(0.925)
    assert env.pos[-1, 0] == pytest.approx(0.78 + 0.025)


def test_no_chain_pushing():
    env = push_env({1: (0.64, 0.5), 2: (0.80, 0.5)})  # 1 would end 0.11 from 2
    env.step(RIGHT)
    assert np.allclose(env.pos[1], (0.64, 0.5))
    assert np.allclose(env.pos[2], (0.80, 0.5))
    assert np.allclose(env.pos[-1], (0.5, 0.5))


def test_pushing_into_free_space_beside_another_object_is_fine():
    env = push_env({1: (0.64, 0.5), 2: (0.64, 0.70)})  # 2 is 0.2 away, out of the way
    env.step(RIGHT)
    assert np.allclose(env.pos[1], (0.69, 0.5))
    assert np.allclose(env.pos[2], (0.64, 0.70))


@pytest.mark.parametrize("pushed,reward", [(0, 1.0), (1, 0.0)])
def test_object_on_goal_ends_episode(pushed, reward):
    # the object is pushed left from x=0.25 to 0.20: 0.125 + 1e-6 from the goal
    env = push_env({pushed: (0.25, 0.075)})
    env.pos[-1] = (0.40, 0.075)
    _, r, terminated, truncated, info = env.step(LEFT)
    assert np.allclose(env.pos[pushed], (0.20, 0.075))
    assert terminated and not truncated
    assert r == reward and info["is_success"] is (reward == 1.0)


def test_agent_over_goal_does_nothing():
    env = push_env({})
    env.pos[-1] = (0.125, 0.125)
    _, r, terminated, _, _ = env.step(LEFT)
    assert not terminated and r == 0.0
    assert np.allclose(env.pos[-1], (0.075, 0.125))


@pytest.mark.parametrize("target,reward", [(0, 1.0), (1, 0.0)])
def test_first_movable_on_goal_decides(target, reward):
    env = push_env({0: (0.20, 0.075), 1: (0.075, 0.20)})  # both 0.125 from the goal
    env.target = target
    _, r, terminated, _, _ = env.step(UP)  # the agent moves freely; the check follows
    assert terminated and r == reward


def test_objects_start_in_their_range_and_apart():
    env = make("ObjectInteraction")
    for seed in range(200):
        env.reset(seed=seed)
        movable = env.pos[:3]
        assert ((movable >= 0.225) & (movable <= 0.775)).all()
        d = np.linalg.norm(movable[:, None] - movable[None], axis=-1)[np.triu_indices(3, 1)]
        assert (d >= 0.15 + 0.08 - 1e-12).all()
        assert (np.linalg.norm(movable - (0.5, 0.5), axis=1) >= 0.23 - 1e-12).all()
