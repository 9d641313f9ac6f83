"""N environments acting through one batched search per step: the collector (root noise,
sampled actions, game segments written out) and the evaluator (greedy, no noise).

Each environment keeps its own history of (state, action) blocks for the search's
root context; one environment's reset never touches another's (SPEC §6, where the
authors' release shares one history across environments).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from comet.errors import NonFiniteError
from comet.mcts import SearchConfig, run_search
from comet.mcts.world_model_search import WorldModelSearch
from comet.train.buffer import Segment
from comet.train.history import left_padded
from comet.train.networks import action_shape


def check_finite(rewards: np.ndarray, obs: np.ndarray, steps: np.ndarray) -> None:
    """Stop at a NaN or infinite reward or (float) observation, naming the env copy and
    its step in the episode, before it reaches the replay buffer."""
    bad = ~np.isfinite(np.asarray(rewards, np.float64))
    if np.issubdtype(np.asarray(obs).dtype, np.floating):
        bad |= ~np.isfinite(np.asarray(obs)).reshape(len(bad), -1).all(1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise NonFiniteError(f"env copy {i} returned a non-finite reward ({rewards[i]}) or "
                             f"observation at step {int(steps[i]) + 1} of its episode")


@dataclass
class Episode:
    env: int
    ret: float
    length: int
    success: bool
    timed_out: bool = False  # ended by the time limit (truncated, not terminated)


class _SegmentBuilder:
    def __init__(self):
        self.states, self.actions, self.rewards = [], [], []
        self.policies, self.child_actions = [], []

    def __len__(self):
        return len(self.rewards)

    def close(self, last_state, terminated: bool) -> Segment:
        return Segment(np.stack(self.states + [last_state]), np.stack(self.actions),
                       np.asarray(self.rewards, np.float32), np.stack(self.policies), terminated,
                       np.stack(self.child_actions) if self.child_actions else None)


class EnvLoop(ABC):
    """N environments stepped together, their states encoded in one batch with temporal
    seeding, episodes and (when recording) segments counted out; what acts is ``act``'s
    (a search in Actor, a policy network in the baselines)."""

    def __init__(self, envs, states, context_length: int = 1, segment_length: int = 400,
                 record: bool = False, seed: int = 0):
        self.envs, self.states = envs, states
        self.context_length = context_length
        self.record = record
        self.segment_length = segment_length
        self.num_envs = envs.num_envs
        self.continuous, _ = action_shape(envs.single_action_space)
        self.rng = np.random.default_rng(seed)
        self.seed = seed
        # stored states of the current observations (after reset()), and the extractor's
        # own slots of them, which seed the next step's encoding
        self.current = self.current_raw = None

    @abstractmethod
    def act(self, greedy: bool, temperature: float):
        """-> (env actions, policy targets, root values, root child actions or None)."""

    def reset(self) -> None:
        obs, info = self.envs.reset(seed=self.seed)
        self.current, self.current_raw = self.states.encode(obs, info.get("objects"))
        self.history = [deque(maxlen=max(self.context_length - 1, 0))
                        for _ in range(self.num_envs)]
        self.builders = [_SegmentBuilder() for _ in range(self.num_envs)]
        self.returns = np.zeros(self.num_envs)
        self.lengths = np.zeros(self.num_envs, np.int64)

    def step(self, greedy: bool = False, temperature: float = 1.0):
        """Act and step every environment once. Returns (finished episodes, finished
        segments); segments only when recording."""
        if self.current is None:
            self.reset()
        env_actions, policies, _, child_actions = self.act(greedy, temperature)
        obs, rewards, terminated, truncated, info = self.envs.step(env_actions)
        check_finite(rewards, obs, self.lengths)
        done = terminated | truncated
        first = done.copy()
        new_states, new_raw = self.states.encode(obs, info.get("objects"), prev=self.current_raw,
                                                 first=first)
        final_states = None
        if done.any():
            rows = np.flatnonzero(done)
            final_obs = np.stack([info["final_obs"][i] for i in rows])
            objects = info.get("final_info", {}).get("objects")
            prev = None if self.current_raw is None else self.current_raw[
                torch.as_tensor(rows, device=self.current_raw.device)]
            final_states, _ = self.states.encode(
                final_obs, None if objects is None else objects[rows], prev=prev,
                first=np.zeros(len(rows), bool))
        episodes, segments = [], []
        for i in range(self.num_envs):
            self.returns[i] += rewards[i]
            self.lengths[i] += 1
            if self.record:
                b = self.builders[i]
                b.states.append(self.current[i])
                b.actions.append(env_actions[i])
                b.rewards.append(float(rewards[i]))
                b.policies.append(policies[i].astype(np.float32))
                if child_actions is not None:  # a sampled search's root actions
                    b.child_actions.append(child_actions[i])
            if done[i]:
                if self.record:
                    last = final_states[np.searchsorted(np.flatnonzero(done), i)]
                    segments.append(self.builders[i].close(last, bool(terminated[i])))
                    self.builders[i] = _SegmentBuilder()
                final_info = info.get("final_info", {})
                success = "is_success" in final_info and bool(final_info["is_success"][i])
                episodes.append(Episode(i, float(self.returns[i]), int(self.lengths[i]), success,
                                        bool(truncated[i] and not terminated[i])))
                self.returns[i], self.lengths[i] = 0.0, 0
                self.history[i].clear()
            else:
                self.history[i].append((self.current[i], env_actions[i]))
                if self.record and len(self.builders[i]) >= self.segment_length:
                    segments.append(self.builders[i].close(new_states[i], False))
                    self.builders[i] = _SegmentBuilder()
        self.current, self.current_raw = new_states, new_raw
        return episodes, segments

    def greedy_episodes(self, episodes: int, temperature: float = 1.0,
                        on_episode=None) -> list[Episode]:
        """``episodes`` greedy episodes from a reset, an equal number per environment (so
        short episodes are not over-counted), each environment's in the order played;
        ``on_episode()`` is called as each one counted ends (progress bars)."""
        per_env = -(-episodes // self.num_envs)
        self.reset()
        counted = np.zeros(self.num_envs, np.int64)
        finished: list[Episode] = []
        while (counted < per_env).any():
            for ep in self.step(greedy=True, temperature=temperature)[0]:
                if counted[ep.env] < per_env:
                    counted[ep.env] += 1
                    finished.append(ep)
                    if on_episode is not None and len(finished) <= episodes:
                        on_episode()
        return finished[:episodes]

    def evaluate(self, episodes: int, temperature: float = 1.0,
                 on_episode=None) -> dict[str, float]:
        """Greedy episodes (``greedy_episodes``): success rate, mean return with its
        standard error over the episodes, mean length, and the share of episodes the time
        limit ended (a deterministic policy that walks into a wall or back and forth never
        ends its episode on the contact tasks: this tells it from one that fails by
        touching the wrong object)."""
        finished = self.greedy_episodes(episodes, temperature, on_episode)
        returns = np.array([e.ret for e in finished], np.float64)
        return {"success_rate": float(np.mean([e.success for e in finished])),
                "return": float(returns.mean()),
                "return_se": float(returns.std(ddof=1) / np.sqrt(len(returns)))
                if len(returns) > 1 else 0.0,
                "length": float(np.mean([e.length for e in finished])),
                "timeout_rate": float(np.mean([e.timed_out for e in finished])),
                "episodes": len(finished)}


class RandomActor(EnvLoop):
    """A uniform random policy on the same environments and episode seeds as an
    evaluator: the baseline printed beside a run's greedy score (``comet eval
    --beside-random``, ``eval.beside_random``). Nothing is recorded, so it has no policy
    targets."""

    def act(self, greedy: bool, temperature: float):
        space, n = self.envs.single_action_space, self.num_envs
        if self.continuous:
            actions = self.rng.uniform(space.low, space.high, (n, *space.shape))
            return actions.astype(space.dtype), None, np.zeros(n), None
        return self.rng.integers(0, space.n, n), None, np.zeros(n), None


class Actor(EnvLoop):
    """COMET and UniZero: one batched search per step over every environment's root."""

    def __init__(self, envs, states, net, search_config: SearchConfig, context_length: int,
                 device, segment_length: int = 400, record: bool = True, seed: int = 0,
                 policy_targets=None, compile: bool = False):
        super().__init__(envs, states, context_length, segment_length, record, seed)
        self.net = net
        self.search_config = search_config
        self.device = device
        # SearchResult -> (B, C) recorded policy targets; the plain visit distribution unless
        # given (ActingConfig.policy_targets)
        self.policy_targets = policy_targets or (lambda result: result.policy())
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.search = WorldModelSearch(net.world_model, search_config.num_simulations,
                                       search_config.num_sampled_actions, self.generator,
                                       compile)
        # called with every step's SearchResult before acting on it (diagnostics read the
        # roots' priors, values and visits, and self.search's per-node predicted slots)
        self.on_search = None

    def root_inputs(self):
        """Left-padded histories: states (N, C, ...), actions (N, C-1[, A]), lengths (N,)."""
        histories = [([s for s, _ in past], [a for _, a in past], self.current[i])
                     for i, past in enumerate(self.history)]
        act_shape = self.envs.single_action_space.shape if self.continuous else ()
        return left_padded(histories, self.context_length, act_shape,
                           np.float32 if self.continuous else np.int64)

    @torch.no_grad()
    def act(self, greedy: bool, temperature: float):
        """One search per environment -> (env actions, visit policies, root values,
        root child actions or None)."""
        states, actions, lengths = self.root_inputs()
        tokens = self.net.encode(torch.as_tensor(states, device=self.device))
        root = self.search.root(tokens, torch.as_tensor(actions, device=self.device),
                                torch.as_tensor(lengths, device=self.device))
        result = run_search(self.search, root, self.search_config, self.rng,
                            add_noise=not greedy)
        if self.on_search is not None:
            self.on_search(result)
        slots = result.select_actions(self.rng, temperature, greedy=greedy)
        if self.continuous:
            env_actions = result.root_actions[np.arange(self.num_envs), slots]
        else:
            env_actions = slots
        return (env_actions, self.policy_targets(result), result.root_value,
                result.root_actions)
