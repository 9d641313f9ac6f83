"""Object Reaching (CausalWorld) against the simulator's own state: the reach test on the
target, on a distractor and nowhere, the horizon, the oracle table against the
simulator's poses and colours, the hard mode's placement rule, seeding, and masks that
partition the frame along the table."""

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("causal_world")

from comet.envs import make_env  # noqa: E402
from comet.envs.object_reaching import (  # noqa: E402
    COLOURS,
    CUBE_HEIGHT,
    DISC,
    DT,
    EASY_POSITIONS,
    FINGERTIP,
    MAX_STEPS,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def env():
    env = make_env("ObjectReaching", masks=True).unwrapped
    yield env
    env.close()


def hold(env):
    """The action that keeps the moving finger where a reset puts it (raised)."""
    return env.raised[3:6].astype(np.float32)


def move_cube(env, i, centre):
    env.cubes[i].apply_interventions({"cartesian_position": np.asarray(centre, float)})


@pytest.mark.parametrize("cube, reward, success", [(0, DT, True), (2, 0.0, False)])
def test_reaching_a_cube_ends_the_episode_paying_only_for_the_target(env, cube, reward,
                                                                     success):
    env.reset(seed=0)
    env.step(hold(env))
    tip = env.tip()
    move_cube(env, cube, tip + np.array([0.01, -0.01, 0.01]))  # mean |d| = 0.01 < 0.021
    _, r, terminated, truncated, info = env.step(hold(env))
    assert env.tip_distances()[cube] < 0.021
    assert r == pytest.approx(reward) and terminated and not truncated
    assert info["is_success"] is success


def test_a_cube_just_out_of_reach_does_not_count(env):
    env.reset(seed=0)
    env.step(hold(env))
    move_cube(env, 0, env.tip() + np.array([0.025, 0.025, 0.025]))  # mean |d| = 0.025
    _, r, terminated, _, info = env.step(hold(env))
    assert r == 0 and not terminated and not info["is_success"]


def test_an_episode_that_reaches_nothing_is_truncated_at_125_steps(env):
    env.reset(seed=1)
    for t in range(MAX_STEPS):
        _, r, terminated, truncated, _ = env.step(hold(env))
        assert r == 0 and not terminated and truncated == (t == MAX_STEPS - 1)


def test_the_oracle_table_is_the_simulators_poses_and_colours(env):
    _, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, _, terminated, _, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        if terminated:
            break
    table, stage = info["objects"], env.sim_env.get_stage()
    assert table.shape == (5, 6) and table.dtype == np.float32
    for i in range(4):
        centre = stage.get_object_state(f"obj_{i}", "cartesian_position")
        colour = stage.get_object_state(f"obj_{i}", "color")
        assert table[i, 3:] == pytest.approx(centre, abs=1e-6)
        assert tuple(colour) == COLOURS[list(COLOURS)[int(table[i, 0])]]
        assert table[i, 2] == pytest.approx(0.055)
    tips = env.robot.get_latest_full_state()["end_effector_positions"]
    assert table[-1, 0] == FINGERTIP and table[-1, 3:] == pytest.approx(tips[3:6], abs=1e-6)
    assert table[0, 0] == 0 and set(table[1:4, 0]) <= {1, 2, 3}  # blue target, others not
    # oracle slots read the env's six columns: one-hot colour, shape, size, x, y, z, presence
    import torch

    from comet.slots.oracle import OracleConfig, OracleExtractor

    config = OracleConfig.for_env(env.metadata, 5, 16)
    slots, _ = OracleExtractor(config).encode(torch.as_tensor(table[None]))
    assert config.features == 5 + 1 + 4 + 1
    assert slots[0, :, :5].argmax(-1).tolist() == table[:, 0].astype(int).tolist()
    assert torch.allclose(slots[0, :, 6:10], torch.as_tensor(table[:, 2:]))
    assert (slots[0, :, 10] == 1).all() and (slots[0, :, 11:] == 0).all()


def test_hard_mode_places_cubes_on_the_disc_apart_and_easy_mode_at_fixed_places(env):
    for seed in range(20):
        _, info = env.reset(seed=seed)
        xy = info["objects"][:4, 3:5]
        assert np.allclose(info["objects"][:4, 5], CUBE_HEIGHT)
        radius = np.hypot(xy[:, 0], xy[:, 1])
        angle = np.arctan2(xy[:, 1], xy[:, 0])
        assert (radius <= DISC["radius"] + 1e-9).all()
        assert ((angle >= DISC["angles"][0] - 1e-9) & (angle <= DISC["angles"][1] + 1e-9)).all()
        for i in range(4):
            for j in range(i):
                dx, dy = np.abs(xy[i] - xy[j])
                assert dx >= DISC["gap"] or dy >= DISC["gap"]
    easy = make_env("ObjectReaching", hard=False).unwrapped
    for seed in (0, 1):
        _, info = easy.reset(seed=seed)
        assert np.allclose(info["objects"][:4, 3:5], EASY_POSITIONS, atol=1e-6)
    easy.close()
    assert math.isclose(DT, 0.04)


def test_a_seed_fixes_the_episode(env):
    def episode(seed):
        obs, info = env.reset(seed=seed)
        frames, tables = [obs], [info["objects"]]
        for t in range(8):
            obs, _, terminated, _, info = env.step(np.array([np.sin(t), 0.5, -0.5], np.float32))
            frames.append(obs)
            tables.append(info["objects"])
            if terminated:
                break
        return np.stack(frames), np.stack(tables)

    a, b, c = episode(7), episode(7), episode(8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1][0], c[1][0])  # another seed, other cubes


