"""n-step value targets (SPEC §7):

    z_t = sum_{i<n} gamma^i r_{t+i} + gamma^n V_target(x_{t+n}),   n = min(td_steps, T - t)

within a segment of T steps; the bootstrap term is dropped when the segment ended the
episode at t + n (a terminal state has value 0). A segment cut before the episode ended
bootstraps from its last state, so targets never read past what the buffer holds.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def n_step_targets(rewards: np.ndarray, left: np.ndarray, terminated: np.ndarray,
                   horizon: int, td_steps: np.ndarray | int, discount: float):
    """Targets of B sequences at once, each starting at some step of its segment.

    rewards (B, W): each sequence's rewards from its start, zero past its segment's end,
    W >= horizon + max(td_steps) - 1; left (B,): steps from the start to the segment's
    end (T - start); terminated (B,): the segment ended its episode; td_steps: n, an int
    or (B,) per sequence. Returns (n-step reward sums, bootstrap block index relative to
    the start, bootstrap discount, valid mask), each (B, horizon): the target of step t
    is sums + discount * V[index]; a step past the end has index ``left`` and discount 0."""
    td = np.broadcast_to(np.asarray(td_steps), left.shape)
    width = int(td.max())
    if rewards.shape[1] < horizon + width - 1:
        raise ValueError(f"rewards must hold horizon + td_steps - 1 = {horizon + width - 1} "
                         f"steps per sequence, got {rewards.shape[1]}")
    t = np.arange(horizon)
    valid = t < left[:, None]
    n = np.clip(np.minimum(td[:, None], left[:, None] - t), 0, None)  # 0 where not valid
    windows = sliding_window_view(rewards, width, axis=1)[:, :horizon]  # (B, H, width)
    taken = np.arange(width) < n[..., None]
    sums = (windows * discount ** np.arange(width) * taken).sum(-1)
    # past the end, the end's block: a row's indices then span only its valid steps, so
    # a pass over them (loss.bootstrap_context=bootstrap) starts at its first bootstrap block
    index = np.where(valid, t + n, left[:, None])
    ends_episode = terminated[:, None] & (t + n == left[:, None])
    scale = np.where(valid & ~ends_episode, float(discount) ** n, 0.0)
    return sums, index, scale, valid
