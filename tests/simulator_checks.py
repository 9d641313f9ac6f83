"""Checks every wrapped simulator task's tests make in the same way."""

import numpy as np


def seeded_episode(env, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(frames, oracle tables) of ``steps`` random actions (drawn from ``seed`` too) after
    ``reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    frames, tables = [obs], [info["objects"]]
    shape = env.action_space.shape
    for a in np.random.default_rng(seed).uniform(-1, 1, (steps, *shape)).astype(np.float32):
        obs, _, _, _, info = env.step(a)
        frames.append(obs)
        tables.append(info["objects"])
    return np.stack(frames), np.stack(tables)


def assert_a_seed_fixes_the_episode(env, steps: int = 4) -> None:
    a, b, c = (seeded_episode(env, s, steps) for s in (7, 7, 8))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.allclose(a[1][0], c[1][0])  # another seed, another start
