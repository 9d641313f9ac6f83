"""OCDreamer's object-centric RSSM (OCRSSM): DreamerV3's recurrent state-space model with
one state per slot. Slot k has a deterministic state h_k and a stochastic one z_k
(``stoch`` categoricals of ``classes`` classes, straight-through samples). The GRU that
advances h_k gets its three gate pre-activations from a graph network over all slots'
[z_k, h_k] and the action (comet/baselines/slot_gnn.py), so a slot's dynamics see the
others'; the prior (from h_k) and the posterior (from h_k and slot k's observed vector)
are per slot. Slot k of every step is the same object: the frozen extractor's temporal
seeding (or the oracle's table order) keeps slots in place."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from comet.baselines.slot_gnn import SlotGNN, mlp


@dataclass
class Latent:
    """Per-slot states: deter (..., K, H) and stoch (..., K, S*C), one-hot per group."""

    deter: torch.Tensor
    stoch: torch.Tensor

    @property
    def features(self) -> torch.Tensor:
        return torch.cat([self.deter, self.stoch], -1)

    def detach(self) -> Latent:
        return Latent(self.deter.detach(), self.stoch.detach())

    def masked(self, keep: torch.Tensor) -> Latent:
        """Rows where ``keep`` (B,) is 0 back to the initial (zero) state."""
        k = keep.to(self.deter.dtype)[:, None, None]
        return Latent(self.deter * k, self.stoch * k)


class OCRSSM(nn.Module):
    def __init__(self, slot_dim: int, action_dim: int, deter: int = 128, stoch: int = 8,
                 classes: int = 8, hidden: int = 128, unimix: float = 0.01):
        super().__init__()
        self.deter_dim, self.stoch, self.classes = deter, stoch, classes
        self.unimix = unimix
        self.embed = mlp(slot_dim, hidden, hidden, 1)
        self.gates = SlotGNN(stoch * classes + deter, 3 * deter, hidden, action_dim)
        self.gate_norm = nn.LayerNorm(3 * deter)
        self.prior = mlp(deter, hidden, stoch * classes, 1)
        self.posterior = mlp(deter + hidden, hidden, stoch * classes, 1)

    @property
    def feature_dim(self) -> int:
        return self.deter_dim + self.stoch * self.classes

    def initial(self, batch: int, slots: int, device) -> Latent:
        return Latent(torch.zeros(batch, slots, self.deter_dim, device=device),
                      torch.zeros(batch, slots, self.stoch * self.classes, device=device))

    def advance(self, state: Latent, action: torch.Tensor) -> torch.Tensor:
        """The next deter (B, K, H): a GRU step whose gates the graph network computes
        (DreamerV3's normalised GRU: update gate biased towards keeping h)."""
        parts = self.gate_norm(self.gates(state.features, action))
        reset, cand, update = parts.chunk(3, -1)
        cand = torch.tanh(torch.sigmoid(reset) * cand)
        update = torch.sigmoid(update - 1)
        return update * cand + (1 - update) * state.deter

    def log_probs(self, logits: torch.Tensor) -> torch.Tensor:
        """(..., K, S, C) log-probabilities, mixed with 1% uniform (DreamerV3's unimix)."""
        probs = torch.softmax(logits.unflatten(-1, (self.stoch, self.classes)), -1)
        return torch.log((1 - self.unimix) * probs + self.unimix / self.classes)

    def sample(self, log_probs: torch.Tensor, mode: bool = False) -> torch.Tensor:
        """(..., K, S*C) one-hot samples (or modes) with straight-through gradients."""
        probs = log_probs.exp()
        if mode:
            index = probs.argmax(-1)
        else:
            index = torch.multinomial(probs.reshape(-1, self.classes), 1).view(probs.shape[:-1])
        onehot = F.one_hot(index, self.classes).to(probs.dtype)
        return (onehot + probs - probs.detach()).flatten(-2)

    def observe_step(self, state: Latent, action: torch.Tensor, slots: torch.Tensor
                     ) -> tuple[Latent, torch.Tensor, torch.Tensor]:
        """One filtering step -> (posterior state, prior and posterior log-probs)."""
        deter = self.advance(state, action)
        prior = self.log_probs(self.prior(deter))
        post = self.log_probs(self.posterior(torch.cat([deter, self.embed(slots)], -1)))
        return Latent(deter, self.sample(post)), prior, post

    def imagine_step(self, state: Latent, action: torch.Tensor) -> Latent:
        deter = self.advance(state, action)
        return Latent(deter, self.sample(self.log_probs(self.prior(deter))))

    def observe(self, slots: torch.Tensor, actions: torch.Tensor, first: torch.Tensor
                ) -> tuple[Latent, torch.Tensor, torch.Tensor]:
        """Filter sequences: slots (B, L, K, D), actions (B, L, A) (the one that led to
        each step's slots), first (B, L) (an episode starts there: state and action
        reset). -> (posterior states (B, L, K, .), prior and posterior log-probs
        (B, L, K, S, C))."""
        b, length, k = slots.shape[:3]
        state = self.initial(b, k, slots.device)
        states, priors, posts = [], [], []
        for t in range(length):
            keep = 1 - first[:, t].float()
            state = state.masked(keep)
            state, prior, post = self.observe_step(state, actions[:, t] * keep[:, None],
                                                   slots[:, t])
            states.append(state)
            priors.append(prior)
            posts.append(post)
        return (Latent(torch.stack([s.deter for s in states], 1),
                       torch.stack([s.stoch for s in states], 1)),
                torch.stack(priors, 1), torch.stack(posts, 1))


def categorical_kl(log_p: torch.Tensor, log_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of (..., S, C) categoricals, summed over the S groups -> (...)."""
    return (log_p.exp() * (log_p - log_q)).sum((-1, -2))
