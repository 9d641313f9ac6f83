"""The nanoGPT-style backbone, with a KV cache whose attention mask is computed from
token metadata (see ``masks``), so a context may be any gathered set of cached tokens."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from comet.model.layers import maybe_dropout
from comet.model.masks import TokenMeta, allowed


@dataclass
class Context:
    """Cached keys and values of a batch of token sequences: per layer (B, heads, T, d),
    with the tokens' metadata (B, T). Immutable: ``extend`` returns a new Context."""

    keys: list[torch.Tensor]
    values: list[torch.Tensor]
    meta: TokenMeta

    def __len__(self) -> int:
        return len(self.meta)

    @property
    def batch_size(self) -> int:
        return self.meta.kind.shape[0]

    def tail(self, num_tokens: int) -> Context:
        """The last ``num_tokens`` tokens (e.g. the 2K a search expansion added)."""
        return Context([k[:, :, -num_tokens:] for k in self.keys],
                       [v[:, :, -num_tokens:] for v in self.values],
                       TokenMeta(*(getattr(self.meta, f)[:, -num_tokens:]
                                   for f in ("kind", "block", "index", "valid"))))

    @staticmethod
    def cat(contexts: list[Context]) -> Context:
        """Join contexts along the token axis (e.g. root history + the chunks of a path)."""
        layers = range(len(contexts[0].keys))
        return Context([torch.cat([c.keys[i] for c in contexts], dim=2) for i in layers],
                       [torch.cat([c.values[i] for c in contexts], dim=2) for i in layers],
                       TokenMeta.cat([c.meta for c in contexts]))

    def rows(self, index: torch.Tensor) -> Context:
        """The contexts of some batch rows (index: (B',) long)."""
        return Context([k[index] for k in self.keys], [v[index] for v in self.values],
                       self.meta.rows(index))


def take_rows(x: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """x (B, T, ...) at rows (B, R) long -> (B, R, ...)."""
    index = rows.reshape(*rows.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
    return x.gather(1, index)


class CausalSelfAttention(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        if width % heads:
            raise ValueError(f"embed_dim {width} is not divisible by {heads} heads")
        self.heads = heads
        self.dropout = dropout
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.resid_dropout = maybe_dropout(dropout)

    def forward(self, x, mask, past_k=None, past_v=None, rows=None):
        """x (B, T, E) new tokens; mask (B, T, T_past + T); returns (y, keys, values)
        with keys and values (B, heads, T_past + T, d) of the past and new tokens.
        ``rows`` (B, R) long: the outputs of those tokens alone, y (B, R, E)."""
        b, t, e = x.shape
        d = e // self.heads
        if rows is None:
            q, k, v = self.qkv(x).view(b, t, 3, self.heads, d).permute(2, 0, 3, 1, 4)
        else:  # keys and values of every token, queries of the rows'
            k, v = F.linear(x, self.qkv.weight[e:], self.qkv.bias[e:]).view(
                b, t, 2, self.heads, d).permute(2, 0, 3, 1, 4)
            x, t = take_rows(x, rows), rows.shape[1]
            q = F.linear(x, self.qkv.weight[:e], self.qkv.bias[:e]).view(
                b, t, self.heads, d).transpose(1, 2)
            mask = take_rows(mask.expand(b, -1, -1), rows)
        keys = k if past_k is None else torch.cat([past_k, k], dim=2)
        values = v if past_v is None else torch.cat([past_v, v], dim=2)
        y = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask[:, None],
                                           dropout_p=self.dropout if self.training else 0.0)
        y = y.transpose(1, 2).reshape(b, t, e)
        return self.resid_dropout(self.proj(y)), keys, values


class Block(nn.Module):
    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.ln_1 = nn.LayerNorm(width)
        self.attn = CausalSelfAttention(width, heads, dropout)
        self.ln_2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, 4 * width), nn.GELU(),
                                 nn.Linear(4 * width, width), maybe_dropout(dropout))

    def forward(self, x, mask, past_k=None, past_v=None, rows=None):
        a, k, v = self.attn(self.ln_1(x), mask, past_k, past_v, rows)
        x = (x if rows is None else take_rows(x, rows)) + a
        return x + self.mlp(self.ln_2(x)), k, v


class Backbone(nn.Module):
    """Pre-LN transformer blocks and a final LayerNorm over token embeddings."""

    def __init__(self, width: int, heads: int, layers: int, dropout: float,
                 actions_see_past_actions: bool = False):
        super().__init__()
        self.heads = heads
        self.actions_see_past_actions = actions_see_past_actions
        self.blocks = nn.ModuleList(Block(width, heads, dropout) for _ in range(layers))
        self.ln_f = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor, meta: TokenMeta, context: Context | None = None,
                shared_pattern: bool = False, rows: torch.Tensor | None = None):
        """Run new tokens x (B, T, E) with metadata ``meta`` after an optional cached
        ``context``. Returns (outputs (B, T, E), the context extended by these tokens).
        ``shared_pattern``: every row has the same token pattern (kinds, indices and
        blocks up to a shift, no padding), as in teacher-forced training, so one row's
        attention mask serves them all. ``rows`` (B, R) long: only those tokens' outputs
        (B, R, E) are wanted, so the last layer computes their rows alone (the target
        network's values read a quarter of its tokens)."""
        # Without a context (teacher forcing, a root's history), nothing is joined to
        # the new keys: a cat with an empty past would copy every layer's keys and values.
        layers = len(self.blocks)
        past_keys, past_values = ([None] * layers, [None] * layers) if context is None else (
            context.keys, context.values)
        keys_meta = meta if context is None else TokenMeta.cat([context.meta, meta])
        if shared_pattern:
            first = torch.zeros(1, dtype=torch.long, device=x.device)
            mask = allowed(meta.rows(first), keys_meta.rows(first), self.actions_see_past_actions)
        else:
            mask = allowed(meta, keys_meta, self.actions_see_past_actions)
        keys, values = [], []
        last = len(self.blocks) - 1
        for i, (block, past_k, past_v) in enumerate(zip(self.blocks, past_keys, past_values,
                                                         strict=True)):
            x, k, v = block(x, mask, past_k, past_v, rows if i == last else None)
            keys.append(k)
            values.append(v)
        return self.ln_f(x), Context(keys, values, keys_meta)
