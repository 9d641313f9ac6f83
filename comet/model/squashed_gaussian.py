"""The tanh-squashed Gaussian policy for continuous actions in [-1, 1]^A."""

from __future__ import annotations

import math

import torch

# Keeps atanh finite for actions on the boundary of [-1, 1].
BOUND = 1 - 1e-6


class SquashedGaussian:
    """a = tanh(u), u ~ N(mean, exp(log_std)^2), independent per dimension."""

    def __init__(self, mean: torch.Tensor, log_std: torch.Tensor):
        self.mean = mean
        self.log_std = log_std

    def sample(self, num: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(num, ..., A) actions."""
        noise = torch.randn((num, *self.mean.shape), generator=generator,
                            device=self.mean.device, dtype=self.mean.dtype)
        return torch.tanh(self.mean + noise * self.log_std.exp())

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        """Log density of actions (..., A) (broadcast against the parameters) -> (...)."""
        a = action.clamp(-BOUND, BOUND)
        u = torch.atanh(a)
        z = (u - self.mean) / self.log_std.exp()
        gaussian = -0.5 * z**2 - self.log_std - 0.5 * math.log(2 * math.pi)
        return (gaussian - torch.log1p(-a**2)).sum(-1)

    def mode(self) -> torch.Tensor:
        return torch.tanh(self.mean)

    def entropy(self, num: int = 16, generator: torch.Generator | None = None) -> torch.Tensor:
        """Monte Carlo estimate (the squashed entropy has no closed form) -> (...)."""
        return -self.log_prob(self.sample(num, generator)).mean(0)
