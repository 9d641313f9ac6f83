"""OCDreamer (SPEC §9; Ugadiarov et al., "Object-Centric Dreamer"): DreamerV3 over the
frozen extractor's slots, with an object-centric RSSM (comet/baselines/ocrssm.py) and a
graph-network actor and critic. One gradient step:

    world model  chunks of B x L replayed records -> per-slot posteriors; losses: the slot
                 vectors reconstructed (MSE), reward (two-hot symlog), continue (Bernoulli),
                 KL balancing with free nats per slot
    imagination  from every posterior state, H steps of the prior under the actor
    actor        lambda-returns over the imagined rewards and values, divided by the
                 percentile return scale; REINFORCE for discrete actions (a one-hot actor),
                 gradients through the dynamics for continuous ones (a normal actor)
    critic       two-hot regression to the lambda-returns and to a slow (EMA) critic

Acting filters each environment's slots through the same RSSM (per-environment states,
reset at an episode's start); replay, run directory, checkpoints, evaluation and metrics
are COMET's (comet/train/run.py).
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from comet.baselines.imagination import ImaginationLearner, ImaginationTrainer, frozen
from comet.baselines.ocrssm import OCRSSM, Latent, categorical_kl
from comet.baselines.sequence_replay import Chunks
from comet.baselines.slot_gnn import SlotGNN, mlp
from comet.train.actor import EnvLoop
from comet.train.config import DreamerConfig


class SlotReadout(nn.Module):
    """(..., K, F) per-slot features -> a graph network over the slots -> their mean ->
    LayerNorm, SiLU -> an MLP head (..., out): a function of the set of slots."""

    def __init__(self, feature_dim: int, out_dim: int, hidden: int, zero_output: bool = False):
        super().__init__()
        self.gnn = SlotGNN(feature_dim, hidden, hidden)
        self.head = nn.Sequential(nn.LayerNorm(hidden), nn.SiLU(),
                                  mlp(hidden, hidden, out_dim, 1))
        if zero_output:  # DreamerV3's reward and critic start by predicting 0
            nn.init.zeros_(self.head[-1][-1].weight)
            nn.init.zeros_(self.head[-1][-1].bias)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        lead = features.shape[:-2]
        pooled = self.gnn(features.reshape(-1, *features.shape[-2:])).mean(-2)
        return self.head(pooled).reshape(*lead, -1)


class OneHotPolicy:
    """Discrete actions as one-hots; 1% uniform mixed in (DreamerV3)."""

    def __init__(self, logits: torch.Tensor, unimix: float):
        probs = torch.softmax(logits, -1)
        self.probs = (1 - unimix) * probs + unimix / logits.shape[-1]
        self.log_probs = torch.log(self.probs)

    def sample(self) -> torch.Tensor:
        flat = self.probs.detach().reshape(-1, self.probs.shape[-1])
        index = torch.multinomial(flat, 1).view(self.probs.shape[:-1])
        return F.one_hot(index, self.probs.shape[-1]).to(self.probs.dtype)

    def mode(self) -> torch.Tensor:
        return F.one_hot(self.probs.argmax(-1), self.probs.shape[-1]).to(self.probs.dtype)

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        return (action * self.log_probs).sum(-1)

    def entropy(self) -> torch.Tensor:
        return -(self.probs * self.log_probs).sum(-1)


class NormalPolicy:
    """Continuous actions in [-1, 1]: a normal with a tanh mean and a std in [0.1, 1]
    (DreamerV3); samples are reparameterised (gradients through the dynamics) and
    clipped to the action box."""

    def __init__(self, out: torch.Tensor, min_std: float = 0.1, max_std: float = 1.0):
        mean, std = out.chunk(2, -1)
        self.mean = torch.tanh(mean)
        self.std = (max_std - min_std) * torch.sigmoid(std + 2.0) + min_std

    def sample(self) -> torch.Tensor:
        return (self.mean + self.std * torch.randn_like(self.mean)).clamp(-1, 1)

    def mode(self) -> torch.Tensor:
        return self.mean

    def entropy(self) -> torch.Tensor:
        return (0.5 * torch.log(2 * torch.pi * torch.e * self.std ** 2)).sum(-1)


class OCDreamerNet(nn.Module):
    def __init__(self, slot_dim: int, num_actions: int, continuous: bool, d: DreamerConfig):
        super().__init__()
        self.continuous, self.num_actions, self.unimix = continuous, num_actions, d.unimix
        self.rssm = OCRSSM(slot_dim, num_actions, d.deter, d.stoch, d.classes, d.hidden,
                           d.unimix)
        f = self.rssm.feature_dim
        self.decoder = mlp(f, d.hidden, slot_dim, 2)  # per slot
        self.reward = SlotReadout(f, d.bins, d.hidden, zero_output=True)
        self.cont = SlotReadout(f, 1, d.hidden)
        self.actor = SlotReadout(f, 2 * num_actions if continuous else num_actions, d.hidden)
        self.critic = SlotReadout(f, d.bins, d.hidden, zero_output=True)

    def world_model(self) -> list[nn.Module]:
        return [self.rssm, self.decoder, self.reward, self.cont]

    def policy(self, features: torch.Tensor):
        out = self.actor(features)
        return NormalPolicy(out) if self.continuous else OneHotPolicy(out, self.unimix)

    def encode_actions(self, actions: torch.Tensor) -> torch.Tensor:
        """Env actions (..., [A]) -> what the RSSM reads: one-hots or the action vector."""
        if self.continuous:
            return actions.float()
        return F.one_hot(actions.long(), self.num_actions).float()


class DreamerLearner(ImaginationLearner):
    def __init__(self, net: OCDreamerNet, d: DreamerConfig, device):
        super().__init__(net, d, device)
        self.d = d

    def world_model_loss(self, chunks: Chunks) -> tuple[torch.Tensor, Latent, dict]:
        net, d, dev = self.net, self.d, self.device
        slots = torch.as_tensor(chunks.states, device=dev).float()
        actions = net.encode_actions(torch.as_tensor(chunks.actions, device=dev))
        rewards = torch.as_tensor(chunks.rewards, device=dev)
        first = torch.as_tensor(chunks.first, device=dev)
        continues = 1 - torch.as_tensor(chunks.terminal, device=dev).float()
        post, prior_lp, post_lp = net.rssm.observe(slots, actions, first)
        feat = post.features
        recon = ((net.decoder(feat) - slots) ** 2).sum((-1, -2)).mean()
        reward = self.two_hot.loss(net.reward(feat), rewards).mean()
        cont = F.binary_cross_entropy_with_logits(net.cont(feat).squeeze(-1), continues)
        # KL balancing, free nats per slot: (B, L, K) -> summed over slots
        dyn = categorical_kl(post_lp.detach(), prior_lp).clamp(min=d.free_nats).sum(-1).mean()
        rep = categorical_kl(post_lp, prior_lp.detach()).clamp(min=d.free_nats).sum(-1).mean()
        loss = recon + reward + cont + d.kl_dynamics * dyn + d.kl_representation * rep
        metrics = {"recon_loss": recon.item(), "reward_loss": reward.item(),
                   "cont_loss": cont.item(), "kl_dynamics": dyn.item(),
                   "kl_representation": rep.item()}
        return loss, post.detach(), metrics | {"start_continues": continues}

    def imagine(self, start: Latent) -> tuple[torch.Tensor, torch.Tensor]:
        """H prior steps under the actor from (N, K, .) starts -> (features (H+1, N, K, F),
        actions (H, N, A)). With continuous actions the rollout keeps its graph (the
        actor's gradients pass through the dynamics); with discrete ones it needs none."""
        net, state = self.net, start
        features, actions = [state.features], []
        with contextlib.nullcontext() if net.continuous else torch.no_grad():
            for _ in range(self.d.imag_horizon):
                action = net.policy(state.features).sample()
                state = net.rssm.imagine_step(state, action)
                features.append(state.features)
                actions.append(action)
        return torch.stack(features), torch.stack(actions)

    def step(self, chunks: Chunks) -> dict[str, float]:
        net, d = self.net, self.d
        net.train()
        loss, post, metrics = self.world_model_loss(chunks)
        start_cont = metrics.pop("start_continues").flatten()
        metrics["model_grad_norm"] = self.apply(loss, self.model_opt, net.world_model(),
                                                 d.model_grad_clip, "world model")
        start = Latent(post.deter.flatten(0, 1), post.stoch.flatten(0, 1))
        if 0 < d.imag_starts < len(start_cont):
            rows = torch.randperm(len(start_cont), device=start_cont.device)[:d.imag_starts]
            start = Latent(start.deter[rows], start.stoch[rows])
            start_cont = start_cont[rows]
        with frozen(*net.world_model(), net.critic):
            features, actions = self.imagine(start)
            rewards = self.two_hot.mean(net.reward(features[1:]))
            continues = (net.cont(features[1:]).squeeze(-1) > 0).float()
            values = self.two_hot.mean(net.critic(features))
        returns, weight, scale = self.returns(rewards, continues, values, start_cont)
        policy = net.policy(features[:-1] if net.continuous else features[:-1].detach())
        entropy = policy.entropy()
        if net.continuous:
            objective = returns / scale
        else:
            advantage = ((returns - values[:-1]) / scale).detach()
            objective = policy.log_prob(actions) * advantage
        actor_loss = -(weight * (objective + d.entropy * entropy)).mean()
        metrics["actor_grad_norm"] = self.apply(actor_loss, self.actor_opt, [net.actor],
                                                d.actor_grad_clip, "actor")
        detached = features[:-1].detach()
        critic_loss, metrics["critic_grad_norm"] = self.update_critic(
            lambda critic: critic(detached), returns, weight, d.critic_grad_clip)
        return self.finish(metrics, loss, actor_loss, critic_loss, scale, returns, entropy)


class DreamerActor(EnvLoop):
    """Acts by filtering each environment's slots through the RSSM (its state reset at an
    episode's start) and sampling the actor (greedy: its mode)."""

    def __init__(self, envs, states, net: OCDreamerNet, device, segment_length: int = 400,
                 record: bool = False, seed: int = 0):
        super().__init__(envs, states, 1, segment_length, record, seed)
        self.net, self.device = net, device
        self.latent = self.previous = None

    def reset(self) -> None:
        super().reset()
        self.latent = self.net.rssm.initial(self.num_envs, self.states.shape[0], self.device)
        self.previous = torch.zeros(self.num_envs, self.net.num_actions, device=self.device)

    @torch.no_grad()
    def act(self, greedy: bool, temperature: float):
        keep = torch.as_tensor(self.lengths > 0, device=self.device)
        slots = torch.as_tensor(self.current, device=self.device).float()
        self.latent, _, _ = self.net.rssm.observe_step(
            self.latent.masked(keep), self.previous * keep[:, None].float(), slots)
        policy = self.net.policy(self.latent.features)
        action = policy.mode() if greedy else policy.sample()
        self.previous = action
        if self.net.continuous:
            return action.cpu().numpy(), np.zeros((self.num_envs, 1), np.float32), None, None
        return action.argmax(-1).cpu().numpy(), policy.probs.cpu().numpy(), None, None


class DreamerTrainer(ImaginationTrainer):
    name, section = "OCDreamer", "dreamer"

    def build(self, slot_dim: int, num_actions: int, continuous: bool):
        net = OCDreamerNet(slot_dim, num_actions, continuous, self.s).to(self.device)
        return net, DreamerLearner(net, self.s, self.device), DreamerActor
