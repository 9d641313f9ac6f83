"""Replay of game segments (SPEC §7). The buffer stores what the learner trains on:
states (slots for COMET, raw observations for UniZero), actions, rewards and root visit
distributions; never images that a frozen encoder would redo."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comet.train.targets import n_step_targets


@dataclass
class Segment:
    """T steps of one episode: states (T+1, ...) include the state after the last step
    (the bootstrap / next-state target); ``terminated``: the last step ended the episode."""

    states: np.ndarray
    actions: np.ndarray  # (T,) int64 or (T, A) float32
    rewards: np.ndarray  # (T,)
    policies: np.ndarray  # (T, C) root visit distributions
    terminated: bool
    child_actions: np.ndarray | None = None  # (T, C, A) sampled search's root actions

    def __len__(self) -> int:
        return len(self.rewards)

    def __post_init__(self):
        t = len(self.rewards)
        if len(self.states) != t + 1 or len(self.actions) != t or len(self.policies) != t:
            raise ValueError(f"inconsistent segment: {len(self.states)} states for {t} steps")


@dataclass
class Batch:
    """B sequences of L = H + td_steps blocks starting at segment step ``start``."""

    states: np.ndarray  # (B, L, ...) (past the end: the terminal state, or zeros if cut)
    actions: np.ndarray  # (B, L[, A]) (random past the end)
    rewards: np.ndarray  # (B, H)
    policies: np.ndarray  # (B, H, C)
    mask: np.ndarray  # (B, H) step t is real
    absorbing: np.ndarray  # (B, H) step t lies past a terminated episode's end
    return_sums: np.ndarray  # (B, H) n-step reward sums
    bootstrap_index: np.ndarray  # (B, H) block whose target value completes z_t
    bootstrap_scale: np.ndarray  # (B, H) gamma^n, or 0 at an episode's end
    child_actions: np.ndarray | None  # (B, H, C, A)
    segment_ids: np.ndarray  # (B,) for writing reanalysed policies back
    starts: np.ndarray  # (B,)


class ReplayBuffer:
    def __init__(self, capacity: int):
        self.capacity = capacity
        self.segments: list[Segment] = []
        self.ids: list[int] = []  # stable ids, so reanalysis can write back
        self.next_id = 0
        self.transitions = 0
        self.added = 0  # transitions ever added: a segment's age is added - its added_at
        self.added_at: list[int] = []

    def __len__(self) -> int:
        return self.transitions

    def add(self, segment: Segment) -> None:
        if len(segment) == 0:
            return
        self.segments.append(segment)
        self.ids.append(self.next_id)
        self.next_id += 1
        self.transitions += len(segment)
        self.added += len(segment)
        self.added_at.append(self.added)
        while self.transitions > self.capacity and len(self.segments) > 1:
            self.transitions -= len(self.segments.pop(0))
            self.ids.pop(0)
            self.added_at.pop(0)

    def segment(self, segment_id: int) -> Segment | None:
        offset = segment_id - self.ids[0] if self.ids else -1
        if 0 <= offset < len(self.ids) and self.ids[offset] == segment_id:
            return self.segments[offset]
        return None

    def sample(self, rng: np.random.Generator, batch_size: int, horizon: int, td_steps: int,
               discount: float, action_sampler, td_age_steps: int = 0) -> Batch:
        """Uniform over stored transitions: a segment with probability proportional to
        its length, then a uniform start in it. ``action_sampler(n)`` draws padding actions.
        ``td_age_steps`` > 0: a segment's n-step horizon shrinks by one per that many
        transitions added since it was (down to 1), EfficientZero's off-policy correction:
        the rewards an old policy collected say less about the current one's value."""
        if not self.segments:
            raise ValueError("the replay buffer holds no finished segment yet to sample from")
        lengths = np.array([len(s) for s in self.segments])
        chosen = rng.choice(len(self.segments), size=batch_size, p=lengths / lengths.sum())
        starts = rng.integers(lengths[chosen])
        td = (td_steps if td_age_steps <= 0 else
              np.array([self.horizon(i, td_steps, td_age_steps) for i in chosen]))
        batch = self.assemble([self.segments[i] for i in chosen], starts, horizon, td_steps,
                              td, discount, action_sampler)
        batch.segment_ids = np.array([self.ids[i] for i in chosen])
        return batch

    def horizon(self, index: int, td_steps: int, td_age_steps: int) -> int:
        """The n-step horizon of the targets from stored segment ``index``."""
        if td_age_steps <= 0:
            return td_steps
        return max(1, td_steps - (self.added - self.added_at[index]) // td_age_steps)

    @staticmethod
    def assemble(segments: list[Segment], starts: np.ndarray, horizon: int, td_steps: int,
                 td: np.ndarray | int, discount: float, action_sampler) -> Batch:
        """The batch of sequences of L = horizon + td_steps blocks from ``segments[b]`` at
        step ``starts[b]``, with n-step targets of horizon ``td`` (an int or (B,), at most
        td_steps). Past a segment's end: a terminated episode's terminal state repeats
        (MuZero's absorbing state) and a cut segment's states are zeros; actions there
        are ``action_sampler``'s."""
        b, length = len(segments), horizon + td_steps
        first = segments[0]
        states = np.zeros((b, length) + first.states.shape[1:], first.states.dtype)
        actions = action_sampler(b * length)
        actions = actions.reshape((b, length) + actions.shape[1:])
        rewards = np.zeros((b, length), np.float32)
        policies = np.zeros((b, horizon) + first.policies.shape[1:], np.float32)
        child = (None if first.child_actions is None else
                 np.zeros((b, horizon) + first.child_actions.shape[1:], np.float32))
        left = np.array([len(s) for s in segments]) - starts  # steps from the start, >= 1
        for row, (seg, start) in enumerate(zip(segments, starts, strict=True)):
            n_states = min(length, left[row] + 1)
            states[row, :n_states] = seg.states[start:start + n_states]
            if seg.terminated:
                states[row, n_states:] = seg.states[-1]
            n = min(length, left[row])
            actions[row, :n] = seg.actions[start:start + n]
            rewards[row, :n] = seg.rewards[start:start + n]
            steps = min(horizon, n)
            policies[row, :steps] = seg.policies[start:start + steps]
            if child is not None:
                child[row, :steps] = seg.child_actions[start:start + steps]
        terminated = np.array([s.terminated for s in segments])
        sums, index, scale, mask = n_step_targets(rewards, left, terminated, horizon, td,
                                                  discount)
        absorbing = terminated[:, None] & (np.arange(horizon) >= left[:, None])
        return Batch(states=states, actions=actions, rewards=rewards[:, :horizon],
                     policies=policies, mask=mask, absorbing=absorbing, return_sums=sums,
                     bootstrap_index=index, bootstrap_scale=scale, child_actions=child,
                     segment_ids=np.full(b, -1), starts=np.asarray(starts))  # ids: sample's
