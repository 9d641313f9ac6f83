"""The COMET world model: a transformer over blocks of slot and slot-conditioned action
tokens, with next-slot, reward, causality, policy and value heads (SPEC §4-§5).

Three entry points:
  * ``forward``: teacher-forced over (B, H) blocks, for training;
  * ``initial_inference``: a root's real history -> policy and value at its current
    slots, and the KV cache (``Context``) of that history;
  * ``recurrent_inference``: a cached context ending in a node's slot tokens plus an
    action -> reward and next slots, then policy and value at the predicted slots; only
    the 2K new tokens are computed, and the returned context holds them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from comet.model import support
from comet.model.config import WorldModelConfig
from comet.model.heads import (
    ActionEmbedding,
    DecisionNetwork,
    SimNorm,
    last_linear,
    mlp,
    prediction_head,
)
from comet.model.layers import maybe_dropout
from comet.model.masks import ACTION, SLOT, TokenMeta, block_tokens
from comet.model.squashed_gaussian import SquashedGaussian
from comet.model.transformer import Backbone, Context


@dataclass
class Prediction:
    """Policy and value at a block's slots. Shapes (..., A) or (..., 2A) for continuous
    actions (mean, log-std); (..., S_v); alphas (..., K), None without object-causal heads."""

    policy: torch.Tensor
    value: torch.Tensor
    alpha_policy: torch.Tensor | None
    alpha_value: torch.Tensor | None


@dataclass
class Dynamics:
    """What an action does: next slots (..., K, D) and reward logits (..., S_r)."""

    next_slots: torch.Tensor
    reward: torch.Tensor


@dataclass
class SequenceOutput:
    """Teacher-forced outputs for every block t of (B, H): dynamics of (s_t, a_t) and the
    prediction at s_t."""

    dynamics: Dynamics
    prediction: Prediction


class WorldModel(nn.Module):
    def __init__(self, config: WorldModelConfig):
        super().__init__()
        self.config = c = config
        e = c.embed_dim
        self.slot_proj = nn.Linear(c.slot_dim, e) if c.slot_dim != e else nn.Identity()
        self.action_embed = ActionEmbedding(c.num_actions, e, c.continuous)
        self.fusion = mlp(2 * e, 4 * e, e) if c.action_fusion else None
        self.pos_emb = nn.Embedding(c.max_blocks, e)
        self.embed_dropout = maybe_dropout(c.dropout)
        self.backbone = Backbone(e, c.num_heads, c.num_layers, c.dropout,
                                 c.actions_see_past_actions)
        lz = c.lightzero_heads
        self.next_slot_head = prediction_head(e, c.slot_dim, lz, zero_last=True)
        if c.simnorm_groups:
            self.next_slot_head.append(SimNorm(c.simnorm_groups))
        self.reward_head = prediction_head(e, c.reward_support_size, lz, zero_last=True)
        if c.object_causal:
            self.alpha_policy_head = prediction_head(e, 1, lz)
            self.alpha_value_head = prediction_head(e, 1, lz)
        args = (c.object_causal, c.decision_heads, c.decision_layers, c.dropout, lz)
        self.policy_net = DecisionNetwork(e, c.policy_size, *args)
        self.value_net = DecisionNetwork(e, c.value_support_size, *args)
        self.register_buffer("value_bins", support.support(c.value_support_size), persistent=False)
        self.register_buffer("reward_bins", support.support(c.reward_support_size),
                             persistent=False)
        self._init_weights()

    def _init_weights(self) -> None:
        heads = [self.next_slot_head, self.reward_head, self.policy_net.head, self.value_net.head]
        zeroed = {id(last_linear(m)) for m in heads}
        for module in self.modules():
            if isinstance(module, nn.Linear) and id(module) not in zeroed:
                nn.init.xavier_uniform_(module.weight)
                nn.init.zeros_(module.bias)
            elif isinstance(module, nn.Embedding):
                nn.init.normal_(module.weight, std=0.02)

    # ----- token construction ----------------------------------------------------------
    def _check_slots(self, slots: torch.Tensor, lead: int) -> None:
        c = self.config
        if slots.dim() != lead + 2 or slots.shape[-2:] != (c.num_slots, c.slot_dim):
            raise ValueError(f"slots must be (..., {c.num_slots}, {c.slot_dim}) with {lead} "
                             f"leading dims, got {tuple(slots.shape)}")

    def _position(self, block: torch.Tensor) -> torch.Tensor:
        # Padded history blocks have negative indices and are masked out of attention. A
        # block past the table is never clamped to its last position: the embedding
        # raises, and TrainConfig and WorldModelSearch refuse it beforehand with a message
        # (a check here would cost a device sync on every call of the search's hot path).
        return self.pos_emb(block.clamp(min=0))

    def _slot_tokens(self, slots: torch.Tensor) -> torch.Tensor:
        return self.slot_proj(slots)

    def _action_tokens(self, slot_tokens: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(..., K, E) slot embeddings and (...) or (..., A) actions -> (..., K, E)."""
        act = self.action_embed(action).unsqueeze(-2).expand_as(slot_tokens)
        if self.fusion is None:
            return act
        return self.fusion(torch.cat([slot_tokens, act], dim=-1))

    def _embed(self, tokens: torch.Tensor, meta: TokenMeta) -> torch.Tensor:
        return self.embed_dropout(tokens + self._position(meta.block))

    # ----- heads -------------------------------------------------------------------------
    def _dynamics(self, action_out: torch.Tensor, slots: torch.Tensor) -> Dynamics:
        """Action-token outputs (..., K, E) of ``slots`` (..., K, D) -> next slots and
        reward logits."""
        next_slots = self.next_slot_head(action_out)
        if self.config.residual_slots:
            next_slots = slots + next_slots
        return Dynamics(next_slots, self.reward_head(action_out.sum(-2)))

    def _prediction(self, slot_out: torch.Tensor) -> Prediction:
        """Slot-token outputs (..., K, E) -> policy, value and causality scores."""
        lead = slot_out.shape[:-2]
        flat = slot_out.reshape(-1, *slot_out.shape[-2:])
        alpha_p = (torch.sigmoid(self.alpha_policy_head(flat)).squeeze(-1)
                   if self.config.object_causal else None)
        policy = self.policy_net(flat, alpha_p).reshape(*lead, -1)
        value, alpha_v = self._value(slot_out)
        if alpha_p is not None:
            alpha_p = alpha_p.reshape(*lead, -1)
        return Prediction(policy, value, alpha_p, alpha_v)

    def _value(self, slot_out: torch.Tensor):
        """Slot-token outputs (..., K, E) -> (value logits, value causality scores)."""
        lead = slot_out.shape[:-2]
        flat = slot_out.reshape(-1, *slot_out.shape[-2:])
        alpha_v = (torch.sigmoid(self.alpha_value_head(flat)).squeeze(-1)
                   if self.config.object_causal else None)
        value = self.value_net(flat, alpha_v).reshape(*lead, -1)
        return value, None if alpha_v is None else alpha_v.reshape(*lead, -1)

    # ----- training ----------------------------------------------------------------------
    def _sequence(self, slots: torch.Tensor, actions: torch.Tensor,
                  start_block: torch.Tensor | int, rows: torch.Tensor | None = None
                  ) -> torch.Tensor:
        """The backbone's outputs (B, H, 2K, E) of a teacher-forced sequence, or with
        ``rows`` (B, R) those tokens' alone (B, R, E)."""
        self._check_slots(slots, 2)
        b, h, k, _ = slots.shape
        if actions.shape[:2] != (b, h):
            raise ValueError(f"actions must start with (B, H) = {(b, h)}, "
                             f"got {tuple(actions.shape)}")
        start = torch.as_tensor(start_block, device=slots.device).long().expand(b)
        if int(start.max()) + h > self.config.max_blocks:
            raise ValueError(f"blocks up to {int(start.max()) + h} exceed max_blocks="
                             f"{self.config.max_blocks}")
        slot_tok = self._slot_tokens(slots)
        tokens = torch.cat([slot_tok, self._action_tokens(slot_tok, actions)], dim=2)  # (B,H,2K,E)
        meta = block_tokens(k, start, h)
        out, _ = self.backbone(self._embed(tokens.reshape(b, h * 2 * k, -1), meta), meta,
                               shared_pattern=True, rows=rows)
        return out if rows is not None else out.view(b, h, 2 * k, -1)

    def forward(self, slots: torch.Tensor, actions: torch.Tensor,
                start_block: torch.Tensor | int = 0) -> SequenceOutput:
        """Teacher-forced pass. slots (B, H, K, D); actions (B, H) or (B, H, A);
        start_block: the position of block 0, an int or (B,)."""
        out = self._sequence(slots, actions, start_block)
        k = slots.shape[2]
        return SequenceOutput(self._dynamics(out[:, :, k:], slots),
                              self._prediction(out[:, :, :k]))

    def sequence_values(self, slots: torch.Tensor, actions: torch.Tensor,
                        start_block: torch.Tensor | int = 0,
                        blocks: torch.Tensor | None = None) -> torch.Tensor:
        """Value logits (B, H, bins) of a teacher-forced pass, without the other heads
        (what value targets need from the target network); with ``blocks`` (B, M) long,
        only those blocks' (B, M, bins): the value head reads one block's slots, so the
        rest of its cost, half of the blocks in an n-step target, is saved, and the
        backbone's last layer computes those blocks' slot tokens alone."""
        b, _, k, _ = slots.shape
        if blocks is None:
            return self._value(self._sequence(slots, actions, start_block)[:, :, :k])[0]
        m = blocks.shape[1]
        # block j's slot tokens are at 2Kj .. 2Kj + K - 1
        rows = (2 * k * blocks.long())[:, :, None] + torch.arange(k, device=slots.device)
        out = self._sequence(slots, actions, start_block, rows.reshape(b, m * k))
        return self._value(out.view(b, m, k, -1))[0]

    # ----- inference ---------------------------------------------------------------------
    def initial_inference(self, slots: torch.Tensor, actions: torch.Tensor | None = None,
                          lengths: torch.Tensor | None = None) -> tuple[Prediction, Context]:
        """A root's history: slots (B, L, K, D) whose last block is the current step,
        actions (B, L-1[, A]) taken after each earlier block. Histories shorter than L
        are left-padded: ``lengths`` (B,) counts each row's real blocks (default L).
        Returns the prediction at the current slots and the context (history blocks,
        then the current slot tokens) for ``recurrent_inference``."""
        self._check_slots(slots, 2)
        b, length, k, _ = slots.shape
        device = slots.device
        lengths = (torch.full((b,), length, device=device) if lengths is None
                   else torch.as_tensor(lengths, device=device).long())
        if lengths.shape != (b,) or int(lengths.min()) < 1 or int(lengths.max()) > length:
            raise ValueError(f"lengths must be (B,) in [1, {length}], got {lengths.tolist()}")
        first = lengths - length  # the position of padded block 0; negative when padded
        slot_tok = self._slot_tokens(slots)
        parts, metas = [], []
        if length > 1:
            if actions is None or actions.shape[:2] != (b, length - 1):
                raise ValueError(f"actions must start with (B, L-1) = {(b, length - 1)}")
            past = slot_tok[:, :-1]
            parts.append(torch.cat([past, self._action_tokens(past, actions)], dim=2)
                         .reshape(b, (length - 1) * 2 * k, -1))
            metas.append(block_tokens(k, first, length - 1))
        parts.append(slot_tok[:, -1])
        metas.append(block_tokens(k, lengths - 1, 1, kinds=(SLOT,)))
        meta = TokenMeta.cat(metas)
        meta.valid = meta.block >= 0
        out, context = self.backbone(self._embed(torch.cat(parts, dim=1), meta), meta)
        return self._prediction(out[:, -k:]), context

    def recurrent_inference(self, context: Context, slots: torch.Tensor, action: torch.Tensor
                            ) -> tuple[Dynamics, Prediction, Context]:
        """One search expansion. ``context`` ends with the slot tokens of ``slots``
        (B, K, D), the node being expanded; ``action`` (B,) or (B, A). Computes that
        block's K action tokens and the K slot tokens of the predicted next slots."""
        self._check_slots(slots, 1)
        b, k, _ = slots.shape
        if context.batch_size != b:
            raise ValueError(f"context has {context.batch_size} rows, slots {b}")
        block = context.meta.block.masked_fill(~context.meta.valid, -1).max(dim=1).values
        slot_tok = self._slot_tokens(slots)
        meta = block_tokens(k, block, 1, kinds=(ACTION,))
        out, context = self.backbone(self._embed(self._action_tokens(slot_tok, action), meta),
                                     meta, context)
        dynamics = self._dynamics(out, slots)
        meta = block_tokens(k, block + 1, 1, kinds=(SLOT,))
        out, context = self.backbone(self._embed(self._slot_tokens(dynamics.next_slots), meta),
                                     meta, context)
        return dynamics, self._prediction(out), context

    # ----- encoding and decoding of values and rewards -----------------------------------
    def value_target(self, x: torch.Tensor) -> torch.Tensor:
        """Scalars (...) -> two-hot targets (..., value bins)."""
        return support.to_two_hot(x, self.value_bins)

    def reward_target(self, x: torch.Tensor) -> torch.Tensor:
        return support.to_two_hot(x, self.reward_bins)

    def value_scalar(self, logits: torch.Tensor) -> torch.Tensor:
        return support.from_logits(logits, self.value_bins)

    def reward_scalar(self, logits: torch.Tensor) -> torch.Tensor:
        return support.from_logits(logits, self.reward_bins)

    def policy_distribution(self, policy: torch.Tensor) -> SquashedGaussian:
        """Continuous policies: the tanh-squashed Gaussian of (..., 2A) policy outputs."""
        if not self.config.continuous:
            raise ValueError("policy_distribution is for continuous actions; use the logits")
        mean, log_std = policy.chunk(2, dim=-1)
        log_std = log_std.clamp(self.config.min_log_std, self.config.max_log_std)
        return SquashedGaussian(mean, log_std)
