"""SOLD (SPEC §9; Mosbach et al., "SOLD: Slot Object-Centric Latent Dynamics Models for
Relational Manipulation Learning from Pixels") over the frozen extractor's slots, for
continuous actions. One gradient step:

    world model  chunks of B x L replayed frames: from the first ``start_frames``, the
                 OCVP-Seq dynamics predicts the rest autoregressively (no teacher
                 forcing; MSE to the real slots); the reward-and-continue aggregator reads
                 the real slot histories (two-hot reward, Bernoulli continue)
    imagination  from those first frames, H steps of the dynamics under the actor
    actor        lambda-returns over the imagined rewards and the critic's values,
                 divided by the return scale, gradients through the dynamics (a
                 tanh-Gaussian actor, std in [0.1, 1])
    critic       two-hot regression to the lambda-returns and to a slow (EMA) critic

The extractor is frozen, so the world model predicts slots and never decodes images
(SOLD also trains an image loss through its SAVi decoder). Frames after an episode's
start inside a chunk are left out of the losses: a rollout never crosses episodes.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from comet.baselines.imagination import ImaginationLearner, ImaginationTrainer, frozen
from comet.baselines.sequence_replay import Chunks
from comet.baselines.slot_transformers import OCVPDynamics, SlotAggregator
from comet.errors import CometError
from comet.model.squashed_gaussian import SquashedGaussian
from comet.train.actor import EnvLoop
from comet.train.config import SOLDConfig


class SOLDNet(nn.Module):
    def __init__(self, slot_dim: int, action_dim: int, s: SOLDConfig):
        super().__init__()
        self.action_dim, self.context = action_dim, s.context
        sizes = dict(dim=s.dim, heads=s.heads, ff=s.ff)
        self.dynamics = OCVPDynamics(slot_dim, action_dim, layers=s.dynamics_layers, **sizes)
        # reward logits and a continue logit from one aggregator
        self.reward = SlotAggregator(slot_dim, s.bins + 1, layers=s.head_layers, **sizes)
        self.actor = SlotAggregator(slot_dim, 2 * action_dim, layers=s.head_layers, **sizes)
        self.critic = SlotAggregator(slot_dim, s.bins, layers=s.head_layers, **sizes)
        for head in (self.reward.head, self.critic.head):  # start by predicting 0
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def world_model(self) -> list[nn.Module]:
        return [self.dynamics, self.reward]

    def policy(self, history: torch.Tensor) -> SquashedGaussian:
        """The actor on the newest ``context`` frames of (B, T, K, D) -> its last frame's."""
        mean, std = self.actor(history[:, -self.context:])[:, -1].chunk(2, -1)
        return SquashedGaussian(mean, torch.log(0.1 + 0.9 * torch.sigmoid(std)))

    def next_slots(self, history: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The frame after (B, T, K, D) under actions (B, T, A) taken at each frame."""
        return self.dynamics(history[:, -self.context:], actions[:, -self.context:])[:, -1]


def single_episode(first: torch.Tensor) -> torch.Tensor:
    """(B, L) -> (B, L) bool: frame t belongs to the episode of frame 0 (no start at
    frames 1..t)."""
    later = torch.cumsum(first[:, 1:].long(), 1) == 0
    return torch.cat([torch.ones_like(first[:, :1], dtype=torch.bool), later], 1)


class SOLDLearner(ImaginationLearner):
    def world_model_loss(self, slots, taken, rewards, continues, valid):
        net, c = self.net, self.s.start_frames
        history = slots[:, :c]
        predicted = []
        for t in range(c, slots.shape[1]):
            predicted.append(net.next_slots(history, taken[:, :t]))
            history = torch.cat([history, predicted[-1][:, None]], 1)
        predicted = torch.stack(predicted, 1)
        mask = valid[:, c:].float()
        error = ((predicted - slots[:, c:]) ** 2).sum((-1, -2))
        dynamics = (error * mask).sum() / mask.sum().clamp(min=1)
        out = net.reward(slots)
        w = valid.float()
        reward = (self.two_hot.loss(out[..., :-1], rewards) * w).sum() / w.sum()
        cont = (F.binary_cross_entropy_with_logits(out[..., -1], continues, reduction="none")
                * w).sum() / w.sum()
        return dynamics + reward + cont, {"dynamics_loss": dynamics.item(),
                                          "reward_loss": reward.item(),
                                          "cont_loss": cont.item()}

    def imagine(self, history: torch.Tensor, taken: torch.Tensor):
        """H dynamics steps under the actor from (N, C, K, D) real frames and the (N,
        C-1, A) actions taken between them -> (the whole history (N, C+H, K, D), the
        actions (N, H, A), their log-probabilities (H, N))."""
        net, actions, log_probs = self.net, taken, []
        for _ in range(self.s.imag_horizon):
            policy = net.policy(history)
            action = policy.sample(1)[0]
            log_probs.append(policy.log_prob(action))
            actions = torch.cat([actions, action[:, None]], 1)
            history = torch.cat([history, net.next_slots(history, actions)[:, None]], 1)
        return history, actions[:, taken.shape[1]:], torch.stack(log_probs)

    def step(self, chunks: Chunks) -> dict[str, float]:
        net, s, dev, c = self.net, self.s, self.device, self.s.start_frames
        net.train()
        slots = torch.as_tensor(chunks.states, device=dev).float()
        recorded = torch.as_tensor(chunks.actions, device=dev).float()
        taken = recorded[:, 1:]  # the action taken at frame t is the one record t+1 holds
        rewards = torch.as_tensor(chunks.rewards, device=dev)
        continues = 1 - torch.as_tensor(chunks.terminal, device=dev).float()
        valid = single_episode(torch.as_tensor(chunks.first, device=dev))
        loss, metrics = self.world_model_loss(slots, taken, rewards, continues, valid)
        metrics["model_grad_norm"] = self.apply(loss, self.model_opt, net.world_model(),
                                                s.grad_clip, "world model")
        # imagination from every chunk whose first frames are one episode's
        starts = valid[:, c - 1]
        if not starts.any():
            net.eval()
            return metrics | {"loss": loss.item()}
        start_cont = continues[starts, c - 1]
        with frozen(*net.world_model(), net.critic):
            history, _, log_probs = self.imagine(slots[starts, :c], taken[starts, :c - 1])
            out = net.reward(history)[:, c:]
            rewards_i = self.two_hot.mean(out[..., :-1]).T
            continues_i = (out[..., -1] > 0).float().T
            values = self.two_hot.mean(net.critic(history)[:, c - 1:]).T
        returns, weight, scale = self.returns(rewards_i, continues_i, values, start_cont)
        entropy = -log_probs
        actor_loss = -(weight * (returns / scale + s.entropy * entropy)).mean()
        metrics["actor_grad_norm"] = self.apply(actor_loss, self.actor_opt, [net.actor],
                                                s.grad_clip, "actor")
        detached = history.detach()
        critic_loss, metrics["critic_grad_norm"] = self.update_critic(
            lambda critic: critic(detached)[:, c - 1:-1].transpose(0, 1), returns, weight,
            s.grad_clip)
        return self.finish(metrics, loss, actor_loss, critic_loss, scale, returns, entropy)


class SOLDActor(EnvLoop):
    """Acts from each environment's newest ``context`` frames (its own episode's only),
    sampling the actor (greedy: tanh of its mean)."""

    def __init__(self, envs, states, net: SOLDNet, device, segment_length: int = 400,
                 record: bool = False, seed: int = 0):
        super().__init__(envs, states, 1, segment_length, record, seed)
        self.net, self.device = net, device
        self.frames: list[deque] = []

    def reset(self) -> None:
        super().reset()
        self.frames = [deque(maxlen=self.net.context) for _ in range(self.num_envs)]

    @torch.no_grad()
    def act(self, greedy: bool, temperature: float):
        actions = np.zeros((self.num_envs, self.net.action_dim), np.float32)
        for i in range(self.num_envs):
            if self.lengths[i] == 0:
                self.frames[i].clear()
            self.frames[i].append(self.current[i])
        # one actor call per history length (at most ``context`` of them)
        for length in sorted({len(f) for f in self.frames}):
            rows = [i for i, f in enumerate(self.frames) if len(f) == length]
            history = torch.as_tensor(np.stack([np.stack(self.frames[i]) for i in rows]),
                                      device=self.device).float()
            policy = self.net.policy(history)
            action = policy.mode() if greedy else policy.sample(1)[0]
            actions[rows] = action.cpu().numpy()
        return actions, np.zeros((self.num_envs, 1), np.float32), None, None


class SOLDTrainer(ImaginationTrainer):
    name, section = "SOLD", "sold"

    def build(self, slot_dim: int, num_actions: int, continuous: bool):
        if not continuous:
            raise CometError(f"SOLD is for continuous actions (as in its paper); "
                             f"{self.config.env.task} has discrete ones: use ocdreamer")
        net = SOLDNet(slot_dim, num_actions, self.s).to(self.device)
        return net, SOLDLearner(net, self.s, self.device), SOLDActor
