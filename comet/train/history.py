"""The one builder of a search root's input: each environment's own recent (state,
action) blocks, left-padded to the context length (``WorldModel.initial_inference``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def left_padded(histories: Sequence[tuple[Sequence, Sequence, np.ndarray]], context_length: int,
                action_shape: tuple[int, ...], action_dtype) -> tuple[np.ndarray, ...]:
    """``histories``: per root (its earlier states, the actions taken after each, its
    current state), at most context_length - 1 earlier blocks. Returns states (N, C, ...),
    actions (N, C-1, ...) and lengths (N,) (real blocks per row), padding on the left."""
    c = context_length
    current = histories[0][2]
    states = np.zeros((len(histories), c) + current.shape, current.dtype)
    actions = np.zeros((len(histories), c - 1) + tuple(action_shape), action_dtype)
    lengths = np.zeros(len(histories), np.int64)
    for i, (past_states, past_actions, now) in enumerate(histories):
        p = len(past_states)
        if p >= c or len(past_actions) != p:
            raise ValueError(f"a root needs at most {c - 1} earlier blocks, each with its "
                             f"action; got {p} states and {len(past_actions)} actions")
        if p:
            states[i, c - 1 - p:c - 1] = np.asarray(past_states)
            actions[i, c - 1 - p:] = np.asarray(past_actions)
        states[i, -1] = now
        lengths[i] = p + 1
    return states, actions, lengths
