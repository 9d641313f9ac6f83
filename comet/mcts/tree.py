"""B search trees as preallocated arrays, and the compiled steps that work on them.

Node 0 of every tree is its root; the node added by simulation s is node s + 1. Each node
has C children (the A discrete actions, or the K actions sampled at that node), each
reached through its branch c in 0..C-1.
``select``, ``expand`` and ``backup`` are separate pure steps over the arrays (after
mctx), compiled with Numba and looping over the B trees inside.

Conventions (MuZero / LightZero):
  * Q(s, a) = r(s, a) + gamma * V(child), min-max normalised over the tree (with a
    floor of ``delta`` on max - min) and clipped to [0, 1]; before any Q is recorded the
    raw value is used. Unvisited children take
    their parent's mean Q: at the root the mean over visited children (0 if none),
    elsewhere (parent's mean + sum) / (count + 1).
  * score = Q_norm + P * sqrt(N) / (1 + n) * (c1 + log((N + c2 + 1) / c2)), with N the
    node's own visit count (which includes its first evaluation) and n the child's.
  * A node's value is value_sum / visits; its first evaluation counts as one visit.
  * Illegal actions (root only) are never selected.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

UNVISITED = -1


@dataclass
class Tree:
    children: np.ndarray  # (B, N, C) int32, node index or UNVISITED
    prior: np.ndarray  # (B, N, C) float64
    legal: np.ndarray  # (B, C) bool, at the root; every child is legal elsewhere
    visits: np.ndarray  # (B, N) int32
    value_sum: np.ndarray  # (B, N) float64
    reward: np.ndarray  # (B, N) float64, reward of the edge into the node
    parent: np.ndarray  # (B, N) int32
    action: np.ndarray  # (B, N) int32, the branch of the edge into the node
    depth: np.ndarray  # (B, N) int32
    min_max: np.ndarray  # (B, 2) float64: smallest and largest Q seen; (inf, -inf) at first

    @staticmethod
    def empty(batch: int, num_nodes: int, num_children: int) -> Tree:
        min_max = np.empty((batch, 2))
        min_max[:, 0], min_max[:, 1] = np.inf, -np.inf
        return Tree(
            children=np.full((batch, num_nodes, num_children), UNVISITED, np.int32),
            prior=np.zeros((batch, num_nodes, num_children)),
            legal=np.ones((batch, num_children), bool),
            visits=np.zeros((batch, num_nodes), np.int32),
            value_sum=np.zeros((batch, num_nodes)),
            reward=np.zeros((batch, num_nodes)),
            parent=np.full((batch, num_nodes), UNVISITED, np.int32),
            action=np.full((batch, num_nodes), UNVISITED, np.int32),
            depth=np.zeros((batch, num_nodes), np.int32),
            min_max=min_max,
        )

    @property
    def batch_size(self) -> int:
        return self.children.shape[0]

    def node_value(self) -> np.ndarray:
        """(B, N) mean values; 0 for nodes never visited."""
        return np.where(self.visits > 0, self.value_sum / np.maximum(self.visits, 1), 0.0)

    def root_q(self, gamma: float) -> np.ndarray:
        """(B, C) Q = r + gamma * V of the root's children; NaN for unvisited ones."""
        child = self.children[:, 0]
        at = np.maximum(child, 0)
        q = np.take_along_axis(self.reward, at, 1) + gamma * np.take_along_axis(
            self.node_value(), at, 1)
        visited = (child >= 0) & (np.take_along_axis(self.visits, at, 1) > 0)
        return np.where(visited, q, np.nan)


@numba.njit(cache=True)
def _normalise(q, lo, hi, delta):
    if hi >= lo:
        q = (q - lo) / max(hi - lo, delta)
    return min(max(q, 0.0), 1.0)


@numba.njit(cache=True)
def _q(visits, value_sum, reward, b, child, gamma):
    return reward[b, child] + gamma * value_sum[b, child] / visits[b, child]


