"""Exact, hand-written models for testing the search."""

import hashlib

import numpy as np

from comet.mcts import NodeEval


def path_rng(tree_index, path):
    digest = hashlib.sha256(repr((tree_index, tuple(path))).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def random_eval(tree_index, path, num_actions):
    """Reward, value and prior of the node reached by the action path, fixed by the path."""
    rng = path_rng(tree_index, path)
    return float(rng.normal()), float(rng.normal()), rng.dirichlet(np.ones(num_actions))


class RandomTreeModel:
    """Every node's reward, value and prior are a fixed function of its action path. It
    records what the search asked, to check paths and indices."""

    def __init__(self, batch, num_actions):
        self.num_actions = num_actions
        self.paths = [{0: ()} for _ in range(batch)]
        self.calls = []

    def root(self):
        evals = [random_eval(b, (), self.num_actions) for b in range(len(self.paths))]
        return NodeEval(value=np.array([e[1] for e in evals]),
                        prior=np.stack([e[2] for e in evals]))

    def expand(self, parents, actions, paths, depths, new_node):
        self.calls.append((parents.copy(), actions.copy(), paths.copy(), depths.copy(), new_node))
        rewards, values, priors = [], [], []
        for b, (p, a) in enumerate(zip(parents, actions, strict=True)):
            action_path = self.paths[b][int(p)] + (int(a),)
            self.paths[b][new_node] = action_path
            r, v, prior = random_eval(b, action_path, self.num_actions)
            rewards.append(r)
            values.append(v)
            priors.append(prior)
        return NodeEval(np.array(values), np.stack(priors), np.array(rewards))


class ChainMDP:
    """Deterministic MDP: from each state, action 0 moves on along a chain; the others end
    the episode (absorbing, reward 0). Reaching the end of the chain pays 1. So the only
    rewarding path is action 0 repeated ``length`` times; values are 0 (no heuristic)."""

    def __init__(self, batch, num_actions, length):
        self.num_actions, self.length = num_actions, length
        self.state = [{0: 0} for _ in range(batch)]  # node -> chain position, -1 absorbed

    def root(self):
        batch = len(self.state)
        return NodeEval(value=np.zeros(batch),
                        prior=np.full((batch, self.num_actions), 1 / self.num_actions))

    def expand(self, parents, actions, paths, depths, new_node):
        rewards = []
        for b, (p, a) in enumerate(zip(parents, actions, strict=True)):
            pos = self.state[b][int(p)]
            if pos < 0 or pos >= self.length:
                nxt, r = -1, 0.0
            elif a == 0:
                nxt = pos + 1
                r = 1.0 if nxt == self.length else 0.0
            else:
                nxt, r = -1, 0.0
            self.state[b][new_node] = nxt
            rewards.append(r)
        batch = len(parents)
        return NodeEval(np.zeros(batch), np.full((batch, self.num_actions), 1 / self.num_actions),
                        np.array(rewards))
