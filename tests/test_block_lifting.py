"""Block Lifting (Robosuite Lift) against the simulator's own state: the lift test above
and below its threshold, the horizon, the reward against Robosuite's staged reward
computed from the poses, the oracle table against Robosuite's own observations, masks
against the camera's projection of the table, and refused arguments (seeding and the global RNG:
test_api.py, for every task)."""

import math

import numpy as np
import pytest

pytest.importorskip("robosuite")

from comet.envs import make_env  # noqa: E402
from comet.envs.block_lifting import LIFT_MARGIN, MAX_STEPS  # noqa: E402

STILL = np.zeros(4, np.float32)  # no displacement, gripper command 0


@pytest.fixture(scope="module")
def env():
    env = make_env("BlockLifting", masks=True).unwrapped
    yield env
    env.close()


def place_cube(env, z):
    """Put the cube's free joint at the table's centre at height z, at rest."""
    sim = env.sim_env.sim
    joint = env.sim_env.cube.joints[0]
    sim.data.set_joint_qpos(joint, np.array([0, 0, z, 1, 0, 0, 0]))
    sim.data.set_joint_qvel(joint, np.zeros(6))
    sim.forward()


@pytest.mark.parametrize("above, lifted", [(0.10, True), (0.02, False)])
def test_a_cube_counts_as_lifted_only_above_the_threshold(env, above, lifted):
    env.reset(seed=0)
    table = env.sim_env.model.mujoco_arena.table_offset[2]
    place_cube(env, table + above)
    assert env.lifted() == (env.cube_centre()[2] > table + LIFT_MARGIN) == lifted
    # one 50 ms step of free fall (1.2 cm) leaves a cube 10 cm up above the threshold
    _, reward, terminated, truncated, info = env.step(STILL)
    assert info["is_success"] == lifted and not terminated and not truncated
    if lifted:  # Robosuite's staged reward: lifting pays the most, 2.25 of 2.25
        assert reward == pytest.approx(1.0)


def test_an_episode_runs_to_the_horizon_without_an_early_end(env):
    env.reset(seed=1)
    for t in range(1, MAX_STEPS + 1):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated and truncated == (t == MAX_STEPS)


def test_the_reward_is_robosuites_reach_term_while_the_cube_rests(env):
    env.reset(seed=2)
    for _ in range(3):
        _, reward, _, _, info = env.step(np.array([0.5, -0.3, -0.4, -1.0]))
        cube, grip = info["objects"][0, 3:], info["objects"][1, 3:]
        assert not info["is_success"]
        expected = (1 - math.tanh(10 * np.linalg.norm(grip - cube))) / 2.25
        assert reward == pytest.approx(expected, rel=1e-5)


def test_the_oracle_table_is_robosuites_own_observation(env):
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.array([0.2, 0.1, -0.3, 1.0]))
    own = env.sim_env._get_observations()
    table = info["objects"]
    assert np.allclose(table[0, 3:], own["cube_pos"], atol=1e-6)
    assert np.allclose(table[1, 3:], own["robot0_eef_pos"], atol=1e-6)
    fingers = own["robot0_gripper_qpos"]
    assert table[1, 2] == pytest.approx(fingers[0] - fingers[1], abs=1e-6)
    assert table[0, 2] == pytest.approx(2 * np.mean(env.sim_env.cube.size))
    assert 0.04 <= table[0, 2] <= 0.044 and list(table[:, 0]) == [0, 1]


def test_masks_partition_the_frame_and_hold_the_projected_objects(env):
    from robosuite.utils.camera_utils import (
        get_camera_transform_matrix,
        project_points_from_world_to_camera,
    )

    env.reset(seed=4)
    for _ in range(4):
        _, _, _, _, info = env.step(np.array([0.3, 0.2, -0.5, 0.0]))
    masks, table = info["masks"], info["objects"]
    assert masks.shape == (3, 64, 64) and (masks.sum(0) == 1).all()
    size = env.render_size
    camera = get_camera_transform_matrix(env.sim_env.sim, "agentview", size, size)
    rows_cols = project_points_from_world_to_camera(table[:, 3:], camera, size, size)
    cube, grip = rows_cols
    assert masks[1][tuple(cube)]
    # the grip site lies between the fingers: inside the gripper pixels' bounding box
    gripper = np.argwhere(masks[2])
    assert (gripper.min(0) - 1 <= grip).all() and (grip <= gripper.max(0) + 1).all()


def test_bad_arguments_and_actions_are_refused_with_a_message(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="4 finite"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="4 finite"):
        env.step(np.array([0, np.nan, 0, 0]))
    with pytest.raises(ValueError, match="render_size"):
        make_env("BlockLifting", render_size=8)
    with pytest.raises(ValueError, match="max_steps"):
        make_env("BlockLifting", max_steps=0)
