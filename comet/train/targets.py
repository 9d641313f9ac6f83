"""n-step value targets (SPEC §7):

    z_t = sum_{i<n} gamma^i r_{t+i} + gamma^n V_target(x_{t+n}),   n = min(td_steps, T - t)

within a segment of T steps; the bootstrap term is dropped when the segment ended the
episode at t + n (a terminal state has value 0). A segment cut before the episode ended
bootstraps from its last state, so targets never read past what the buffer holds.
"""

from __future__ import annotations

import numpy as np


def n_step_targets(rewards: np.ndarray, terminated: bool, start: int, horizon: int,
                   td_steps: int, discount: float):
    """For steps start..start+horizon-1 of one segment with T = len(rewards) steps:
    (n-step reward sums, bootstrap block index relative to ``start``, bootstrap
    discount, valid mask), each (horizon,). The target is sums + discount * V[index]."""
    t_len = len(rewards)
    sums = np.zeros(horizon)
    index = np.zeros(horizon, np.int64)
    scale = np.zeros(horizon)
    valid = np.zeros(horizon, bool)
    powers = discount ** np.arange(td_steps)
    for t in range(horizon):
        j = start + t
        if j >= t_len:
            continue
        n = min(td_steps, t_len - j)
        sums[t] = float(np.dot(powers[:n], rewards[j:j + n]))
        index[t] = t + n
        scale[t] = 0.0 if (terminated and j + n == t_len) else discount**n
        valid[t] = True
    return sums, index, scale, valid
