"""Dreamer-style training chunks from the replay buffer's episodes (comet.train.buffer:
the same storage, eviction and checkpoint format as COMET's).

Each stored episode of T steps is read as T+1 records in storage order: record p holds
the states after p steps, the action and reward that led there (zero at p = 0), whether
an episode starts there (p = 0) and whether it ended there by termination. A chunk is L
consecutive records, uniform over the buffer, and may run from one episode into the
next: ``first`` tells the world model to reset its state there, as in DreamerV3."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comet.train.buffer import ReplayBuffer


@dataclass
class Chunks:
    states: np.ndarray  # (B, L, ...)
    actions: np.ndarray  # (B, L) int64 or (B, L, A): the action that led to each record
    rewards: np.ndarray  # (B, L) what that action paid
    first: np.ndarray  # (B, L) bool: an episode starts here
    terminal: np.ndarray  # (B, L) bool: an episode terminated here (no bootstrap past it)


def records(buffer: ReplayBuffer) -> int:
    return sum(len(s) + 1 for s in buffer.segments)


def sample_chunks(buffer: ReplayBuffer, rng: np.random.Generator, batch: int, length: int
                  ) -> Chunks:
    segs = buffer.segments
    offsets = np.concatenate([[0], np.cumsum([len(s) + 1 for s in segs])])
    if offsets[-1] < length:
        raise ValueError(f"the replay buffer holds {offsets[-1]} records, fewer than one "
                         f"chunk of {length} (raise run.learning_starts)")
    first_seg = segs[0]
    states = np.zeros((batch, length) + first_seg.states.shape[1:], first_seg.states.dtype)
    actions = np.zeros((batch, length) + first_seg.actions.shape[1:], first_seg.actions.dtype)
    rewards = np.zeros((batch, length), np.float32)
    first = np.zeros((batch, length), bool)
    terminal = np.zeros((batch, length), bool)
    for row, start in enumerate(rng.integers(0, offsets[-1] - length + 1, batch)):
        i = int(np.searchsorted(offsets, start, "right")) - 1
        p, filled = int(start - offsets[i]), 0
        while filled < length:
            seg = segs[i]
            n = min(length - filled, len(seg) + 1 - p)
            out = slice(filled, filled + n)
            states[row, out] = seg.states[p:p + n]
            # record q's action and reward are step q - 1's; none before the first record
            lo = max(p, 1)
            actions[row, filled + lo - p:filled + n] = seg.actions[lo - 1:p + n - 1]
            rewards[row, filled + lo - p:filled + n] = seg.rewards[lo - 1:p + n - 1]
            first[row, filled] = p == 0
            terminal[row, filled + n - 1] = seg.terminated and p + n - 1 == len(seg)
            filled += n
            i, p = i + 1, 0
    return Chunks(states, actions, rewards, first, terminal)
