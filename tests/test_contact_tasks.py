"""Movement, rendering orientation, contact and episode-end rules of the 2D tasks."""

import numpy as np
import pytest
from conftest import make, place

CONTACT_TASKS = ["ObjectGoal", "ObjectComparison", "PropertyComparison"]
ALL_TASKS = CONTACT_TASKS + ["ObjectInteraction"]
UP, LEFT, DOWN, RIGHT = range(4)


@pytest.mark.parametrize("task", ALL_TASKS)
def test_actions_move_the_agent(task):
    env = make(task)
    place(env, {})
    expected = {UP: (0, 0.05), LEFT: (-0.05, 0), DOWN: (0, -0.05), RIGHT: (0.05, 0)}
    for action, delta in expected.items():
        before = env.pos[-1].copy()
        env.step(action)
        assert np.allclose(env.pos[-1] - before, delta)


@pytest.mark.parametrize("task", ALL_TASKS)
def test_agent_is_clipped_to_the_arena(task):
    env = make(task)
    place(env, {})
    for action, axis, bound in [(RIGHT, 0, 0.925), (UP, 1, 0.925), (LEFT, 0, 0.075),
                                (DOWN, 1, 0.075)]:
        for _ in range(20):
            env.step(action)
        assert env.pos[-1, axis] == pytest.approx(bound)
    assert env.steps == 80


@pytest.mark.parametrize("task", ALL_TASKS)
@pytest.mark.parametrize("xy", [(0.2, 0.8), (0.8, 0.3), (0.5, 0.5)])
def test_agent_drawn_where_its_coordinates_say_with_y_up(task, xy):
    env = make(task)
    place(env, {})
    env.pos[-1] = xy
    obs = env._observation()
    red = (obs[..., 0] > 128) & (obs[..., 1] < 64) & (obs[..., 2] < 64)
    rows, cols = np.nonzero(red)
    assert red.sum() > 40
    assert cols.mean() == pytest.approx(xy[0] * 64 - 0.5, abs=0.5)
    assert rows.mean() == pytest.approx((1 - xy[1]) * 64 - 0.5, abs=0.5)


@pytest.mark.parametrize("task", CONTACT_TASKS)
def test_objects_drawn_in_their_colour_at_their_position(task):
    env = make(task)
    obs = env._observation()
    rgb = {0: (0, 0, 255), 1: (0, 128, 0), 2: (255, 255, 0), 3: (255, 0, 0)}
    for i in range(len(env.pos) - 1):
        x, y = env.pos[i]
        pixel = obs[int((1 - y) * 64), int(x * 64)]
        assert tuple(pixel) == rgb[env.colour[i]]


@pytest.mark.parametrize("task", CONTACT_TASKS)
@pytest.mark.parametrize("distance,touches", [(0.149, True), (0.151, False)])
def test_contact_radius(task, distance, touches):
    env = make(task)
    target = env.target
    # after moving right the agent is at (0.55, 0.5); the target sits `distance` above it
    place(env, {target: (0.55, 0.5 + distance)})
    _, reward, terminated, truncated, info = env.step(RIGHT)
    assert terminated is touches and truncated is False
    assert reward == (1.0 if touches else 0.0)
    assert info["is_success"] is touches


@pytest.mark.parametrize("task", CONTACT_TASKS)
def test_distractor_contact_ends_with_no_reward(task):
    env = make(task)
    other = (env.target + 1) % 4
    place(env, {other: (0.5, 0.62)})
    _, reward, terminated, _, info = env.step(UP)
    assert terminated and reward == 0.0 and not info["is_success"]


@pytest.mark.parametrize("task", CONTACT_TASKS)
@pytest.mark.parametrize("target_is_first", [True, False])
def test_first_object_in_index_order_decides(task, target_is_first):
    env = make(task)
    lo, hi = 1, 2
    env.target = lo if target_is_first else hi
    # both within contact range after moving up; the higher index is even the closer one
    place(env, {lo: (0.43, 0.62), hi: (0.5, 0.6)})
    _, reward, terminated, _, info = env.step(UP)
    assert terminated
    assert reward == float(target_is_first) and info["is_success"] is target_is_first


@pytest.mark.parametrize("task", ALL_TASKS)
def test_truncated_at_step_100_not_terminated(task):
    env = make(task)
    place(env, {})
    for t in range(1, 101):
        _, reward, terminated, truncated, info = env.step(UP if t % 2 else DOWN)
        assert reward == 0.0 and not terminated and not info["is_success"]
        assert truncated is (t == 100)


@pytest.mark.parametrize("task", CONTACT_TASKS)
def test_contact_on_the_last_step_terminates_with_reward(task):
    env = make(task)
    place(env, {env.target: (0.5, 0.62)})
    for _ in range(99):
        env.step(DOWN if env.pos[-1, 1] > 0.3 else LEFT)
        env.pos[-1] = (0.5, 0.5)  # stand still without touching
    _, reward, terminated, truncated, _ = env.step(UP)
    assert env.steps == 100 and terminated and not truncated and reward == 1.0


def test_stepping_checks_the_action():
    env = make("ObjectGoal")
    with pytest.raises(ValueError, match="invalid action"):
        env.step(4)
