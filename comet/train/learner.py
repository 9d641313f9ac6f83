"""One gradient step on a replay batch (SPEC §7):

    sum_t  beta_s mean_k |s_hat^k_{t+1} - s^k_{t+1}|^2 + beta_r CE(r) + beta_p CE(pi, p)
           + beta_v CE(v, z) - beta_H entropy(pi)

averaged over the batch, with targets from the target network, AdamW, gradient-norm
clipping and a soft (or hard) target update.

Past a terminated episode's end the sequence stays in the terminal state (MuZero's
absorbing state). With ``loss.absorbing_terminal`` the model learns there that any
action keeps it, with reward 0 and value 0; by default those steps are masked, so the
value of a state the search imagines past a contact is the model's extrapolation
(which of the two learns faster depends on the discount:
docs/decisions.md#absorbing_terminal). The policy is trained on real steps only."""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np
import torch
import torch.nn.functional as F

from comet.errors import NonFiniteError
from comet.model.squashed_gaussian import SquashedGaussian
from comet.model.transformer import take_rows
from comet.train.buffer import Batch
from comet.train.config import OptimConfig, TrainConfig
from comet.train.entropy import AdaptiveEntropy


def soft_cross_entropy(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return -(target * F.log_softmax(logits, dim=-1)).sum(-1)


def smooth(target: torch.Tensor, eps: float) -> torch.Tensor:
    return target if eps == 0 else (1 - eps) * target + eps / target.shape[-1]


def configure_optimizer(net: torch.nn.Module, config: OptimConfig) -> torch.optim.AdamW:
    """AdamW with weight decay on weight matrices only (not biases, norms, embeddings'
    positions), the nanoGPT grouping."""
    decay, no_decay = [], []
    for _, p in net.named_parameters():
        if p.requires_grad:
            (decay if p.dim() >= 2 else no_decay).append(p)
    # the fused kernel: one pass over all parameters instead of a loop of small ops
    # (a learner step 7% faster on the CPU config; docs/decisions.md, "Speed")
    fused = all(p.device.type in ("cpu", "cuda") for p in decay + no_decay)
    return torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                              {"params": no_decay, "weight_decay": 0.0}],
                             lr=config.lr, betas=(0.9, 0.95), fused=fused)


class LossWatch:
    """A loss that stays finite but diverges (``optim.lr=10`` ran to a loss of 1e8 with no
    word): warns once when the loss, averaged over about 100 steps, climbs past
    ``factor`` times the lowest that average has been (at least 1, so that a loss near 0
    does not count as a climb)."""

    def __init__(self, factor: float = 100.0, warmup: int = 100, decay: float = 0.99):
        self.factor, self.warmup, self.decay = factor, warmup, decay
        self.average, self.lowest, self.seen, self.warned = None, math.inf, 0, False

    def update(self, loss: float, step: int) -> str | None:
        """The warning's text the first time the climb shows, else None."""
        self.average = loss if self.average is None else (
            self.decay * self.average + (1 - self.decay) * loss)
        self.seen += 1
        self.lowest = min(self.lowest, self.average)
        if (self.warned or self.seen < self.warmup
                or self.average <= self.factor * max(self.lowest, 1.0)):
            return None
        self.warned = True
        return (f"the training loss is diverging: its average is {self.average:.3g} at gradient "
                f"step {step}, against {self.lowest:.3g} at its lowest (a learning rate too "
                "high for the model?)")


# the modules that act differently in training (the networks here have no others)
MODE_DEPENDENT = (torch.nn.Dropout, torch.nn.modules.batchnorm._BatchNorm)


