"""Reanalyse (SPEC §7): search stored states again with the target network and write the
new visit distributions back into the buffer, each root seeing its real history within
the segment (up to the context length)."""

from __future__ import annotations

import numpy as np
import torch

from comet.mcts import SearchConfig, run_search
from comet.mcts.world_model_search import WorldModelSearch
from comet.train.buffer import ReplayBuffer
from comet.train.history import left_padded


@torch.no_grad()
def reanalyze(buffer: ReplayBuffer, target_net, search_config: SearchConfig,
              context_length: int, policy_targets, rng: np.random.Generator,
              segments: int, device, batch_size: int = 64) -> int:
    """Re-search every step of ``segments`` segments drawn uniformly from the oldest half
    of the buffer (whose targets are stalest); returns how many policies were rewritten.
    ``policy_targets`` maps a SearchResult to its roots' targets (ActingConfig's). Sampled
    search (continuous actions) also rewrites the stored root actions."""
    if not buffer.segments:
        return 0
    oldest = max(1, len(buffer.segments) // 2)
    chosen = rng.choice(oldest, size=min(segments, oldest), replace=False)
    roots = [(int(i), t) for i in chosen for t in range(len(buffer.segments[int(i)]))]
    search = WorldModelSearch(target_net.world_model, search_config.num_simulations,
                              search_config.num_sampled_actions)
    actions_of = buffer.segments[0].actions
    written = 0
    for start in range(0, len(roots), batch_size):
        part = roots[start:start + batch_size]
        histories = []
        for i, t in part:
            seg = buffer.segments[i]
            first = max(0, t - context_length + 1)
            histories.append((seg.states[first:t], seg.actions[first:t], seg.states[t]))
        states, actions, lengths = left_padded(histories, context_length, actions_of.shape[1:],
                                               actions_of.dtype)
        tokens = target_net.encode(torch.as_tensor(states, device=device))
        root = search.root(tokens, torch.as_tensor(actions, device=device),
                           torch.as_tensor(lengths, device=device))
        result = run_search(search, root, search_config, rng, add_noise=False)
        policies = policy_targets(result)
        for row, (i, t) in enumerate(part):
            seg = buffer.segments[i]
            seg.policies[t] = policies[row]
            if seg.child_actions is not None:
                seg.child_actions[t] = result.root_actions[row]
            written += 1
    return written
