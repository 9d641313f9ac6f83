"""Defend The Line (VizDoom) against the simulator's own state: rewards are kills minus
the death penalty, death ends the episode, the time limit truncates, a seed fixes the
episode, the oracle table is the simulator's poses seen from the agent, and the masks
partition the frame along the table's rows."""

import math

import numpy as np
import pytest
import torch

pytest.importorskip("vizdoom")

from comet.envs import make_env  # noqa: E402
from comet.envs.defend_the_line import (  # noqa: E402
    AGENT_KIND,
    DISTANCE_SCALE,
    KINDS,
    MAX_OBJECTS,
)
from comet.slots.oracle import OracleConfig, OracleExtractor  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = make_env("DefendTheLine", masks=True).unwrapped
    yield env
    env.close()


def kills(env) -> float:
    return env.game.get_game_variable(env.vzd.GameVariable.KILLCOUNT)


def test_rewards_are_kills_minus_the_death_penalty_and_death_ends_the_episode(env):
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    total, before = 0.0, kills(env)
    for _ in range(env.max_steps):
        # mostly attacking: monsters come from ahead, so kills happen within the episode
        action = 3 if rng.random() < 0.7 else int(rng.integers(3))
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated:
            break
        after = kills(env)
        assert reward == after - before  # alive: every point is a kill
        before = after
    assert terminated and not truncated and not info["is_success"]
    assert env.game.is_player_dead()
    assert total == kills(env) - 1 and kills(env) >= 1  # the last step paid -1 for death


def test_the_time_limit_truncates_an_episode_the_agent_survives():
    env = make_env("DefendTheLine", max_steps=5)
    env.reset(seed=1)
    for t in range(5):
        _, _, terminated, truncated, info = env.step(0)
        assert not terminated and truncated == (t == 4)
    assert info["is_success"]  # alive at the end
    env.close()


def test_a_seed_fixes_the_episode(env):
    def episode(seed):
        obs, _ = env.reset(seed=seed)
        frames, rewards = [obs], []
        for t in range(40):
            obs, reward, terminated, _, _ = env.step((t * 7) % 4)
            frames.append(obs)
            rewards.append(reward)
            if terminated:
                break
        return np.stack(frames), rewards

    a, b, c = episode(3), episode(3), episode(4)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert a[0].shape != c[0].shape or not np.array_equal(a[0], c[0])


def after_attacks(env, seed=2, steps=15):
    """The last info, the simulator's state, its player and its monsters and fireballs
    after ``steps`` attacks (alive throughout)."""
    env.reset(seed=seed)
    for _ in range(steps):
        _, _, terminated, _, info = env.step(3)
        assert not terminated
    state = env.game.get_state()
    player = next(o for o in state.objects if o.name == "DoomPlayer")
    return info, state, player, [o for o in state.objects if o.name in KINDS]


def test_the_oracle_table_is_the_simulators_poses_seen_from_the_agent(env):
    info, state, player, others = after_attacks(env)
    table = info["objects"]
    assert table.shape == (MAX_OBJECTS, 5) and table.dtype == np.float32
    rows = [r for r in table[:-1] if r[0] >= 0]
    assert len(rows) == min(len(others), MAX_OBJECTS - 1) and len(rows) >= 6
    for o, row in zip(others, rows, strict=False):
        bearing = math.degrees(math.atan2(o.position_y - player.position_y,
                                          o.position_x - player.position_x)) - player.angle
        bearing = (bearing + 180) % 360 - 180
        distance = math.hypot(o.position_x - player.position_x, o.position_y - player.position_y)
        assert row[0] == KINDS.index(o.name) and row[1] == 0
        assert row[3] == pytest.approx((bearing + 180) / 360, abs=1e-5)
        assert row[4] == pytest.approx(min(distance / DISTANCE_SCALE, 1), abs=1e-5)
    health = env.game.get_game_variable(env.vzd.GameVariable.HEALTH)
    weapon = next(lb.height for lb in state.labels if lb.object_id == player.id)
    assert table[-1].tolist() == pytest.approx(
        [AGENT_KIND, 0, weapon / env.game.get_screen_height(), (player.angle % 360) / 360,
         min(health, 100) / 100], abs=1e-5)
    assert (table[len(rows):-1, 0] == -1).all()  # the empty rows
    # oracle slots: a one-hot of the kind per present row, zero slots for empty ones
    config = OracleConfig.for_env(env.metadata, MAX_OBJECTS, 16)
    slots, _ = OracleExtractor(config).encode(torch.as_tensor(table[None]))
    kinds = slots[0, :, :config.colours]
    assert torch.equal(kinds[:len(rows)].argmax(-1),
                       torch.as_tensor([int(r[0]) for r in rows]))
    assert slots[0, len(rows):-1].abs().sum() == 0 and slots[0, -1, AGENT_KIND] == 1


def test_masks_partition_the_frame_along_the_tables_rows(env):
    _, info = env.reset(seed=5)
    for _ in range(10):
        _, _, _, _, info = env.step(3)
    masks, table = info["masks"], info["objects"]
    assert masks.shape == (MAX_OBJECTS + 1, env.render_size, env.render_size)
    assert masks.dtype == bool and (masks.sum(0) == 1).all()  # one label per pixel
    empty = np.flatnonzero(table[:, 0] == -1)
    assert not masks[1 + empty].any()
    visible = np.flatnonzero(masks[1:].any((1, 2)))
    assert len(visible) >= 3 and (table[visible, 2] > 0).all()  # on screen: a height
    assert masks[0].mean() > 0.5  # walls, floor and sky are background


def test_a_smaller_table_keeps_the_nearest_objects_in_the_simulators_order():
    env = make_env("DefendTheLine", masks=True, max_objects=3).unwrapped
    info, _, player, others = after_attacks(env)
    assert len(others) > 2  # more than the table holds
    distance = [math.hypot(o.position_x - player.position_x, o.position_y - player.position_y)
                for o in others]
    # the two nearest, back in the simulator's order
    nearest = sorted(int(i) for i in np.argsort(distance, kind="stable")[:2])
    assert nearest != [0, 1]  # here the nearest are not the simulator's first two
    table = info["objects"]
    assert table.shape == (3, 5) and table[-1, 0] == AGENT_KIND
    assert table[:2, 4] == pytest.approx(
        [min(distance[i] / DISTANCE_SCALE, 1) for i in nearest], abs=1e-5)
    assert table[:2, 0].tolist() == [KINDS.index(others[i].name) for i in nearest]
    assert info["masks"].shape == (4, env.render_size, env.render_size)
    assert (info["masks"].sum(0) == 1).all()
    env.close()


def test_bad_arguments_and_actions_are_refused_with_a_message(env):
    with pytest.raises(ValueError, match="render_size"):
        make_env("DefendTheLine", render_size=8)
    with pytest.raises(ValueError, match="max_objects"):
        make_env("DefendTheLine", max_objects=1)
    with pytest.raises(ValueError, match="unknown screen resolution"):
        make_env("DefendTheLine", screen="RES_1X1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be in \[0, 4\)"):
        env.step(7)