def test_masks_partition_the_frame_along_the_table(env):
    obs, info = env.reset(seed=4)
    masks = info["masks"]
    assert masks.shape == (6, env.render_size, env.render_size) and masks.dtype == bool
    assert (masks.sum(0) == 1).all()
    assert all(masks[1 + i].sum() >= 5 for i in range(4))  # every cube in view
    assert masks[5].sum() >= 20  # the moving finger
    # where a cube's mask is, the frame leans to the cube's colour
    for i in range(4):
        pixels = obs[masks[1 + i]].astype(float).mean(0)
        colour = np.array(COLOURS[list(COLOURS)[int(info["objects"][i, 0])]], float)
        others = obs[masks[0]].astype(float).mean(0)
        assert np.dot(pixels - others, colour - colour.mean()) > 0


def test_bad_arguments_and_actions_are_refused_with_a_message(env):
    with pytest.raises(ValueError, match="render_size"):
        make_env("ObjectReaching", render_size=8)
    with pytest.raises(ValueError, match="pixels=False"):
        make_env("ObjectReaching", pixels=False, masks=True)
    env.reset(seed=0)
    for bad in (np.zeros(2), np.array([0.0, np.nan, 0.0])):
        with pytest.raises(ValueError, match="3 finite joint positions"):
            env.step(bad)


def test_runs_on_oracle_slots_step_without_the_camera_and_the_others_with_it():
    from comet.config import load_config
    from comet.errors import CometError
    from comet.train.config import TrainConfig
    from comet.train.run import build_task

    def observation_shape(*overrides):
        c = load_config(TrainConfig, ROOT / "configs/cpu/object_reaching.yaml",
                        ["env.num_envs=1", "eval.envs=1", *overrides])
        envs, eval_envs, _ = build_task(c, "cpu")
        shapes = envs.single_observation_space.shape, eval_envs.single_observation_space.shape
        envs.close()
        eval_envs.close()
        return shapes

    assert observation_shape() == ((5, 6), (5, 6))  # oracle slots read the table alone
    assert observation_shape("algo=unizero") == ((64, 64, 3),) * 2
    assert observation_shape("env.kwargs={masks: true}") == ((64, 64, 3),) * 2
    assert observation_shape("env.kwargs={pixels: true}") == ((64, 64, 3),) * 2
    with pytest.raises(CometError, match="reads pixels"):
        observation_shape("algo=unizero", "env.kwargs={pixels: false}")
