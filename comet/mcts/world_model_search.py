"""The world model behind the search's ``SearchModel`` interface, with per-node context.

Every node's network call sees its tree's root context (the environment's own real
history, up to the inference context length, then the root's slots) followed by the
blocks along the path root -> node. Each node keeps the 2K tokens its expansion added
(the parent's K action tokens for the chosen action, then its own K predicted slot
tokens) as a KV chunk, so expanding a node gathers root context + the path's chunks and
computes one new block.
"""

from __future__ import annotations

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


def _compiled(fn):
    """``fn`` through torch.compile, one graph for any batch size and context length."""
    compiled = torch.compile(fn, dynamic=True)

    def call(*args):
        # Without this, a batch size that equals the slot or head count shares its
        # symbol and is fixed with them: every other batch size would compile again.
        with shape_config.patch(use_duck_shape=False):
            return compiled(*args)
    return call


class WorldModelSearch:
    def __init__(self, model: WorldModel, num_simulations: int, num_sampled_actions: int = 20,
                 generator: torch.Generator | None = None, compile: bool = False):
        """``num_sampled_actions`` (K of Sampled MuZero) and ``generator`` (for drawing
        them) matter for continuous actions only. ``compile``: the network's expansion
        step through ``torch.compile`` (one graph for every batch size and path depth;
        the first search compiles it)."""
        self.model = model
        # an expansion is ~90 small module calls: compiled, their dispatch and Python go
        self.recurrent = (_compiled(model.recurrent_inference) if compile
                          else model.recurrent_inference)
        self.num_nodes = num_simulations + 1
        self.num_sampled = num_sampled_actions
        self.generator = generator
        self.device = next(model.parameters()).device
        k = model.config.num_slots
        self.chunk_width = 2 * k
        self.chunk_kind = torch.tensor([ACTION] * k + [SLOT] * k, device=self.device)
        self.chunk_index = torch.arange(k, device=self.device).repeat(2)
        self._patterns: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    def _pattern(self, depth: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Kinds and slot indices of ``depth`` chunks in a row (cached per depth)."""
        if depth not in self._patterns:
            self._patterns[depth] = (self.chunk_kind.repeat(depth),
                                     self.chunk_index.repeat(depth))
        return self._patterns[depth]

    @torch.inference_mode()
    def root(self, slots: torch.Tensor, actions: torch.Tensor | None = None,
             lengths: torch.Tensor | None = None) -> NodeEval:
        """Evaluate B roots from their histories (see ``WorldModel.initial_inference``)
        and reset the node storage. Returns the roots' evaluation for ``run_search``."""
        slots = slots.to(self.device)
        actions = None if actions is None else actions.to(self.device)
        prediction, ctx = self.model.initial_inference(slots, actions, lengths)
        # contiguous, as the joined contexts of deeper nodes are: one compiled graph then
        # serves every depth (a compiled function is specialised to its inputs' strides)
        self.root_context = Context([k.contiguous() for k in ctx.keys],
                                    [v.contiguous() for v in ctx.values], ctx.meta)
        # the deepest root's block count, for the position check of every expansion
        self.root_blocks = slots.shape[1] if lengths is None else int(torch.as_tensor(
            lengths).max())
        b, n = slots.shape[0], self.num_nodes
        ctx = self.root_context
        self.rows = torch.arange(b, device=self.device)
        self.node_slots = slots.new_zeros((b, n) + slots.shape[2:])
        self.node_slots[:, 0] = slots[:, -1]
        width = self.chunk_width
        self.chunk_keys = [k.new_zeros((b, n) + (k.shape[1], width, k.shape[3])) for k in ctx.keys]
        self.chunk_values = [torch.zeros_like(k) for k in self.chunk_keys]
        self.chunk_block = torch.zeros((b, n, width), dtype=torch.long, device=self.device)
        return self._node_eval(prediction)

    def _path_context(self, paths: np.ndarray, depths: np.ndarray) -> Context:
        """Root context + the chunks of the nodes after the root on each path."""
        depth = int(depths.max())
        if depth == 0:
            return self.root_context
        nodes = torch.as_tensor(paths[:, 1:depth + 1], device=self.device).long()
        valid = nodes >= 0
        nodes = nodes.clamp(min=0)
        b = nodes.shape[0]
        rows = self.rows[:, None]

        def gather(store):  # (B, N, heads, 2K, d) -> (B, heads, depth * 2K, d)
            chunks = store[rows, nodes]
            return chunks.permute(0, 2, 1, 3, 4).reshape(b, chunks.shape[2], -1, chunks.shape[4])

        kind, index = self._pattern(depth)
        meta = TokenMeta(kind.expand(b, -1), self.chunk_block[rows, nodes].reshape(b, -1),
                         index.expand(b, -1),
                         valid[:, :, None].expand(-1, -1, self.chunk_width).reshape(b, -1))
        path = Context([gather(k) for k in self.chunk_keys],
                       [gather(v) for v in self.chunk_values], meta)
        return Context.cat([self.root_context, path])

    @torch.inference_mode()
    def expand(self, parents, actions, paths, depths, new_node) -> NodeEval:
        needed = self.root_blocks + int(depths.max()) + 1
        if needed > self.model.config.max_blocks:
            raise ValueError(f"a search path needs {needed} block positions, past the model's "
                             f"max_blocks={self.model.config.max_blocks} (size it for the "
                             f"context plus the simulations)")
        parents_t = torch.as_tensor(parents, device=self.device).long()
        if self.model.config.continuous:
            action = torch.as_tensor(actions, device=self.device, dtype=torch.float32)
        else:
            action = torch.as_tensor(actions, device=self.device).long()
        context = self._path_context(paths, depths)
        try:
            dynamics, prediction, context = self.recurrent(
                context, self.node_slots[self.rows, parents_t], action)
        except torch._dynamo.exc.BackendCompilerFailed as e:
            raise CometError(f"torch.compile could not build the search's network step "
                             f"({type(e.inner_exception).__name__}: {e.inner_exception}); "
                             f"on a CPU it needs a C++ compiler. Train with compile=false") from e
        chunk = context.tail(self.chunk_width)
        self.node_slots[:, new_node] = dynamics.next_slots
        for store, new in zip(self.chunk_keys, chunk.keys, strict=True):
            store[:, new_node] = new
        for store, new in zip(self.chunk_values, chunk.values, strict=True):
            store[:, new_node] = new
        self.chunk_block[:, new_node] = chunk.meta.block
        out = self._node_eval(prediction)
        out.reward = self.model.reward_scalar(dynamics.reward).cpu().numpy()
        _check_finite(reward=out.reward)
        return out

    def _node_eval(self, prediction: Prediction) -> NodeEval:
        """The node's value and prior (or sampled actions), checked finite: a NaN policy
        gives a NaN prior and NaN sampled actions, so those arrays tell."""
        value = self.model.value_scalar(prediction.value).cpu().numpy()
        if not self.model.config.continuous:
            out = NodeEval(value, torch.softmax(prediction.policy, -1).cpu().numpy())
            _check_finite(value=value, policy=out.prior)
            return out
        dist = self.model.policy_distribution(prediction.policy)
        child_actions = dist.sample(self.num_sampled, self.generator).transpose(0, 1)
        b = value.shape[0]
        out = NodeEval(value, np.full((b, self.num_sampled), 1.0 / self.num_sampled),
                       child_actions=child_actions.cpu().numpy())
        _check_finite(value=value, policy=out.child_actions)
        return out