class Learner:
    """``slot_weights`` (D,): per-dim weights of the next-slot loss (None: all 1), from
    the slot layout (``SlotLayout.loss_weights``)."""

    def __init__(self, net: torch.nn.Module, config: TrainConfig, device, total_steps: int,
                 slot_weights: torch.Tensor | None = None):
        self.net = net
        self.target = copy.deepcopy(net).eval()
        for p in self.target.parameters():
            p.requires_grad_(False)
        # listed once: walking the module tree for them, and switching train / eval mode
        # where nothing depends on it, cost about 5 ms of a 150 ms step at the demo's sizes
        self.params = list(net.parameters())
        self.target_params = list(self.target.parameters())
        self.switch_mode = any(isinstance(m, MODE_DEPENDENT) for m in net.modules())
        self.config = config
        self.device = device
        self.optimizer = configure_optimizer(net, config.optim)
        self.total_steps = max(total_steps, 1)
        self.steps = 0
        self.watch = LossWatch()
        self.model = net.world_model
        self.encode, self.target_encode = net.encode, self.target.encode
        if config.compile and config.algo == "unizero":
            # its image encoder is ~95% of UniZero's learner step; compiled, the group
            # norms, activations and their backward fuse (docs/decisions.md, "Speed")
            self.encode = torch.compile(net.encode)
            self.target_encode = torch.compile(self.target.encode)
        self.slot_weights = None if slot_weights is None else slot_weights.to(device)
        self.entropy = None
        if config.loss.adaptive_entropy:
            if self.model.config.continuous:
                raise ValueError("loss.adaptive_entropy targets a share of log|A|: it is for "
                                 "discrete actions (continuous tasks use entropy_coef)")
            self.entropy = AdaptiveEntropy(self.model.config.num_actions,
                                           config.loss.entropy_decay_steps, device)

    def _lr(self) -> float:
        o = self.config.optim
        if o.lr_schedule == "cosine":
            return 0.5 * o.lr * (1 + math.cos(math.pi * min(1.0, self.steps / self.total_steps)))
        return o.lr

    def _tensor(self, x: np.ndarray, dtype=None) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device, dtype=dtype)

    def bootstrap_values(self, tokens: torch.Tensor, actions: torch.Tensor,
                         start_block: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """The target network's values (B, H) at the blocks ``index`` (B, H) of the
        sequences ``tokens`` (B, L, ...) and ``actions``, in ``loss.bootstrap_context``."""
        wm = self.target.world_model
        if self.config.loss.bootstrap_context == "sequence":
            return wm.value_scalar(wm.sequence_values(tokens, actions, start_block, index))
        first = index.min(dim=1).values  # each row's pass starts at its first bootstrap block
        width = int((index.max(dim=1).values - first).max()) + 1
        window = first[:, None] + torch.arange(width, device=index.device)  # (B, W)
        return wm.value_scalar(wm.sequence_values(
            take_rows(tokens, window), take_rows(actions, window), start_block + first,
            index - first[:, None]))

    def losses(self, batch: Batch, start_block: torch.Tensor) -> dict[str, torch.Tensor]:
        c = self.config.loss
        h = self.config.replay.unroll_steps
        wm = self.model
        states = self._tensor(batch.states)
        actions = self._tensor(batch.actions)
        mask = self._tensor(batch.mask, torch.float32)
        model_mask = mask + self._tensor(batch.absorbing, torch.float32) \
            if c.absorbing_terminal else mask  # obs, reward and value terms
        tokens = self.encode(states[:, :h])
        out = wm(tokens, actions[:, :h], start_block)
        with torch.no_grad():
            target_tokens = self.target_encode(states)
            boot = self.bootstrap_values(target_tokens, actions, start_block,
                                         self._tensor(batch.bootstrap_index))
            z = self._tensor(batch.return_sums, torch.float32) + \
                self._tensor(batch.bootstrap_scale, torch.float32) * boot
            next_states = target_tokens[:, 1:h + 1]
        # s_{t+1} exists for every real step t (segments keep the state after the last step)
        # and for every absorbing step (the terminal state)
        err = (out.dynamics.next_slots - next_states).pow(2)
        if self.slot_weights is not None:
            err = err * self.slot_weights
        err = err.mean(-1)
        obs = err.sum(-1) if c.obs_sum_over_slots else err.mean(-1)
        rewards = self._tensor(batch.rewards, torch.float32)
        if not (torch.isfinite(rewards).all() & torch.isfinite(z).all()):  # one sync
            # the two-hot encoding would index garbage
            which = "reward" if not torch.isfinite(rewards).all() else "value target"
            raise NonFiniteError(f"the loss went non-finite at gradient step {self.steps}: "
                                 f"a {which} in the batch is not finite")
        reward_target = smooth(wm.reward_target(rewards),
                               c.label_smoothing)
        value_target = smooth(wm.value_target(z), c.label_smoothing)
        reward = soft_cross_entropy(out.dynamics.reward, reward_target)
        value = soft_cross_entropy(out.prediction.value, value_target)
        policy_target = self._tensor(batch.policies, torch.float32)
        if wm.config.continuous:
            dist = wm.policy_distribution(out.prediction.policy)  # over (B, H, A)
            child = self._tensor(batch.child_actions, torch.float32)  # (B, H, C, A)
            per_child = SquashedGaussian(dist.mean.unsqueeze(2), dist.log_std.unsqueeze(2))
            policy = -(policy_target * per_child.log_prob(child)).sum(-1)
            entropy = dist.entropy()
        else:
            policy = soft_cross_entropy(out.prediction.policy, policy_target)
            log_pi = F.log_softmax(out.prediction.policy, dim=-1)
            entropy = -(log_pi.exp() * log_pi).sum(-1)

        def total(x, m=mask):  # summed over the sequence, mean over the batch
            return (x * m).sum(1).mean()

        parts = {"obs": total(obs, model_mask), "reward": total(reward, model_mask),
                 "value": total(value, model_mask), "policy": total(policy),
                 "entropy": total(entropy),
                 "policy_entropy": ((entropy * mask).sum() / mask.sum().clamp(min=1)).detach()}
        entropy_coef = c.entropy_coef if self.entropy is None else self.entropy.alpha
        parts["loss"] = (c.obs_coef * parts["obs"] + c.reward_coef * parts["reward"]
                         + c.policy_coef * parts["policy"] + c.value_coef * parts["value"]
                         - entropy_coef * parts["entropy"])
        return parts

    def load_optimizer_state(self, state: dict) -> None:
        """A checkpoint's optimiser state; the kernel stays this optimiser's (a state
        saved by the unfused one would otherwise switch the fused kernel off)."""
        self.optimizer.load_state_dict(state)
        for group in self.optimizer.param_groups:
            group["fused"] = self.optimizer.defaults["fused"]

    def start_blocks(self, rng: np.random.Generator, batch_size: int) -> torch.Tensor:
        r = self.config.replay
        length = r.unroll_steps + r.td_steps
        if not r.random_block_offset:
            return torch.zeros(batch_size, dtype=torch.long, device=self.device)
        high = self.config.model.max_blocks - length + 1
        return self._tensor(rng.integers(0, high, size=batch_size))

    def step(self, batch: Batch, rng: np.random.Generator) -> dict[str, float]:
        if self.switch_mode:
            self.net.train()
        for group in self.optimizer.param_groups:
            group["lr"] = self._lr()
        parts = self.losses(batch, self.start_blocks(rng, len(batch.mask)))
        # the loss sums every term, so one check (one sync) covers them all; before any
        # update, so the weights and the last checkpoint stay finite
        bad = [] if torch.isfinite(parts["loss"]) else [
            k for k, v in parts.items() if not torch.isfinite(v)]
        if bad:
            raise NonFiniteError(f"the loss went non-finite at gradient step {self.steps}: "
                                 + ", ".join(f"{k} = {parts[k].item()}" for k in bad)
                                 + " (a learning rate too high for the model, or bad data)")
        self.optimizer.zero_grad(set_to_none=True)
        parts["loss"].backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params,
                                                   self.config.optim.grad_clip)
        if not torch.isfinite(grad_norm):
            raise NonFiniteError(f"the gradient norm went non-finite ({grad_norm.item()}) at "
                                 f"gradient step {self.steps}; nothing was updated")
        self.optimizer.step()
        if self.entropy is not None:
            self.entropy.update(parts["policy_entropy"].item(), self.steps)
        self.steps += 1
        self.update_target()
        if self.switch_mode:  # the search acts with the same network
            self.net.eval()
        out = {k: v.item() for k, v in parts.items()}
        out["grad_norm"] = float(grad_norm)
        diverging = self.watch.update(out["loss"], self.steps)
        if diverging:
            warnings.warn(diverging, stacklevel=2)
        if self.entropy is not None:
            out["entropy_alpha"] = self.entropy.alpha
        return out

    @torch.no_grad()
    def update_target(self) -> None:
        c = self.config.optim
        if c.target_hard_update > 0:
            if self.steps % c.target_hard_update == 0:
                self.target.load_state_dict(self.net.state_dict())
            return
        # one fused call over every parameter instead of ~120 small lerps per step
        torch._foreach_lerp_(self.target_params, self.params, c.target_momentum)