@numba.njit(cache=True)
def _mean_q(children, visits, value_sum, reward, b, node, is_root, parent_q, gamma):
    total, count = 0.0, 0
    for c in range(children.shape[2]):
        child = children[b, node, c]
        if child >= 0 and visits[b, child] > 0:
            total += _q(visits, value_sum, reward, b, child, gamma)
            count += 1
    if is_root and count > 0:
        return total / count
    return (parent_q + total) / (count + 1)


@numba.njit(cache=True)
def select(children, prior, legal, visits, value_sum, reward, min_max, c1, c2, gamma, delta,
           random_ties, path):
    """Walk every tree from its root by PUCT until an unexpanded branch.

    Fills ``path`` (B, max_depth + 1) with the node indices root..leaf parent (rest -1)
    and returns (leaf parent (B,), branch (B,), path length in edges (B,)).
    ``random_ties``: break exact ties uniformly at random (Numba's RNG), else by index.
    """
    batch, _, num_children = children.shape
    parents = np.empty(batch, np.int32)
    branches = np.empty(batch, np.int32)
    depths = np.empty(batch, np.int32)
    path[:] = -1
    for b in range(batch):
        node, depth, parent_q = 0, 0, 0.0
        path[b, 0] = 0
        lo, hi = min_max[b, 0], min_max[b, 1]
        while True:
            is_root = depth == 0
            mean_q = _mean_q(children, visits, value_sum, reward, b, node, is_root,
                             parent_q, gamma)
            n_parent = visits[b, node]
            pb_c = (np.log((n_parent + c2 + 1.0) / c2) + c1) * np.sqrt(n_parent)
            best, best_score, ties = -1, -np.inf, 0
            for c in range(num_children):
                if is_root and not legal[b, c]:
                    continue
                child = children[b, node, c]
                n_child = 0
                q = mean_q
                if child >= 0 and visits[b, child] > 0:
                    n_child = visits[b, child]
                    q = _q(visits, value_sum, reward, b, child, gamma)
                score = _normalise(q, lo, hi, delta) + prior[b, node, c] * pb_c / (1 + n_child)
                if score > best_score:
                    best, best_score, ties = c, score, 1
                elif random_ties and score == best_score:
                    ties += 1  # reservoir sampling keeps each tied child with prob 1/ties
                    if np.random.random() * ties < 1.0:  # noqa: NPY002 (Numba's RNG)
                        best = c
            child = children[b, node, best]
            if child < 0:
                parents[b], branches[b], depths[b] = node, best, depth
                break
            node, parent_q = child, mean_q
            depth += 1
            path[b, depth] = node
    return parents, branches, depths


@numba.njit(cache=True)
def expand(children, prior, parent, action, depth, reward, parents, branches, new_node,
           new_reward, new_prior):
    """Attach node ``new_node`` under (parents[b], branches[b]) in every tree b."""
    for b in range(children.shape[0]):
        p = parents[b]
        children[b, p, branches[b]] = new_node
        parent[b, new_node] = p
        action[b, new_node] = branches[b]
        depth[b, new_node] = depth[b, p] + 1
        reward[b, new_node] = new_reward[b]
        prior[b, new_node] = new_prior[b]


@numba.njit(cache=True)
def backup(visits, value_sum, reward, parent, min_max, leaf, value, gamma):
    """Add the leaf's value to every node on its path to the root, discounting through
    the edge rewards, and widen each tree's Q range."""
    for b in range(visits.shape[0]):
        node, g = leaf, value[b]
        while node >= 0:
            value_sum[b, node] += g
            visits[b, node] += 1
            if node != 0:
                q = _q(visits, value_sum, reward, b, node, gamma)
                min_max[b, 0] = min(min_max[b, 0], q)
                min_max[b, 1] = max(min_max[b, 1], q)
            g = reward[b, node] + gamma * g
            node = parent[b, node]


@numba.njit(cache=True)
def seed_numba(seed):
    """Numba keeps its own RNG state, seeded only from inside compiled code."""
    np.random.seed(seed)  # noqa: NPY002
