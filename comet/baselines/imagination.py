"""What the Dreamer-style baselines (OCDreamer, SOLD) share: learning an actor and a
critic in imagined rollouts of a world model (DreamerV3's returns, weights, return
scale, two-hot critic with a slow EMA critic), the optimiser steps, and the trainer
that run.py's replay loop and ``comet eval`` drive."""

from __future__ import annotations

import contextlib
import copy
from abc import ABC, abstractmethod

import numpy as np
import torch
from torch import nn

from comet.baselines.dreamer_math import ReturnScale, SymlogTwoHot, lambda_returns
from comet.baselines.sequence_replay import records, sample_chunks
from comet.errors import CometError, NonFiniteError
from comet.train.buffer import ReplayBuffer
from comet.train.config import TrainConfig
from comet.train.networks import action_shape


@contextlib.contextmanager
def frozen(*modules: nn.Module):
    """No parameter gradients for ``modules`` inside (gradients still flow through them)."""
    params = [p for m in modules for p in m.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def adam(modules, lr: float) -> torch.optim.Adam:
    params = [p for m in modules for p in m.parameters()]
    # the fused kernel: one pass over all parameters instead of a loop of small ops
    fused = all(p.device.type in ("cpu", "cuda") for p in params)
    return torch.optim.Adam(params, lr=lr, eps=1e-8, fused=fused)


class ImaginationLearner:
    """Optimisers for the world model (``world_model()`` of the net), actor and critic,
    the slow critic, the return scale and the step count. ``s``: the algorithm's config
    section (discount, return_lambda, *_lr, entropy, slow_critic_decay,
    return_scale_decay, bins)."""

    def __init__(self, net: nn.Module, s, device):
        self.net, self.s, self.device = net, s, device
        self.slow_critic = copy.deepcopy(net.critic).requires_grad_(False)
        self.model_opt = adam(net.world_model(), s.model_lr)
        self.actor_opt = adam([net.actor], s.actor_lr)
        self.critic_opt = adam([net.critic], s.critic_lr)
        self.return_scale = ReturnScale(s.return_scale_decay)
        self.two_hot = SymlogTwoHot(s.bins, device=device)
        self.steps = 0

    def apply(self, loss: torch.Tensor, opt, modules, clip: float, name: str) -> float:
        """One optimiser step on ``loss`` -> the gradient norm before clipping."""
        if not torch.isfinite(loss):  # before any update: the weights stay as they were
            raise NonFiniteError(f"the {name} loss went non-finite at gradient step "
                                 f"{self.steps}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        norm = nn.utils.clip_grad_norm_([p for m in modules for p in m.parameters()], clip)
        opt.step()
        return float(norm)

    def returns(self, rewards, continues, values, start_continues):
        """Imagined (H, N) rewards and continues of steps t -> t+1, (H+1, N) values ->
        (lambda-returns, weights, return scale). A step's weight is how far the imagined
        episode is still going: the start's continue flag times discount x continue of
        each step before it."""
        s = self.s
        returns = lambda_returns(rewards, continues, values, s.discount, s.return_lambda)
        weight = torch.cumprod(torch.cat([start_continues[None], s.discount * continues[:-1]]),
                               0).detach()
        return returns, weight, self.return_scale.update(returns)

    def update_critic(self, logits_of, returns: torch.Tensor, weight: torch.Tensor,
                      clip: float) -> tuple[float, float]:
        """Two-hot regression of ``logits_of(critic)`` (H, N, bins) to the returns and to
        the slow critic's values, then the slow critic's EMA step -> (loss, grad norm)."""
        logits = logits_of(self.net.critic)
        with torch.no_grad():
            slow = self.two_hot.mean(logits_of(self.slow_critic))
        loss = (weight * (self.two_hot.loss(logits, returns.detach())
                          + self.two_hot.loss(logits, slow))).mean()
        norm = self.apply(loss, self.critic_opt, [self.net.critic], clip, "critic")
        with torch.no_grad():
            for slow_p, p in zip(self.slow_critic.parameters(), self.net.critic.parameters(),
                                 strict=True):
                slow_p.lerp_(p, 1 - self.s.slow_critic_decay)
        return loss.item(), norm

    def finish(self, metrics: dict, loss, actor_loss, critic_loss: float, scale, returns,
               entropy) -> dict[str, float]:
        """The end of a gradient step: counted, the net back in eval mode, its metrics."""
        self.steps += 1
        self.net.eval()
        return metrics | {"loss": loss.item(), "actor_loss": actor_loss.item(),
                          "critic_loss": critic_loss, "return_scale": scale.item(),
                          "imagined_return": returns.mean().item(),
                          "policy_entropy": entropy.mean().item()}

    def state_dict(self) -> dict:
        return {"slow_critic": self.slow_critic.state_dict(),
                "model_opt": self.model_opt.state_dict(),
                "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(),
                "return_scale": self.return_scale.state_dict(), "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.slow_critic.load_state_dict(state["slow_critic"])
        self.model_opt.load_state_dict(state["model_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.return_scale.load_state_dict(state["return_scale"])
        self.steps = int(state["steps"])


class ImaginationTrainer(ABC):
    """What a run of a Dreamer-style baseline needs, built from a TrainConfig; the face
    run.py's replay loop and ``comet eval`` use (collector, evaluator, buffer, ready,
    train_step, state_dict, load_state_dict, evaluate, close). A subclass names its
    config ``section`` and builds its net, learner and acting loop in ``build``."""

    name = ""
    section = ""

    def __init__(self, config: TrainConfig, fit_slots: bool = True):
        from comet.train.run import start_trainer

        self.config = c = config
        self.s = getattr(c, self.section)
        self.device, self.envs, self.eval_envs, self.states = start_trainer(c, fit_slots)
        try:
            if len(self.states.shape) != 2:
                raise CometError(f"{self.name} models slot tables (K, D); this task's states "
                                 f"have shape {self.states.shape}")
            try:
                continuous, n = action_shape(self.envs.single_action_space)
            except ValueError as e:
                raise CometError(str(e)) from e
            self.net, self.learner, actor = self.build(self.states.shape[1], n, continuous)
        except BaseException:
            self.close()
            raise
        self.net.eval()
        self.buffer = ReplayBuffer(c.replay.capacity)
        self.collector = actor(self.envs, self.states, self.net, self.device,
                               c.replay.segment_length, record=True, seed=c.seed)
        self.evaluator = actor(self.eval_envs, self.states, self.net, self.device,
                               seed=c.seed + 10_000)
        self.rng = np.random.default_rng(c.seed)
        self.counters = {"env_steps": 0, "episodes": 0, "grad_steps": 0}

    @abstractmethod
    def build(self, slot_dim: int, num_actions: int, continuous: bool):
        """-> (net, learner, acting-loop class)."""

    def ready(self) -> bool:
        return records(self.buffer) >= self.s.batch_length

    def train_step(self) -> dict[str, float]:
        return self.learner.step(sample_chunks(self.buffer, self.rng, self.s.batch_size,
                                               self.s.batch_length))

    def state_dict(self) -> dict:
        return {"net": self.net.state_dict(), "learner": self.learner.state_dict(),
                "slots": self.states.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        try:
            self.net.load_state_dict(state["net"])
            self.learner.load_state_dict(state["learner"])
            self.states.load_state_dict(state["slots"])
        except (RuntimeError, KeyError, ValueError) as e:
            raise CometError(f"checkpoint does not fit this config: {e}") from e
        torch.set_rng_state(state["torch_rng"])

    def evaluate(self, episodes: int | None = None, progress: bool = False,
                 desc: str = "eval") -> dict[str, float]:
        from comet.train.run import evaluate_with_bar

        self.net.eval()
        return evaluate_with_bar(self.evaluator, episodes or self.config.eval.episodes,
                                 progress, desc)

    def close(self) -> None:
        self.envs.close()
        self.eval_envs.close()
