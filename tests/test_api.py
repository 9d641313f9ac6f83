"""The gymnasium interface: registration, spaces, info, seeding, masks, vector envs."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from comet.envs import TASKS, make_env, make_vector_env, resolve_task
from comet.errors import CometError

TASK_NAMES = list(TASKS)
# the 2D shape tasks: Discrete(4), 5-column tables, a target index, the benchmark's colours
SHAPE_TASKS = ["ObjectGoal", "ObjectInteraction", "ObjectComparison", "PropertyComparison",
               "RandomObjs"]
SIMULATORS = {"DefendTheLine": "vizdoom", "ObjectReaching": "causal_world",
              "BlockLifting": "robosuite", "CubePushing": "mani_skill"}


def needs_simulator(task: str) -> None:
    if task in SIMULATORS:
        pytest.importorskip(SIMULATORS[task])


def test_every_task_is_a_shape_task_or_a_simulator():
    assert sorted(TASK_NAMES) == sorted(SHAPE_TASKS + list(SIMULATORS))


@pytest.mark.parametrize("task", TASK_NAMES)
def test_passes_gymnasium_env_checker(task):
    needs_simulator(task)
    check_env(gym.make(f"comet/{task}-v0").unwrapped, skip_render_check=False)


@pytest.mark.parametrize("task", SHAPE_TASKS)
def test_spaces_and_info(task):
    env = make_env(task)
    assert env.observation_space == gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
    assert env.action_space == gym.spaces.Discrete(4)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    for step in range(5):
        assert isinstance(info["is_success"], bool)
        assert info["objects"].dtype == np.float32 and info["objects"].shape[1] == 5
        assert isinstance(info["target"], int)
        obs, _, terminated, truncated, info = env.step(step % 4)
        if terminated or truncated:
            obs, info = env.reset()


def test_resolve_task():
    assert resolve_task("ObjectGoal") == "comet/ObjectGoal-v0"
    assert resolve_task("CartPole-v1") == "CartPole-v1"
    with pytest.raises(CometError, match="unknown task 'ObjectGaol'.*ObjectGoal"):
        resolve_task("ObjectGaol")


@pytest.mark.parametrize("task", TASK_NAMES)
def test_seed_reproduces_episode_and_no_global_rng(task):
    needs_simulator(task)

    def rollout(seed, global_seed=0):
        np.random.seed(global_seed)  # noqa: NPY002  (the global RNG must not matter)
        env = make_env(task, masks=True)
        obs, info = env.reset(seed=seed)
        frames, infos = [obs], [info]
        for t in range(30):
            action = ((t * 7) % 4 if isinstance(env.action_space, gym.spaces.Discrete)
                      else np.full(env.action_space.shape, np.sin(t), np.float32))
            obs, r, term, trunc, info = env.step(action)
            frames.append(obs)
            infos.append(info)
            if term or trunc:
                obs, info = env.reset()
                frames.append(obs)
        return np.stack(frames), np.stack([i["objects"] for i in infos]), infos

    a, oa, ia = rollout(5, global_seed=1)
    # nothing drew from the global RNG during the rollout
    legacy = np.random.get_state()[1], np.random.RandomState(1).get_state()[1]  # noqa: NPY002
    assert np.array_equal(*legacy)
    b, ob, ib = rollout(5, global_seed=2)
    assert np.array_equal(a, b) and np.array_equal(oa, ob)
    assert all(np.array_equal(x["masks"], y["masks"]) for x, y in zip(ia, ib, strict=True))
    c, _, _ = rollout(6)
    assert not np.array_equal(a, c)  # another seed, another episode


@pytest.mark.parametrize("task", SHAPE_TASKS)
def test_masks_partition_the_image_and_match_colours(task):
    env = make_env(task, masks=True)
    obs, info = env.reset(seed=1)
    masks, objects = info["masks"], info["objects"]
    assert masks.shape == (len(objects) + 1, 64, 64) and masks.dtype == bool
    assert (masks.sum(axis=0) == 1).all()
    assert obs[masks[0]].max() <= 128  # black, up to edges at most half covered
    rgb = np.array([(0, 0, 255), (0, 128, 0), (255, 255, 0), (255, 0, 0)])
    for i, row in enumerate(objects):
        m = masks[i + 1]
        if not m.any():  # fully hidden (the goal patch under a square, say)
            continue
        mean = obs[m].mean(axis=0)
        assert np.argmin(np.linalg.norm(rgb - mean, axis=1)) == int(row[0])


def test_render_size_option():
    env = make_env("ObjectGoal", render_size=128, masks=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (128, 128, 3) and info["masks"].shape[1:] == (128, 128)
    small, _ = make_env("ObjectGoal").reset(seed=0)
    # same scene at twice the resolution: downsampled it matches the 64 px frame
    down = obs.reshape(64, 2, 64, 2, 3).mean(axis=(1, 3))
    assert np.abs(down - small.astype(float)).mean() < 3
    with pytest.raises(ValueError, match="render_size"):
        make_env("ObjectGoal", render_size=8)


def test_render_returns_the_observation():
    env = make_env("ObjectGoal")
    obs, _ = env.reset(seed=0)
    assert np.array_equal(env.render(), obs)


def test_vector_env_seeds_each_copy_and_autoresets_same_step():
    envs = make_vector_env("ObjectGoal", 3)
    obs, info = envs.reset(seed=10)
    assert obs.shape == (3, 64, 64, 3)
    assert not np.array_equal(obs[0], obs[1])
    single, _ = make_env("ObjectGoal").reset(seed=11)
    assert np.array_equal(obs[1], single)  # env i is seeded with seed + i
    done_seen = False
    for _ in range(150):
        obs, r, term, trunc, info = envs.step(envs.action_space.sample())
        done = term | trunc
        if done.any():
            i = int(np.flatnonzero(done)[0])
            # the returned observation already starts the next episode: agent at the centre
            assert np.allclose(info["objects"][i][-1, 3:], (0.5, 0.5))
            assert "final_obs" in info and info["final_obs"][i].shape == (64, 64, 3)
            done_seen = True
            break
    assert done_seen
    envs.close()
    with pytest.raises(CometError):
        make_vector_env("ObjectGoal", 0)
