"""Batched MuZero-style search (SPEC §6): B trees, one batched model call per simulation.

    result = run_search(model, root, SearchConfig(num_simulations=50), rng)
    actions = result.select_actions(rng, temperature=0.25)   # or greedy=True
    targets = result.policy(temperature=0.25)

The search only sees the ``SearchModel`` interface: the root evaluation it is given, and
``model.expand`` for each new node. Discrete search uses the A actions as children with
the model's prior; sampled search (continuous actions) uses the K actions the model drew
at each node, with a uniform prior.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from comet.mcts import tree as T


@dataclass
class NodeEval:
    """A model's evaluation of B new nodes: value (B,), reward of the edge in (B,),
    prior over C children (B, C) (probabilities), and for sampled search the children's
    actions (B, C, A)."""

    value: np.ndarray
    prior: np.ndarray
    reward: np.ndarray | None = None
    child_actions: np.ndarray | None = None


class SearchModel(Protocol):
    def expand(self, parents: np.ndarray, actions: np.ndarray, paths: np.ndarray,
               depths: np.ndarray, new_node: int) -> NodeEval:
        """Evaluate the child reached from node ``parents[b]`` of tree b by ``actions[b]``
        (a branch index for discrete search, an action vector (B, A) for sampled search).
        ``paths[b, :depths[b] + 1]`` are the nodes root..parent; the new node's index is
        ``new_node`` in every tree (so the model can keep per-node state)."""
        ...


@dataclass
class SearchConfig:
    num_simulations: int = 50
    discount: float = 0.997
    c1: float = 1.25
    c2: float = 19652.0
    dirichlet_alpha: float = 0.3
    dirichlet_weight: float = 0.25  # root exploration noise; set add_noise=False to evaluate
    value_delta: float = 0.01  # floor on the Q range used for normalisation
    random_ties: bool = True
    num_sampled_actions: int = 20  # continuous actions: Sampled MuZero's K per node

    def __post_init__(self):
        if self.num_simulations < 1:
            raise ValueError(f"num_simulations must be >= 1, got {self.num_simulations}")
        if not 0 < self.discount <= 1:
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")
        if not 0 <= self.dirichlet_weight <= 1 or self.dirichlet_alpha <= 0:
            raise ValueError("dirichlet_weight must be in [0, 1] and dirichlet_alpha > 0")
        if self.num_sampled_actions < 1:
            raise ValueError(f"num_sampled_actions must be >= 1, got {self.num_sampled_actions}")


@dataclass
class SearchResult:
    tree: T.Tree
    child_actions: np.ndarray | None  # (B, N, C, A) for sampled search
    network_value: np.ndarray  # (B,) the model's value at the roots, before any search
    network_prior: np.ndarray  # (B, C) its prior over the legal children, before root noise
    discount: float

    @property
    def root_visits(self) -> np.ndarray:
        """(B, C) visit counts of the root's children."""
        t = self.tree
        child = t.children[:, 0]
        visits = np.take_along_axis(t.visits, np.maximum(child, 0), axis=1)
        return np.where(child >= 0, visits, 0)

    @property
    def root_value(self) -> np.ndarray:
        return self.tree.value_sum[:, 0] / self.tree.visits[:, 0]

    @property
    def root_actions(self) -> np.ndarray | None:
        """(B, K, A) the root's sampled actions (sampled search only)."""
        return None if self.child_actions is None else self.child_actions[:, 0]

    def policy(self, temperature: float = 1.0) -> np.ndarray:
        """Visit distribution N^(1/T) / sum N^(1/T) over the root's children (B, C)."""
        return visit_policy(self.root_visits, temperature)

    def completed_q_policy(self, c_visit: float = 50.0, c_scale: float = 0.1) -> np.ndarray:
        """Gumbel MuZero's improved policy softmax(log prior + sigma(completed Q)) (B, C):
        a policy target that moves away from the prior as far as the searched Q values
        say, where visit counts of a few simulations mostly repeat the prior. Visited
        children keep Q = r + gamma * V; unvisited ones take the mixed value
        (v + N / sum_visited(p) * sum_visited(p * q)) / (1 + N); the completed Qs are
        min-max rescaled over the legal children and sigma(q) = (c_visit + max n) *
        c_scale * q (Danihelka et al. 2022)."""
        q = self.tree.root_q(self.discount)
        visits = self.root_visits.astype(np.float64)
        visited = visits > 0
        prior, legal = self.network_prior, self.tree.legal
        seen_prior = np.where(visited, prior, 0.0).sum(axis=1)
        seen_q = np.where(visited, prior * np.nan_to_num(q), 0.0).sum(axis=1)
        total = visits.sum(axis=1)
        mean_q = seen_q / np.where(seen_prior > 0, seen_prior, 1.0)
        mixed = (self.network_value + total * mean_q) / (1.0 + total)
        completed = np.where(visited, q, mixed[:, None])
        lo = np.where(legal, completed, np.inf).min(axis=1, keepdims=True)
        hi = np.where(legal, completed, -np.inf).max(axis=1, keepdims=True)
        completed = (completed - lo) / np.maximum(hi - lo, 1e-8)
        sigma = (c_visit + visits.max(axis=1, keepdims=True)) * c_scale * completed
        with np.errstate(divide="ignore"):
            logits = np.where(legal, np.log(prior) + sigma, -np.inf)
        logits -= logits.max(axis=1, keepdims=True)
        weights = np.exp(logits)
        return weights / weights.sum(axis=1, keepdims=True)

    def select_actions(self, rng: np.random.Generator | None = None, temperature: float = 1.0,
                       greedy: bool = False) -> np.ndarray:
        """Branches (B,): argmax of visits (ties to the lowest index) when greedy,
        else sampled from the visit distribution with ``temperature``."""
        if greedy:
            return self.root_visits.argmax(axis=1)
        if rng is None:
            raise ValueError("sampling actions needs an rng (or greedy=True)")
        probs = self.policy(temperature)
        u = rng.random((len(probs), 1))
        return np.minimum((probs.cumsum(axis=1) < u).sum(axis=1), probs.shape[1] - 1)


