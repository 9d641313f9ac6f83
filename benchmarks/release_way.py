"""The search run the way the authors' release runs it, for the speed comparison of
``paper_size_speed.py``: no KV cache, and each simulation makes two full passes over its
whole context (../shared/reference/authors_release_and_unizero.md §a.6). Pass 1 runs the
(state, action) blocks of the root's history and the path up to the expanded node, with
the chosen action, and reads the next slots and reward at the last block's action tokens;
pass 2 appends the predicted slots and reads policy and value there. The release keeps
at most ``window`` = 10 blocks (its ``max_blocks``); ``window=None`` keeps all of them,
and then the search equals ``WorldModelSearch``'s up to float rounding (``search_both``;
the benchmark and tests/test_release_way.py check it), which shows that both time the
same model.
"""

from __future__ import annotations

import numpy as np
import torch

from comet.mcts import SearchConfig, run_search
from comet.mcts.search import NodeEval, SearchResult
from comet.mcts.world_model_search import WorldModelSearch, _check_finite, decoded
from comet.model.masks import block_tokens
from comet.model.world_model import Dynamics, WorldModel


def full_pass_dynamics(model: WorldModel, slots: torch.Tensor, actions: torch.Tensor,
                       lengths: torch.Tensor) -> Dynamics:
    """Pass 1: left-padded blocks slots (B, T, K, D) and actions (B, T), ``lengths`` (B,)
    real blocks per row, through the whole backbone -> the last block's dynamics."""
    b, t, k, _ = slots.shape
    slot_tok = model._slot_tokens(slots)
    tokens = torch.cat([slot_tok, model._action_tokens(slot_tok, actions)], dim=2)
    meta = block_tokens(k, lengths - t, t)
    meta.valid = meta.block >= 0
    out, _ = model.backbone(model._embed(tokens.reshape(b, t * 2 * k, -1), meta), meta)
    return model._dynamics(out[:, -k:], slots[:, -1])


class ReleaseWaySearch(WorldModelSearch):
    """``WorldModelSearch``'s interface with the release's cost: nodes keep their slots
    and the action into them, and every expansion rebuilds and re-runs its context."""

    def __init__(self, model: WorldModel, num_simulations: int, window: int | None = 10):
        super().__init__(model, num_simulations)
        self.window = window

    @torch.inference_mode()
    def root(self, slots, actions=None, lengths=None) -> NodeEval:
        slots = slots.to(self.device)
        actions = None if actions is None else actions.to(self.device)
        b, length = slots.shape[:2]
        lengths = (torch.full((b,), length) if lengths is None
                   else torch.as_tensor(lengths)).long().tolist()
        # each row's real history, oldest first: (slots (L, K, D), actions (L-1,))
        self.histories = [(slots[i, length - n:], actions[i, length - n:] if n > 1
                           else slots.new_zeros((0,), dtype=torch.long))
                          for i, n in enumerate(lengths)]
        self.node_slots = slots.new_zeros((b, self.num_nodes) + slots.shape[2:])
        self.node_slots[:, 0] = slots[:, -1]
        self.node_action = torch.zeros((b, self.num_nodes), dtype=torch.long,
                                       device=self.device)
        prediction, _ = self.model.initial_inference(
            slots, actions, torch.as_tensor(lengths, device=self.device))
        return self._node_eval(*decoded(self.model, prediction))

    def _sequences(self, paths, depths, actions):
        """Each row's history + path + chosen action, cut to the window, left-padded."""
        rows = []
        for i, (hist_slots, hist_actions) in enumerate(self.histories):
            nodes = torch.as_tensor(paths[i, 1:int(depths[i]) + 1], device=self.device).long()
            s = torch.cat([hist_slots, self.node_slots[i, nodes]])
            a = torch.cat([hist_actions, self.node_action[i, nodes], actions[i:i + 1]])
            if self.window is not None:
                s, a = s[-self.window:], a[-self.window:]
            rows.append((s, a))
        t = max(len(s) for s, _ in rows)
        k_d = rows[0][0].shape[1:]
        slots = torch.zeros((len(rows), t) + k_d, device=self.device)
        acts = torch.zeros((len(rows), t), dtype=torch.long, device=self.device)
        for i, (s, a) in enumerate(rows):
            slots[i, t - len(s):], acts[i, t - len(a):] = s, a
        return slots, acts, torch.tensor([len(s) for s, _ in rows], device=self.device)

    @torch.inference_mode()
    def expand(self, parents, actions, paths, depths, new_node) -> NodeEval:
        if self.model.config.continuous:
            raise ValueError("the release-way search is written for discrete actions")
        action = torch.as_tensor(actions, device=self.device).long()
        slots, acts, lengths = self._sequences(paths, depths, action)
        dynamics = full_pass_dynamics(self.model, slots, acts, lengths)  # pass 1
        if self.window is not None and slots.shape[1] == self.window:  # drop the oldest
            slots, acts = slots[:, 1:], acts[:, 1:]
            lengths = lengths.clamp(max=slots.shape[1])
        prediction, _ = self.model.initial_inference(  # pass 2
            torch.cat([slots, dynamics.next_slots[:, None]], dim=1), acts, lengths + 1)
        self.node_slots[:, new_node] = dynamics.next_slots
        self.node_action[:, new_node] = action
        out = self._node_eval(*decoded(self.model, prediction))
        out.reward = self.model.reward_scalar(dynamics.reward).cpu().numpy()
        _check_finite(reward=out.reward)
        return out


def search_both(model: WorldModel, slots: torch.Tensor, actions: torch.Tensor,
                lengths: torch.Tensor, config: SearchConfig, window: int | None = None
                ) -> tuple[SearchResult, SearchResult]:
    """The same roots searched with the cache and the release's way (no root noise, the
    same tie-breaking stream) -> (cached result, release-way result)."""
    results = []
    for search in (WorldModelSearch(model, config.num_simulations),
                   ReleaseWaySearch(model, config.num_simulations, window)):
        root = search.root(slots, actions, lengths)
        results.append(run_search(search, root, config, np.random.default_rng(0),
                                  add_noise=False))
    return results[0], results[1]
