"""The release-way search of benchmarks/paper_size_speed.py (no cache, two full passes
per simulation) times the same model as ours only if it computes the same search."""

import sys
from pathlib import Path

import numpy as np
import torch
from model_helpers import random_model

from comet.mcts import SearchConfig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from release_way import search_both  # noqa: E402


def searched(window):
    model = random_model(max_blocks=32)
    c = model.config
    g = torch.Generator().manual_seed(0)
    slots = torch.randn(3, 4, c.num_slots, c.slot_dim, generator=g)
    actions = torch.randint(0, 4, (3, 3), generator=g)
    lengths = torch.tensor([4, 2, 1])  # ragged, left-padded histories
    cached, release = search_both(model, slots, actions, lengths,
                                  SearchConfig(num_simulations=20), window)
    assert cached.tree.depth.max() >= 3
    return cached, release


def test_with_its_whole_context_it_searches_exactly_as_the_cached_search():
    cached, full = searched(window=None)
    assert np.array_equal(cached.root_visits, full.root_visits)
    # float32 rounding only: a value sum adds one float32 rounding (~1e-6 of values of
    # order 1) per visit, so the slack grows with visits; a sum that nearly cancels
    # can't be held to a relative bound (a CI machine's kernels missed it by 1e-6)
    slack = 1e-4 * np.abs(cached.tree.value_sum) + 1e-5 * np.maximum(cached.tree.visits, 1)
    excess = np.abs(full.tree.value_sum - cached.tree.value_sum) - slack
    assert excess.max() <= 0, f"value sums differ beyond rounding at {np.argmax(excess)}"
    np.testing.assert_allclose(full.tree.reward, cached.tree.reward, rtol=1e-4, atol=1e-6)


def test_the_release_window_drops_old_blocks_and_changes_the_values():
    cached, cut = searched(window=2)
    relative = np.abs(cut.tree.value_sum - cached.tree.value_sum) / (
        np.abs(cached.tree.value_sum) + 1e-6)
    assert relative.max() > 1e-2