def visit_policy(visits: np.ndarray, temperature: float) -> np.ndarray:
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    visits = visits.astype(np.float64)
    # N^(1/T) computed relative to the largest count, so small T does not overflow
    scaled = np.where(visits > 0, visits / np.maximum(visits.max(axis=1, keepdims=True), 1), 0)
    weights = scaled ** (1.0 / temperature)
    total = weights.sum(axis=1, keepdims=True)
    return np.where(total > 0, weights / np.where(total > 0, total, 1), 0)


def _masked_prior(prior: np.ndarray, legal: np.ndarray) -> np.ndarray:
    prior = np.where(legal, prior, 0.0)
    total = prior.sum(axis=1, keepdims=True)
    uniform = legal / np.maximum(legal.sum(axis=1, keepdims=True), 1)
    return np.where(total > 0, prior / np.where(total > 0, total, 1), uniform)


def run_search(model: SearchModel, root: NodeEval, config: SearchConfig,
               rng: np.random.Generator | None = None, legal: np.ndarray | None = None,
               add_noise: bool = True) -> SearchResult:
    """Search from B roots already evaluated by the model (``root``). ``legal`` (B, C)
    masks the root's children; ``add_noise`` mixes Dirichlet noise into the root prior
    (collection) and needs ``rng``, which also seeds the tie-breaking."""
    prior = np.asarray(root.prior, dtype=np.float64)
    batch, num_children = prior.shape
    legal = np.ones((batch, num_children), bool) if legal is None else np.asarray(legal, bool)
    if legal.shape != prior.shape or not legal.any(axis=1).all():
        raise ValueError("legal must be (B, C) with at least one legal action per root")
    needs_rng = add_noise or config.random_ties
    if needs_rng and rng is None:
        raise ValueError("run_search needs an rng for root noise and random tie-breaking")
    if config.random_ties:
        T.seed_numba(int(rng.integers(2**31)))
    num_nodes = config.num_simulations + 1
    tree = T.Tree.empty(batch, num_nodes, num_children)
    tree.legal[:] = legal
    prior = network_prior = _masked_prior(prior, legal)
    if add_noise and config.dirichlet_weight > 0:
        noise = rng.gamma(config.dirichlet_alpha, size=prior.shape) * legal
        noise /= noise.sum(axis=1, keepdims=True)
        prior = (1 - config.dirichlet_weight) * prior + config.dirichlet_weight * noise
    tree.prior[:, 0] = prior
    child_actions = None
    if root.child_actions is not None:
        child_actions = np.zeros((batch, num_nodes) + root.child_actions.shape[1:], np.float32)
        child_actions[:, 0] = root.child_actions
    T.backup(tree.visits, tree.value_sum, tree.reward, tree.parent, tree.min_max, 0,
             np.asarray(root.value, np.float64), config.discount)

    path = np.full((batch, num_nodes), -1, np.int32)
    rows = np.arange(batch)
    for sim in range(config.num_simulations):
        parents, branches, depths = T.select(
            tree.children, tree.prior, tree.legal, tree.visits, tree.value_sum, tree.reward,
            tree.min_max, config.c1, config.c2, config.discount, config.value_delta,
            config.random_ties, path)
        actions = branches if child_actions is None else child_actions[rows, parents, branches]
        new_node = sim + 1
        out = model.expand(parents, actions, path, depths, new_node)
        reward = np.zeros(batch) if out.reward is None else np.asarray(out.reward, np.float64)
        T.expand(tree.children, tree.prior, tree.parent, tree.action, tree.depth, tree.reward,
                 parents, branches, new_node, reward, np.asarray(out.prior, np.float64))
        if child_actions is not None:
            child_actions[:, new_node] = out.child_actions
        T.backup(tree.visits, tree.value_sum, tree.reward, tree.parent, tree.min_max, new_node,
                 np.asarray(out.value, np.float64), config.discount)
    return SearchResult(tree, child_actions, np.asarray(root.value, np.float64), network_prior,
                        config.discount)
