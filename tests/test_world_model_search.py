"""Search with the world model: each node is evaluated on root history + its path."""

import numpy as np
import pytest
import torch
from model_helpers import random_model

from comet.mcts import SearchConfig, run_search
from comet.mcts.world_model_search import WorldModelSearch


def path_to(tree, b, node):
    nodes = []
    while node > 0:
        nodes.append(node)
        node = tree.parent[b, node]
    return nodes[::-1]


@pytest.mark.parametrize("continuous", [False, True])
def test_each_node_sees_root_history_plus_path(continuous):
    overrides = dict(continuous=True, num_actions=2) if continuous else {}
    model = random_model(max_blocks=32, **overrides)
    c = model.config
    b, length = 3, 4
    g = torch.Generator().manual_seed(0)
    slots = torch.randn(b, length, c.num_slots, c.slot_dim, generator=g)
    actions = (torch.rand(b, length - 1, 2, generator=g) * 2 - 1 if continuous
               else torch.randint(0, 4, (b, length - 1), generator=g))
    lengths = torch.tensor([4, 2, 1])  # left-padded: each environment's own history
    search = WorldModelSearch(model, num_simulations=30, num_sampled_actions=5, generator=g)
    root = search.root(slots, actions, lengths)
    result = run_search(search, root, SearchConfig(num_simulations=30),
                        rng=np.random.default_rng(0))
    tree = result.tree
    assert tree.depth.max() >= 3
    for row in range(b):
        real = int(lengths[row])
        for node in range(1, 31):
            nodes = path_to(tree, row, node)
            edge_actions = []
            for n in nodes:
                slot = tree.action[row, n]
                if continuous:
                    taken = result.child_actions[row, tree.parent[row, n], slot]
                    edge_actions.append(torch.as_tensor(taken))
                else:
                    edge_actions.append(torch.tensor(slot))
            # the whole sequence: real history, then the imagined slots along the path
            seq_slots = torch.cat([slots[row, length - real:], search.node_slots[row, nodes]])
            seq_actions = torch.cat([actions[row, length - real:],
                                     torch.stack(edge_actions).to(actions.dtype),
                                     torch.zeros_like(actions[row, :1])])
            with torch.no_grad():
                full = model(seq_slots[None], seq_actions[None])
            value = model.value_scalar(full.prediction.value[0, -1]).item()
            reward = model.reward_scalar(full.dynamics.reward[0, -2]).item()
            first_value = tree.value_sum[row, node] if tree.visits[row, node] == 1 else None
            if first_value is not None:  # a leaf: its only value is the model's
                assert first_value == pytest.approx(value, abs=1e-4)
            assert tree.reward[row, node] == pytest.approx(reward, abs=1e-4)
            predicted = full.dynamics.next_slots[0, -2]
            assert torch.allclose(search.node_slots[row, node], predicted, atol=1e-4)
