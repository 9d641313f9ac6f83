"""Reset sampling rules, checked over many resets."""

from collections import Counter

import numpy as np
import pytest
from conftest import make

from comet.envs.odd_one_out import fill_at_least_twice

BLUE, GREEN, YELLOW, RED = range(4)
SQUARE, TRIANGLE, STAR, CIRCLE = range(4)
N_RESETS = 600


def resets(task, n=N_RESETS):
    env = make(task)
    for seed in range(n):
        env.reset(seed=seed)
        yield env


def check_placement(env, wall=0.08, gap=0.08):
    obj = env.objects()[:-1]
    r = obj[:, 2] / 2
    xy = obj[:, 3:].astype(np.float64)
    assert (xy >= (r + wall)[:, None] - 1e-6).all() and (xy <= (1 - r - wall)[:, None] + 1e-6).all()
    for i in range(len(xy)):
        for j in range(i):
            assert np.hypot(*(xy[i] - xy[j])) >= r[i] + r[j] + gap - 1e-6
        assert np.hypot(*(xy[i] - 0.5)) >= 0.23 - 1e-6
    assert np.allclose(env.objects()[-1], (RED, CIRCLE, 0.15, 0.5, 0.5))


def test_object_goal_distractor_rules():
    targets = Counter()
    combos = set()
    for env in resets("ObjectGoal"):
        obj = env.objects()
        blue_squares = [i for i in range(4) if (obj[i, 0], obj[i, 1]) == (BLUE, SQUARE)]
        assert blue_squares == [env.target]
        assert set(obj[:4, 1]) <= {SQUARE, TRIANGLE, STAR}
        assert (obj[:4, 2] == 0.15).all()
        targets[env.target] += 1
        combos |= {(int(c), int(s)) for c, s in obj[:4, :2] if (c, s) != (BLUE, SQUARE)}
        check_placement(env)
    assert set(targets) == {0, 1, 2, 3} and min(targets.values()) > N_RESETS / 4 * 0.7
    assert len(combos) == 11  # every other (colour, shape) shows up, red and blue included


def unique_in_column(obj):
    """Indices of objects holding a value no other object has, per property column."""
    out = set()
    for col in (0, 1):
        counts = Counter(obj[:, col])
        out |= {i for i in range(len(obj)) if counts[obj[i, col]] == 1}
    return out


@pytest.mark.parametrize("task", ["ObjectComparison", "PropertyComparison"])
def test_odd_one_out_has_exactly_one_unique_object(task):
    odd_index, varied = Counter(), Counter()
    for env in resets(task):
        obj = env.objects()[:4, :2]
        assert set(obj[:, 0]) <= {BLUE, GREEN} and set(obj[:, 1]) <= {SQUARE, TRIANGLE}
        assert unique_in_column(obj) == {env.target}
        for col in (0, 1):  # every value except the odd one's unique one appears >= 2 times
            counts = Counter(obj[:, col])
            assert sorted(counts.values()) in ([4], [2, 2], [1, 3])
        odd_index[env.target] += 1
        others = np.delete(obj, env.target, axis=0)
        varied[int(np.flatnonzero((others != obj[env.target]).all(axis=0))[0])] += 1
        check_placement(env)
    assert set(odd_index) == {0, 1, 2, 3} and min(odd_index.values()) > N_RESETS / 4 * 0.7
    assert min(varied[0], varied[1]) > N_RESETS / 2 * 0.7


def test_object_comparison_distractors_identical():
    for env in resets("ObjectComparison"):
        obj = env.objects()[:4, :2]
        others = np.delete(obj, env.target, axis=0)
        assert (others == others[0]).all()
        assert (obj[env.target] != others[0]).sum() == 1


def test_property_comparison_other_property_varies():
    varies = 0
    for env in resets("PropertyComparison"):
        obj = env.objects()[:4, :2]
        odd = obj[env.target]
        others = np.delete(obj, env.target, axis=0)
        varied = int(np.flatnonzero((others != odd).all(axis=0))[0])
        other_column = obj[:, 1 - varied]
        varies += len(set(other_column)) > 1
        assert sorted(Counter(other_column).values()) in ([4], [2, 2])
    # k in {2, 3, 4} uniform, then a fresh value for the last two when k = 2: P = 1/3 * 1/2
    assert 0.11 < varies / N_RESETS < 0.23


def test_fill_at_least_twice(rng):
    for n in range(2, 8):
        for _ in range(100):
            column = np.full(n, -1)
            fill_at_least_twice(rng, list(range(n)), [0, 1, 2], column)
            assert (column >= 0).all()
            assert min(Counter(column).values()) >= 2


def test_random_objs_scenes():
    scales, shapes, colours = Counter(), Counter(), Counter()
    env = make("RandomObjs")
    for seed in range(300):
        obs, info = env.reset(seed=seed)
        obj = info["objects"]
        assert obj.shape == (5, 5) and info["target"] == -1
        d = np.linalg.norm(obj[:, None, 3:] - obj[None, :, 3:], axis=-1)[np.triu_indices(5, 1)]
        assert (d >= 0.15 - 1e-6).all()
        scales.update(np.round(obj[:, 2].astype(float), 2).tolist())
        shapes.update(obj[:, 1])
        colours.update(obj[:, 0])
        assert info["masks"].shape == (6, 64, 64)
    assert set(scales) == {0.15, 0.22}
    assert set(shapes) == {0, 1, 2, 3} and set(colours) == {0, 1, 2, 3}
    _, reward, terminated, truncated, _ = env.step(0)
    assert terminated and not truncated and reward == 0.0
