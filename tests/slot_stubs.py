"""Stand-ins for tests of the algorithms that act on slots: a slot "extractor" that
passes table observations through, and a vector env with gymnasium's same-step
autoreset (as the tasks' make_vector_env builds)."""

import gymnasium as gym
import numpy as np
import torch


class IdentityStates:
    """States as observed: (K, D) table observations are the stored slots."""

    needs_fit = False

    def __init__(self, shape: tuple[int, int]):
        self.shape = shape

    def encode(self, obs, info_objects=None, prev=None, first=None):
        return np.asarray(obs, np.float32), torch.zeros(len(obs), 1)


def same_step_vector(env_class, n: int) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([env_class] * n,
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def train_and_evaluate(actor_class, net, learner, vector, states, section, updates: int,
                       episodes: int = 200) -> dict[str, float]:
    """An imagination agent's loop at its smallest: each step of 4 envs collected, then
    one gradient step on chunks of ``section``'s size; -> its greedy evaluation."""
    from comet.baselines.sequence_replay import sample_chunks
    from comet.train.buffer import ReplayBuffer

    collector = actor_class(vector(4), states, net, "cpu", record=True, seed=0)
    buffer, rng = ReplayBuffer(10_000), np.random.default_rng(0)
    for _ in range(updates):
        for seg in collector.step()[1]:
            buffer.add(seg)
        if buffer.segments:
            learner.step(sample_chunks(buffer, rng, section.batch_size, section.batch_length))
    return actor_class(vector(4), states, net, "cpu", seed=100).evaluate(episodes)
