"""The release's adaptive entropy weight (SPEC §7; LightZero's UniZero, discrete actions):
the weight alpha of the policy's entropy bonus is learned so that the policy's entropy
tracks a target, ratio * log|A|, whose ratio falls linearly from START to END over
``decay_steps`` gradient steps. log alpha starts at and is clamped to [log 0.05, log 10],
and takes Adam steps at 1e-3 on log alpha * (entropy - target): it rises while the
policy is sharper than the target and falls while it is flatter."""

from __future__ import annotations

import math

import torch

START, END = 0.98, 0.05  # target entropy as a share of log|A|
ALPHA_BOUNDS = (0.05, 10.0)
LR = 1e-3


class AdaptiveEntropy:
    def __init__(self, num_actions: int, decay_steps: int, device=None):
        if num_actions < 2:
            raise ValueError("an entropy target needs at least two actions")
        self.max_entropy = math.log(num_actions)
        self.decay_steps = decay_steps
        self.log_alpha = torch.tensor(math.log(ALPHA_BOUNDS[0]), device=device,
                                      requires_grad=True)
        self.optimizer = torch.optim.Adam([self.log_alpha], lr=LR)

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    def target(self, step: int) -> float:
        ratio = START + (END - START) * min(1.0, step / self.decay_steps)
        return ratio * self.max_entropy

    def update(self, entropy: float, step: int) -> None:
        """One step on the mean per-step entropy of the batch just trained on."""
        self.optimizer.zero_grad(set_to_none=True)
        (self.log_alpha * (entropy - self.target(step))).backward()
        self.optimizer.step()
        with torch.no_grad():
            self.log_alpha.clamp_(*(math.log(b) for b in ALPHA_BOUNDS))

    def state_dict(self) -> dict:
        return {"log_alpha": self.log_alpha.detach().clone(),
                "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.optimizer.load_state_dict(state["optimizer"])
