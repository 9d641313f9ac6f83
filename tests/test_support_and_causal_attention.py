"""Value support and object-causal attention against direct float64 references."""

import math

import pytest
import torch

from comet.model.causal_attention import causal_weights, object_causal_attention
from comet.model.support import (
    from_logits,
    inverse_scalar_transform,
    scalar_transform,
    support,
    to_two_hot,
)


def naive_causal_weights(alpha):
    """C[i][j] = sum_ab w_i[a] G[a][b] w_j[b] by loops, float64."""
    g = [[1, 1, 0], [0, 1, 0], [0, 0, 1]]
    b, k = alpha.shape
    out = torch.zeros(b, k + 1, k + 1, dtype=torch.float64)
    for n in range(b):
        w = [[1.0, 0.0, 0.0]] + [[0.0, float(a), 1.0 - float(a)] for a in alpha[n]]
        for i in range(k + 1):
            for j in range(k + 1):
                out[n, i, j] = sum(w[i][x] * g[x][y] * w[j][y] for x in range(3) for y in range(3))
    return out


def naive_attention(q, k, v, alpha):
    q, k, v = q.double(), k.double(), v.double()
    c = naive_causal_weights(alpha)
    b, h, t, d = q.shape
    out = torch.zeros(b, h, t, d, dtype=torch.float64)
    for n in range(b):
        for head in range(h):
            for i in range(t):
                scores = [sum(q[n, head, i, x] * k[n, head, j, x] for x in range(d)) / math.sqrt(d)
                          for j in range(t)]
                m = max(scores)
                e = [math.exp(s - m) for s in scores]
                p = [e[j] / sum(e) * c[n, i, j] for j in range(t)]
                z = sum(p) + 1e-8
                for j in range(t):
                    out[n, head, i] += p[j] / z * v[n, head, j]
    return out


def test_causal_weights_entries():
    alpha = torch.rand(5, 4, dtype=torch.float64)
    c = causal_weights(alpha)
    assert torch.allclose(c, naive_causal_weights(alpha))
    a = alpha[0]
    assert c[0, 0, 0] == 1 and torch.allclose(c[0, 0, 1:], a)
    assert torch.all(c[0, 1:, 0] == 0)
    assert torch.allclose(c[0, 1, 2], a[0] * a[1] + (1 - a[0]) * (1 - a[1]))


def test_object_causal_attention_matches_naive():
    g = torch.Generator().manual_seed(0)
    q, k, v = (torch.randn(2, 3, 5, 4, generator=g) for _ in range(3))
    alpha = torch.rand(2, 4, generator=g)
    ours = object_causal_attention(q, k, v, alpha)
    assert torch.allclose(ours.double(), naive_attention(q, k, v, alpha), atol=1e-5)
    # rows of the effective attention sum to 1: attending to a constant v returns it
    ones = object_causal_attention(q, k, torch.ones_like(v), alpha)
    assert torch.allclose(ones, torch.ones_like(ones), atol=1e-5)


@pytest.mark.parametrize("layers", [1, 2])
def test_the_decision_transformer_equals_a_pass_over_every_token_in_every_block(layers):
    """The last block computes the target token's row alone; the reference runs every
    token through every block (float64) and reads the target's."""
    from comet.model.causal_attention import ObjectCausalTransformer, object_causal_probs

    torch.manual_seed(0)
    net = ObjectCausalTransformer(8, 2, layers, 0.0).double()
    slots, alpha = torch.randn(5, 4, 8, dtype=torch.float64), torch.rand(5, 4, dtype=torch.float64)
    x = torch.cat([net.target.expand(5, 1, -1), slots], dim=1)
    for block in net.blocks:
        attn = block["attn"]
        h = block["ln_1"](x)
        q, k, v = attn.qkv(h).view(5, 5, 3, 2, 4).permute(2, 0, 3, 1, 4)
        x = x + attn.proj((object_causal_probs(q, k, alpha) @ v).transpose(1, 2).reshape(5, 5, 8))
        x = x + block["mlp"](block["ln_2"](x))
    torch.testing.assert_close(net(slots, alpha), net.ln_f(x[:, 0]))


def test_alpha_zero_slot_gives_target_nothing():
    g = torch.Generator().manual_seed(1)
    q, k, v = (torch.randn(1, 2, 4, 3, generator=g) for _ in range(3))
    alpha = torch.tensor([[0.0, 0.7, 0.9]])
    base = object_causal_attention(q, k, v, alpha)[:, :, 0]
    v2 = v.clone()
    v2[:, :, 1] = 100.0  # slot 1 (token 1) has alpha 0
    assert torch.allclose(object_causal_attention(q, k, v2, alpha)[:, :, 0], base, atol=1e-5)
    v3 = v.clone()
    v3[:, :, 2] = 100.0  # slot 2 has alpha 0.7: the target token does read it
    assert not torch.allclose(object_causal_attention(q, k, v3, alpha)[:, :, 0], base, atol=1e-3)


def test_bad_alpha_shape():
    with pytest.raises(ValueError):
        causal_weights(torch.rand(4))


def test_scalar_transform_values_and_round_trip():
    x = torch.tensor([0.0, 1.0, 3.0, -3.0, 99.0], dtype=torch.float64)
    expected = torch.sign(x) * (torch.sqrt(x.abs() + 1) - 1) + 0.001 * x
    assert torch.allclose(scalar_transform(x), expected)
    xs = torch.linspace(-1000, 1000, 2001, dtype=torch.float64)
    assert torch.allclose(inverse_scalar_transform(scalar_transform(xs)), xs, atol=1e-8)
    xs32 = torch.linspace(-300, 300, 1201)
    assert torch.allclose(inverse_scalar_transform(scalar_transform(xs32)), xs32, atol=2e-4)


@pytest.mark.parametrize("size,limit", [(601, 1000.0), (101, 50.0)])
def test_two_hot_round_trip(size, limit):
    bins = support(size)
    assert bins[0] == -(size // 2) and bins[-1] == size // 2 and len(bins) == size
    x = torch.cat([torch.linspace(-limit, limit, 997), torch.tensor([0.0, 0.04, 1.0, -1.0])])
    target = to_two_hot(x, bins)
    assert torch.allclose(target.sum(-1), torch.ones_like(x))
    assert ((target > 0).sum(-1) <= 2).all()
    # log of the two-hot target as logits decodes back to x (zero bins -> -inf weight)
    decoded = from_logits(torch.log(target.clamp_min(1e-30)), bins)
    assert torch.allclose(decoded, x, rtol=1e-4, atol=2e-4)


def test_two_hot_clips_outside_the_support():
    bins = support(101)
    big = to_two_hot(torch.tensor([1e6, -1e6]), bins)
    assert big[0, -1] == 1 and big[1, 0] == 1


def test_support_size_checked():
    with pytest.raises(ValueError):
        support(100)
