"""The world model behind the search's ``SearchModel`` interface, with per-node context.

Every node's network call sees its tree's root context (the environment's own real
history, up to the inference context length, then the root's slots) followed by the
blocks along the path root -> node. Each node keeps the 2K tokens its expansion added
(the parent's K action tokens for the chosen action, then its own K predicted slot
tokens) as a KV chunk, so expanding a node gathers root context + the path's chunks and
computes one new block.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
import torch
import torch.fx.experimental._config as shape_config

from comet.errors import CometError, NonFiniteError
from comet.mcts.search import NodeEval
from comet.model.masks import ACTION, SLOT, TokenMeta
from comet.model.transformer import Context
from comet.model.world_model import Prediction, WorldModel


def _check_finite(**arrays: np.ndarray) -> None:
    """A NaN or infinity the network predicts would steer the search arbitrarily (argmax
    and sampling of NaN visits): stop with what went non-finite."""
    bad = [name for name, x in arrays.items() if not np.isfinite(x).all()]
    if bad:
        raise NonFiniteError(f"the world model's predicted {' and '.join(bad)} went "
                             f"non-finite in the search (its weights, after the last "
                             f"gradient step, are no longer usable)")


# Without this, a batch size that equals another marked size (the root's token count,
# the path's length) at the first call shares its symbol: a call where they differ
# would compile again. (With it, 8 size symbols pass per call; duck sizing, 3 symbols
# against 15 when the stores were lists of tensors, measured no faster:
# docs/lab/2026-12-23_session32.md.)
_NO_DUCK_SHAPES = shape_config.patch(use_duck_shape=False)


def _compiled(fn, device: torch.device):
    """``fn`` through torch.compile, one graph for any batch size, root context and path
    length: only those sizes are marked dynamic (``WorldModelSearch`` marks them), so the
    compiled call passes a few size symbols instead of one per dimension. On a CPU its
    wrapper is C++ (1.15x the search, measured: docs/decisions.md, "Speed")."""
    options = {"cpp_wrapper": True} if device.type == "cpu" else {}
    compiled = torch.compile(fn, options=options)

    def call(*args):
        with _NO_DUCK_SHAPES:
            return compiled(*args)
    return call


def decoded(model: WorldModel, prediction: Prediction) -> tuple[torch.Tensor, torch.Tensor]:
    """A prediction's value scalars (B,) and its policy: probabilities (B, A), or for
    continuous actions the raw (B, 2A) outputs that the policy distribution reads."""
    policy = (prediction.policy if model.config.continuous
              else torch.softmax(prediction.policy, -1))
    return model.value_scalar(prediction.value), policy


class Expansion(NamedTuple):
    """What the network computes for one expansion of B nodes: next slots (B, K, D),
    reward and value scalars (B,), the policy (see ``decoded``), and the new node's KV
    chunk: every layer's keys and values (B, layers, 2, heads, 2K, d) and the chunk's
    blocks (B, 2K)."""

    next_slots: torch.Tensor
    reward: torch.Tensor
    value: torch.Tensor
    policy: torch.Tensor
    chunk: torch.Tensor
    block: torch.Tensor


def expansion(model: WorldModel, root_kv: torch.Tensor, root_meta: torch.Tensor,
              chunk_kv: torch.Tensor, chunk_block: torch.Tensor, kind: torch.Tensor,
              index: torch.Tensor, node_slots: torch.Tensor, path: torch.Tensor,
              parents: torch.Tensor, action: torch.Tensor) -> Expansion:
    """The network's whole share of one expansion, a pure function of a few tensors so
    that one compiled graph holds it and a call passes few sizes: each row's root context
    (``root_kv`` (layers, 2, B, heads, T, d), ``root_meta`` (4, B, T): kind, block, slot
    index, validity) joined with the chunks of the nodes after the root on its ``path``
    (B, P; -1 past its end), the recurrent step from the parents' slots with ``action``,
    and the decoded outputs. The per-node stores (see ``WorldModelSearch.root``) are
    read, not written."""
    b, p = path.shape
    rows = torch.arange(b, device=path.device)[:, None]
    valid = path >= 0
    nodes = path.clamp(min=0)
    layers, width = root_kv.shape[0], kind.shape[0]
    # (B, P, layers, 2, heads, 2K, d) -> (layers, 2, B, heads, P * 2K, d)
    chunks = chunk_kv[rows, nodes].permute(2, 3, 0, 4, 1, 5, 6)
    kv = chunks.reshape(*chunks.shape[:4], -1, chunks.shape[-1])
    meta = TokenMeta(kind.repeat(p).expand(b, -1), chunk_block[rows, nodes].reshape(b, -1),
                     index.repeat(p).expand(b, -1),
                     valid[:, :, None].expand(-1, -1, width).reshape(b, -1))
    root = Context([root_kv[i, 0] for i in range(layers)], [root_kv[i, 1] for i in range(layers)],
                   TokenMeta(root_meta[0], root_meta[1], root_meta[2], root_meta[3].bool()))
    joined = Context.cat([root, Context([kv[i, 0] for i in range(layers)],
                                        [kv[i, 1] for i in range(layers)], meta)])
    dynamics, prediction, context = model.recurrent_inference(
        joined, node_slots[rows[:, 0], parents], action)
    new = context.tail(width)
    chunk = torch.stack([torch.stack([k, v], dim=1) for k, v in zip(new.keys, new.values,
                                                                     strict=True)], dim=1)
    value, policy = decoded(model, prediction)
    return Expansion(dynamics.next_slots, model.reward_scalar(dynamics.reward), value, policy,
                     chunk, new.meta.block)


def _mark_dynamic(tensor: torch.Tensor, *dims: int) -> torch.Tensor:
    """Marks sizes that vary between calls; ``maybe_``: a size of 1 (one environment)
    is compiled as a constant instead of raising."""
    for dim in dims:
        torch._dynamo.maybe_mark_dynamic(tensor, dim)
    return tensor


class WorldModelSearch:
    def __init__(self, model: WorldModel, num_simulations: int, num_sampled_actions: int = 20,
                 generator: torch.Generator | None = None, compile: bool = False):
        """``num_sampled_actions`` (K of Sampled MuZero) and ``generator`` (for drawing
        them) matter for continuous actions only. ``compile``: the network's share of an
        expansion (``expansion``) through ``torch.compile`` (one graph for every batch
        size and path depth; the first search compiles it)."""
        self.model = model
        self.device = next(model.parameters()).device
        # an expansion is ~100 small operations: compiled, their dispatch and Python go
        self.compiled = compile
        self.expansion = (_compiled(functools.partial(expansion, model), self.device)
                          if compile else functools.partial(expansion, model))
        self.num_nodes = num_simulations + 1
        self.num_sampled = num_sampled_actions
        self.generator = generator
        k = model.config.num_slots
        self.chunk_width = 2 * k
        self.chunk_kind = torch.tensor([ACTION] * k + [SLOT] * k, device=self.device)
        self.chunk_index = torch.arange(k, device=self.device).repeat(2)

    @torch.inference_mode()
    def root(self, slots: torch.Tensor, actions: torch.Tensor | None = None,
             lengths: torch.Tensor | None = None) -> NodeEval:
        """Evaluate B roots from their histories (see ``WorldModel.initial_inference``)
        and reset the node storage. Returns the roots' evaluation for ``run_search``."""
        slots = slots.to(self.device)
        actions = None if actions is None else actions.to(self.device)
        prediction, ctx = self.model.initial_inference(slots, actions, lengths)
        m = ctx.meta
        self.root_kv = _mark_dynamic(torch.stack([torch.stack([k, v]) for k, v in zip(
            ctx.keys, ctx.values, strict=True)]), 2, 4)  # (layers, 2, B, heads, T, d)
        self.root_meta = _mark_dynamic(torch.stack([m.kind, m.block, m.index, m.valid.long()]),
                                       1, 2)
        # the deepest root's block count, for the position check of every expansion
        self.root_blocks = slots.shape[1] if lengths is None else int(torch.as_tensor(
            lengths).max())
        b, n = slots.shape[0], self.num_nodes
        # per node: its slots, and the KV chunk of the 2K tokens its expansion added
        self.node_slots = _mark_dynamic(slots.new_zeros((b, n) + slots.shape[2:]), 0)
        self.node_slots[:, 0] = slots[:, -1]
        kv = self.root_kv
        self.chunk_kv = _mark_dynamic(kv.new_zeros(
            (b, n, kv.shape[0], 2, kv.shape[3], self.chunk_width, kv.shape[5])), 0)
        self.chunk_block = _mark_dynamic(
            torch.zeros((b, n, self.chunk_width), dtype=torch.long, device=self.device), 0)
        return self._node_eval(*decoded(self.model, prediction))

    @torch.inference_mode()
    def expand(self, parents, actions, paths, depths, new_node) -> NodeEval:
        depth = int(depths.max())
        needed = self.root_blocks + depth + 1
        if needed > self.model.config.max_blocks:
            raise ValueError(f"a search path needs {needed} block positions, past the model's "
                             f"max_blocks={self.model.config.max_blocks} (size it for the "
                             f"context plus the simulations)")
        # Compiled, the path has at least two columns (the missing nodes masked out):
        # torch.compile treats sizes 0 and 1 as constants, so every depth then shares
        # one graph, for up to 4K masked keys to attend over at depths 0 and 1.
        columns = max(depth, 2) if self.compiled else depth
        path = torch.as_tensor(paths[:, 1:columns + 1], device=self.device).long()
        if self.model.config.continuous:
            action = torch.as_tensor(actions, device=self.device, dtype=torch.float32)
        else:
            action = torch.as_tensor(actions, device=self.device).long()
        try:
            out = self.expansion(self.root_kv, self.root_meta, self.chunk_kv, self.chunk_block,
                                 self.chunk_kind, self.chunk_index, self.node_slots,
                                 _mark_dynamic(path, 0, 1),
                                 _mark_dynamic(torch.as_tensor(parents, device=self.device)
                                               .long(), 0), _mark_dynamic(action, 0))
        except torch._dynamo.exc.BackendCompilerFailed as e:
            raise CometError(f"torch.compile could not build the search's network step "
                             f"({type(e.inner_exception).__name__}: {e.inner_exception}); "
                             f"on a CPU it needs a C++ compiler. Train with compile=false") from e
        self.node_slots[:, new_node] = out.next_slots
        self.chunk_kv[:, new_node] = out.chunk
        self.chunk_block[:, new_node] = out.block
        node = self._node_eval(out.value, out.policy)
        node.reward = out.reward.cpu().numpy()
        _check_finite(reward=node.reward)
        return node

    def _node_eval(self, value: torch.Tensor, policy: torch.Tensor) -> NodeEval:
        """The node's value and prior (or sampled actions) from ``decoded`` outputs,
        checked finite: a NaN policy gives a NaN prior and NaN sampled actions, so those
        arrays tell."""
        value = value.cpu().numpy()
        if not self.model.config.continuous:
            out = NodeEval(value, policy.cpu().numpy())
            _check_finite(value=value, policy=out.prior)
            return out
        dist = self.model.policy_distribution(policy)
        child_actions = dist.sample(self.num_sampled, self.generator).transpose(0, 1)
        b = value.shape[0]
        out = NodeEval(value, np.full((b, self.num_sampled), 1.0 / self.num_sampled),
                       child_actions=child_actions.cpu().numpy())
        _check_finite(value=value, policy=out.child_actions)
        return out
