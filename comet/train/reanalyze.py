"""Reanalyse (SPEC §7): search stored states again with the target network and write the
new visit distributions back into the buffer, each root seeing its real history within
the segment (up to the context length)."""

from __future__ import annotations

import numpy as np
import torch

from comet.mcts import SearchConfig, run_search
from comet.mcts.world_model_search import WorldModelSearch
from comet.train.buffer import ReplayBuffer


@torch.no_grad()
def reanalyze(buffer: ReplayBuffer, target_net, search_config: SearchConfig, context: int,
              temperature: float, rng: np.random.Generator, segments: int, device,
              num_sampled_actions: int = 20, batch_size: int = 64) -> int:
    """Re-search every step of ``segments`` segments drawn uniformly from the oldest half
    of the buffer (whose targets are stalest); returns how many policies were rewritten.
    Sampled search (continuous actions) also rewrites the stored root actions."""
    if not buffer.segments:
        return 0
    oldest = max(1, len(buffer.segments) // 2)
    chosen = rng.choice(oldest, size=min(segments, oldest), replace=False)
    roots = [(int(i), t) for i in chosen for t in range(len(buffer.segments[int(i)]))]
    search = WorldModelSearch(target_net.world_model, search_config.num_simulations,
                              num_sampled_actions)
    written = 0
    for start in range(0, len(roots), batch_size):
        part = roots[start:start + batch_size]
        states, actions, lengths = [], [], []
        for i, t in part:
            seg = buffer.segments[i]
            first = max(0, t - context + 1)
            s = np.zeros((context,) + seg.states.shape[1:], seg.states.dtype)
            a = np.zeros((context - 1,) + seg.actions.shape[1:], seg.actions.dtype)
            n = t - first + 1
            s[context - n:] = seg.states[first:t + 1]
            a[context - n:] = seg.actions[first:t]
            states.append(s)
            actions.append(a)
            lengths.append(n)
        tokens = target_net.encode(torch.as_tensor(np.stack(states), device=device))
        root = search.root(tokens, torch.as_tensor(np.stack(actions), device=device),
                           torch.as_tensor(lengths, device=device))
        result = run_search(search, root, search_config, rng, add_noise=False)
        policies = result.policy(temperature)
        for row, (i, t) in enumerate(part):
            seg = buffer.segments[i]
            seg.policies[t] = policies[row]
            if seg.child_actions is not None:
                seg.child_actions[t] = result.root_actions[row]
            written += 1
    return written
