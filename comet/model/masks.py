"""Who may attend to whom in the world model's token sequence (SPEC §4).

Each time step is a block of 2K tokens: K slot tokens, then K slot-conditioned action
tokens. Rather than a fixed (T, T) matrix, the rule is written over token metadata
(kind, block, slot index), so that the same function serves the full training forward
and KV-cached inference, where the keys are a gathered context (root history plus a
search path) in whatever order it was cached.

Query -> key is allowed, for key block b' and query block b:
  * any token -> a slot token with b' <= b;
  * slot token i -> the action token of the same slot index i with b' < b;
  * action token -> itself.
Nothing else: action tokens never see other action tokens, and slot tokens never see
their own block's actions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import torch

SLOT, ACTION = 0, 1


@dataclass
class TokenMeta:
    """Per-token metadata, each (B, T): kind (SLOT/ACTION), block position, slot index,
    and whether the token is real (False for padding)."""

    kind: torch.Tensor
    block: torch.Tensor
    index: torch.Tensor
    valid: torch.Tensor

    def __len__(self) -> int:
        return self.kind.shape[1]

    @staticmethod
    def cat(metas: list[TokenMeta]) -> TokenMeta:
        return TokenMeta(*(torch.cat([getattr(m, f) for m in metas], dim=1)
                           for f in ("kind", "block", "index", "valid")))

    def rows(self, index: torch.Tensor) -> TokenMeta:
        return TokenMeta(self.kind[index], self.block[index], self.index[index],
                         self.valid[index])


@lru_cache(maxsize=256)
def _block_pattern(num_slots: int, num_blocks: int, kinds: tuple[int, ...], device):
    """(block offsets, kinds, slot indices, all-valid) of a run of blocks: the same for
    every call with these arguments, so built once (the search asks thousands of times)."""
    per_block = num_slots * len(kinds)
    offsets = torch.arange(num_blocks, device=device).repeat_interleave(per_block)
    kind = torch.tensor(kinds, device=device).repeat_interleave(num_slots).repeat(num_blocks)
    index = torch.arange(num_slots, device=device).repeat(len(kinds) * num_blocks)
    valid = torch.ones(num_blocks * per_block, dtype=torch.bool, device=device)
    return offsets, kind, index, valid


def block_tokens(num_slots: int, first_block: torch.Tensor, num_blocks: int,
                 kinds: tuple[int, ...] = (SLOT, ACTION)) -> TokenMeta:
    """Metadata of ``num_blocks`` consecutive blocks per row starting at ``first_block``
    (B,); each block holds K tokens of every kind in ``kinds``, in that order."""
    # torch.compile cannot trace into the cache: there the pattern becomes graph constants
    pattern = _block_pattern.__wrapped__ if torch.compiler.is_compiling() else _block_pattern
    offsets, kind, index, valid = pattern(num_slots, num_blocks, tuple(kinds), first_block.device)
    shape = (first_block.shape[0], len(offsets))
    return TokenMeta(kind.expand(shape), first_block[:, None] + offsets, index.expand(shape),
                     valid.expand(shape))


def allowed(query: TokenMeta, key: TokenMeta, actions_see_past_actions: bool = False):
    """(B, Tq, Tk) bool: True where the query token may attend to the key token.

    ``actions_see_past_actions`` adds action -> earlier action tokens, which with one
    token of each kind per block gives the plain causal mask UniZero uses.
    """
    qk, kk = query.kind[:, :, None], key.kind[:, None, :]
    qb, kb = query.block[:, :, None], key.block[:, None, :]
    qi, ki = query.index[:, :, None], key.index[:, None, :]
    key_is_action = kk == ACTION
    same_index = qi == ki
    mask = (~key_is_action) & (kb <= qb)
    mask |= (qk == SLOT) & key_is_action & same_index & (kb < qb)
    mask |= (qk == ACTION) & key_is_action & same_index & (kb == qb)
    if actions_see_past_actions:
        mask |= (qk == ACTION) & key_is_action & (kb < qb)
    mask &= key.valid[:, None, :]
    # A padding query may have no key at all; let it see everything rather than
    # produce NaNs (its output is never read).
    return mask | ~mask.any(dim=-1, keepdim=True)


def block_attention_mask(num_slots: int, num_blocks: int) -> torch.Tensor:
    """(T, T) bool mask, T = 2 * num_slots * num_blocks, tokens per block ordered as K
    slot tokens then K action tokens; True where query row may attend to key column."""
    meta = block_tokens(num_slots, torch.zeros(1, dtype=torch.long), num_blocks)
    return allowed(meta, meta)[0]
