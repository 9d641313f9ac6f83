"""DreamerV3's small pieces, shared by the object-centric Dreamer baselines (OCDreamer,
SOLD): symlog, two-hot regression over symlog bins, lambda-returns and the percentile
return scale (Hafner et al. 2023, "Mastering Diverse Domains through World Models")."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from comet.model.support import two_hot


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


class SymlogTwoHot:
    """A scalar head's distribution: logits over ``bins`` evenly spaced bins in symlog
    space on [-20, 20] (DreamerV3's 255); its mean is symexp of the expected bin, its loss
    the cross-entropy to the two-hot encoding of symlog(target)."""

    def __init__(self, bins: int = 255, limit: float = 20.0, device=None):
        if bins < 2:
            raise ValueError(f"two-hot needs at least 2 bins, got {bins}")
        self.bins = torch.linspace(-limit, limit, bins, device=device)

    def to(self, device) -> SymlogTwoHot:
        self.bins = self.bins.to(device)
        return self

    def mean(self, logits: torch.Tensor) -> torch.Tensor:
        return symexp((torch.softmax(logits, -1) * self.bins).sum(-1))

    def target(self, x: torch.Tensor) -> torch.Tensor:
        return two_hot(symlog(x), self.bins)

    def loss(self, logits: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """(...,) cross-entropy of logits (..., S) to the two-hot of scalars x (...)."""
        return -(self.target(x.detach()) * F.log_softmax(logits, -1)).sum(-1)


def lambda_returns(rewards: torch.Tensor, continues: torch.Tensor, values: torch.Tensor,
                   discount: float, lam: float) -> torch.Tensor:
    """TD(lambda) returns along dim 0. ``rewards``, ``continues`` (H, ...): what step t
    -> t+1 pays and whether t+1 is not terminal; ``values`` (H+1, ...) at states 0..H.
    R_H = v_H; R_t = r_t + discount c_t ((1 - lam) v_{t+1} + lam R_{t+1}). -> (H, ...)."""
    if len(values) != len(rewards) + 1 or continues.shape != rewards.shape:
        raise ValueError(f"lambda_returns needs H rewards and continues and H+1 values, got "
                         f"{tuple(rewards.shape)}, {tuple(continues.shape)}, "
                         f"{tuple(values.shape)}")
    out = []
    last = values[-1]
    for t in reversed(range(len(rewards))):
        last = rewards[t] + discount * continues[t] * ((1 - lam) * values[t + 1] + lam * last)
        out.append(last)
    return torch.stack(out[::-1])


class ReturnScale:
    """DreamerV3's return normalisation: exponential moving averages (``decay``) of the
    5th and 95th percentiles of the returns; advantages are divided by max(1, P95 - P5),
    so large returns are scaled down and small ones are never scaled up."""

    def __init__(self, decay: float = 0.99, low: float = 0.05, high: float = 0.95):
        self.decay, self.quantiles = decay, (low, high)
        self.low = self.high = None

    def update(self, returns: torch.Tensor) -> torch.Tensor:
        """Fold in a batch of returns; -> the scale (a 0-d tensor) to divide by."""
        flat = returns.detach().flatten().float()
        lo, hi = torch.quantile(flat, torch.tensor(self.quantiles, device=flat.device))
        if self.low is None:
            self.low, self.high = lo, hi
        else:
            self.low = self.decay * self.low + (1 - self.decay) * lo
            self.high = self.decay * self.high + (1 - self.decay) * hi
        return torch.clamp(self.high - self.low, min=1.0)

    def state_dict(self) -> dict:
        return {} if self.low is None else {"low": self.low, "high": self.high}

    def load_state_dict(self, state: dict) -> None:
        self.low, self.high = state.get("low"), state.get("high")
