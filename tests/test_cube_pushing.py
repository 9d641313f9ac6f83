"""Cube Pushing (ManiSkill3 PushCube-v1) against the simulator's own state: success with
the cube in the goal and on the table, not outside it or lifted, the horizon, the
reward against ManiSkill's reach term computed from the poses, the oracle table against
ManiSkill's own observation, masks against the camera's projection of the table,
and refused arguments (seeding and the global RNG: test_api.py, for every task)."""

import math

import numpy as np
import pytest

pytest.importorskip("mani_skill")

from comet.envs import make_env  # noqa: E402
from comet.envs.cube_pushing import MAX_STEPS  # noqa: E402

STILL = np.zeros(8, np.float32)  # joints held, gripper command 0


@pytest.fixture(scope="module")
def env():
    env = make_env("CubePushing", masks=True).unwrapped  # make's set-up brings Vulkan
    yield env
    env.close()


def place_cube(env, offset):
    """Put the cube at the goal's centre plus ``offset`` (x, y, z above resting)."""
    import torch
    from mani_skill.utils.structs.pose import Pose

    goal = env.sim_env.goal_region.pose.p[0]
    half = env.sim_env.cube_half_size
    p = torch.tensor([[goal[0] + offset[0], goal[1] + offset[1], half + offset[2]]])
    env.sim_env.obj.set_pose(Pose.create_from_pq(p=p))


@pytest.mark.parametrize("offset, success", [((0.0, 0.0, 0.0), True), ((0.06, 0.05, 0.0), True),
                                             ((0.09, 0.0, 0.1), False),
                                             ((0.11, 0.0, 0.0), False)])
def test_success_is_the_cube_within_the_goal_radius_on_the_table(env, offset, success):
    env.reset(seed=0)
    place_cube(env, offset)
    _, reward, terminated, truncated, info = env.step(STILL)
    cube, goal = info["objects"][0, 3:], info["objects"][1, 3:]
    on_table = cube[2] < env.sim_env.cube_half_size + 5e-3
    assert (np.linalg.norm(cube[:2] - goal[:2]) < 0.1 and on_table) == success
    assert info["is_success"] == terminated == success and not truncated
    if success:
        assert reward == pytest.approx(1.0)  # ManiSkill's 4 of 4 on success


def test_an_episode_without_success_is_truncated_at_the_horizon(env):
    env.reset(seed=1)
    for t in range(1, MAX_STEPS + 1):
        _, _, terminated, truncated, _ = env.step(STILL)
        assert not terminated and truncated == (t == MAX_STEPS)


def test_the_reward_is_maniskills_reach_term_before_the_push_pose_is_reached(env):
    env.reset(seed=2)
    half = env.sim_env.cube_half_size
    for _ in range(3):
        _, reward, _, _, info = env.step(np.full(8, 0.3, np.float32))
        cube, tcp = info["objects"][0, 3:], info["objects"][2, 3:]
        push_pose = cube - np.array([half + 0.005, 0, 0])
        distance = np.linalg.norm(push_pose - tcp)
        assert distance >= 0.01 and not info["is_success"]  # neither stage reached
        assert reward == pytest.approx((1 - math.tanh(5 * distance)) / 4, rel=1e-4)


def test_the_oracle_table_is_maniskills_own_state(env):
    env.reset(seed=3)
    _, _, _, _, info = env.step(np.full(8, -0.2, np.float32))
    own = env.sim_env.get_obs()
    table = info["objects"]
    assert np.allclose(table[2, 3:], own["extra"]["tcp_pose"][0, :3].numpy(), atol=1e-5)
    qpos = own["agent"]["qpos"][0].numpy()
    assert table[2, 2] == pytest.approx(qpos[-2:].sum(), abs=1e-5)
    assert table[0, 2] == pytest.approx(0.04) and table[1, 2] == pytest.approx(0.2)
    # the goal's centre is 0.2 m ahead of where the cube started, on the table
    env.reset(seed=4)
    start = env.object_table()
    assert np.allclose(start[1, 3:5] - start[0, 3:5], [0.2, 0.0], atol=1e-5)
    assert (np.abs(start[0, 3:5]) <= 0.1 + 1e-6).all()


def test_masks_partition_the_frame_and_hold_the_projected_objects(env):
    _, info = env.reset(seed=5)
    masks, table = info["masks"], info["objects"]
    assert masks.shape == (4, 64, 64) and (masks.sum(0) == 1).all()
    camera = env.sim_env.get_obs()["sensor_param"]["base_camera"]
    intrinsic, extrinsic = camera["intrinsic_cv"][0].numpy(), camera["extrinsic_cv"][0].numpy()
    for row, mask in ((0, masks[1]), (1, masks[2])):  # the cube and the goal's centre
        u, v, w = intrinsic @ extrinsic @ np.append(table[row, 3:], 1.0)
        assert mask[int(v / w), int(u / w)], row
    assert masks[3].sum() > 0  # the gripper is in view


def test_bad_arguments_and_actions_are_refused_with_a_message(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="8 finite"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="8 finite"):
        env.step(np.full(8, np.inf))
    with pytest.raises(ValueError, match="render_size"):
        make_env("CubePushing", render_size=8)
    with pytest.raises(ValueError, match="max_steps"):
        make_env("CubePushing", max_steps=0)
