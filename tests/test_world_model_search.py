"""Search with the world model: each node is evaluated on root history + its path."""

import numpy as np
import pytest
import torch
from model_helpers import random_model
from torch._dynamo.utils import counters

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
    torch.manual_seed(0)  # the same model whatever ran before in this worker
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
                # float32 rounding grows with the outputs (this model's rewards reach 10-100)
                assert first_value == pytest.approx(value, rel=1e-5, abs=1e-4)
            assert tree.reward[row, node] == pytest.approx(reward, rel=1e-5, abs=1e-4)
            predicted = full.dynamics.next_slots[0, -2]
            assert torch.allclose(search.node_slots[row, node], predicted, atol=1e-4)


@pytest.mark.parametrize("continuous", [False, True])
def test_compiled_search_builds_the_eager_tree_and_reads_updated_weights(continuous):
    overrides = dict(continuous=True, num_actions=2) if continuous else {}
    model = random_model(max_blocks=32, num_layers=1, decision_layers=1,  # quicker to compile
                         **overrides)
    c = model.config
    g = torch.Generator().manual_seed(1)

    def both(b):
        slots = torch.randn(b, 3, c.num_slots, c.slot_dim, generator=g)
        actions = (torch.rand(b, 2, 2, generator=g) * 2 - 1 if continuous
                   else torch.randint(0, 4, (b, 2), generator=g))
        trees = []
        for search in (eager, compiled):
            search.generator.manual_seed(7)  # the same sampled actions (continuous)
            root = search.root(slots, actions)
            result = run_search(search, root, SearchConfig(num_simulations=12),
                                rng=np.random.default_rng(0))
            trees.append((result, search.node_slots.clone()))
        (a, slots_a), (z, slots_z) = trees
        np.testing.assert_array_equal(a.tree.visits, z.tree.visits)  # the same tree
        # values and rewards are expectations over supports of +-300: float32 rounding
        # of the compiled kernels' other summation order leaves about 1e-4
        np.testing.assert_allclose(a.tree.value_sum, z.tree.value_sum, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(a.tree.reward, z.tree.reward, atol=1e-3)
        assert torch.allclose(slots_a, slots_z, atol=1e-5)
        if continuous:  # drawn from the compiled policy's outputs
            np.testing.assert_allclose(a.child_actions, z.child_actions, atol=1e-4)
        return a.tree

    eager = WorldModelSearch(model, 12, 5, torch.Generator())
    compiled = WorldModelSearch(model, 12, 5, torch.Generator(), compile=True)
    graphs = counters["stats"]["unique_graphs"]
    first = both(4)
    assert first.depth.max() >= 3
    with torch.no_grad():  # a gradient step updates the weights in place
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    second = both(5)  # another batch size
    assert not np.array_equal(first.reward, second.reward[:4])
    # every depth, batch size and weight update ran on one graph: a recompile costs
    # 10-60 s of a CPU core
    assert counters["stats"]["unique_graphs"] - graphs == 1
