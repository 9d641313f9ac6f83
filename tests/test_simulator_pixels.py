"""``pixels=False`` on the simulator tasks: the same episode as with the camera, the
oracle table as the observation, the camera's picture from ``render()`` on demand, and
no masks asked of a camera that is off."""

import numpy as np
import pytest

from comet.envs import make_env, pixels_optional

SIMULATORS = [("causal_world", "ObjectReaching", 3), ("robosuite", "BlockLifting", 4),
              ("mani_skill", "CubePushing", 8)]


@pytest.mark.parametrize("module, task, action_dim", SIMULATORS, ids=[s[1] for s in SIMULATORS])
def test_without_pixels_it_plays_the_same_episode_and_observes_the_table(module, task,
                                                                         action_dim):
    pytest.importorskip(module)
    assert pixels_optional(task)
    seeing, blind = make_env(task), make_env(task, pixels=False)
    try:
        frame, info = seeing.reset(seed=3)
        table, blind_info = blind.reset(seed=3)
        assert blind.observation_space.shape == info["objects"].shape
        assert np.array_equal(table, info["objects"]) and table in blind.observation_space
        assert np.array_equal(blind.render(), frame)  # the camera on demand
        rng = np.random.default_rng(0)
        for _ in range(5):
            action = rng.uniform(-1, 1, action_dim).astype(np.float32)
            frame, r, term, trunc, info = seeing.step(action)
            table, r2, term2, trunc2, blind_info = blind.step(action)
            assert (r, term, trunc, info["is_success"]) == (
                r2, term2, trunc2, blind_info["is_success"])
            assert np.array_equal(table, info["objects"])
            assert np.array_equal(blind_info["objects"], info["objects"])
        assert np.array_equal(blind.render(), frame)
    finally:
        seeing.close()
        blind.close()
    with pytest.raises(ValueError, match="pixels=False"):
        make_env(task, pixels=False, masks=True)


def test_the_2d_tasks_render_always():
    assert not pixels_optional("ObjectGoal")  # drawing one is far cheaper than a search
    with pytest.raises(TypeError):
        make_env("ObjectGoal", pixels=False)
