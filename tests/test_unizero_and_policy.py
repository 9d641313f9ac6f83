"""The UniZero variant on images and vectors, and the squashed-Gaussian policy."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from model_helpers import randomise

from comet.model import WorldModel, WorldModelConfig
from comet.model.heads import SimNorm
from comet.model.masks import allowed, block_tokens
from comet.model.squashed_gaussian import SquashedGaussian
from comet.model.unizero import UniZeroModel, unizero_config


def test_unizero_mask_is_plain_causal():
    meta = block_tokens(1, torch.zeros(1, dtype=torch.long), 5)
    mask = allowed(meta, meta, actions_see_past_actions=True)[0]
    assert torch.equal(mask, torch.tril(torch.ones(10, 10, dtype=torch.bool)))


@pytest.mark.parametrize("space", [gym.spaces.Box(0, 255, (64, 64, 3), np.uint8),
                                   gym.spaces.Box(-1, 1, (4,), np.float32)])
def test_unizero_cache_matches_full_forward_and_trains_the_encoder(space):
    config = unizero_config(embed_dim=32, num_heads=4, decision_heads=4, dropout=0.0,
                            num_actions=2, value_support_size=21, reward_support_size=21)
    model = randomise(UniZeroModel(config, space))
    obs = torch.as_tensor(np.stack([[space.sample() for _ in range(4)] for _ in range(2)]))
    actions = torch.randint(0, 2, (2, 4))
    full, states = model(obs, actions)
    assert states.shape == (2, 4, 1, 32)
    assert torch.allclose(states.sum(-1), torch.full((2, 4, 1), 32 / 8))  # SimNorm groups
    pred, ctx, state = model.initial_inference(obs[:, :2], actions[:, :1])
    assert torch.allclose(pred.value, full.prediction.value[:, 1], atol=1e-5)
    dyn, _, _ = model.recurrent_inference(ctx, state, actions[:, 1])
    assert torch.allclose(dyn.next_slots, full.dynamics.next_slots[:, 1], atol=1e-5)
    model.train()
    full, states = model(obs, actions)
    (full.prediction.value.square().mean() + full.dynamics.next_slots.mean()).backward()
    first_encoder_weight = next(model.encoder.parameters())
    assert first_encoder_weight.grad is not None and first_encoder_weight.grad.abs().sum() > 0


def test_simnorm_is_a_softmax_per_group_forward_and_backward():
    """The elementwise softmax SimNorm runs on the CPU against a direct float64 reference,
    a loop over the groups: values, gradients (a wrong sign or a missing term in the
    hand-written backward fails), and logits in the hundreds (no overflow: the max is
    subtracted)."""
    torch.manual_seed(0)
    x = torch.randn(3, 5, 32, dtype=torch.float64) * torch.tensor([1.0, 1.0, 300.0])[:, None, None]
    x.requires_grad_(True)
    weights = torch.randn(3, 5, 32, dtype=torch.float64)
    out = SimNorm(8)(x)
    (out * weights).sum().backward()
    reference = torch.zeros_like(x)
    for g in range(4):
        z = x.detach()[..., 8 * g:8 * (g + 1)]
        e = torch.exp(z - z.max(-1, keepdim=True).values)
        reference[..., 8 * g:8 * (g + 1)] = e / e.sum(-1, keepdim=True)
    assert torch.allclose(out, reference, atol=1e-12) and torch.isfinite(out).all()
    assert torch.autograd.gradcheck(lambda t: SimNorm(8)(t), (x[:1, :2].detach().clone()
                                                             .requires_grad_(True),))
    expected = torch.autograd.grad((torch.softmax(x.reshape(3, 5, 4, 8), -1).reshape(3, 5, 32)
                                    * weights).sum(), x)[0]
    assert torch.allclose(x.grad, expected, atol=1e-12)


def test_unizero_heads_are_lightzeros_and_start_at_zero():
    """LightZero's UniZero heads (Linear(E, E), GELU tanh, Linear; no LayerNorm), their
    output layers zero at the start, the next-state head's too although SimNorm follows
    it: the first predicted next state is SimNorm of zeros, 1/8 everywhere, and the first
    reward, value and policy are 0 and uniform."""
    config = unizero_config(embed_dim=32, num_heads=4, decision_heads=4, dropout=0.0,
                            num_actions=3, value_support_size=21, reward_support_size=21)
    model = UniZeroModel(config, gym.spaces.Box(-1, 1, (4,), np.float32)).eval()
    wm = model.world_model
    for head in (wm.next_slot_head, wm.reward_head, wm.value_net.head, wm.policy_net.head):
        kinds = [type(m) for m in head]
        assert kinds[:3] == [torch.nn.Linear, torch.nn.GELU, torch.nn.Linear]
        assert head[0].weight.shape == (32, 32) and head[1].approximate == "tanh"
        assert not head[2].weight.any() and not head[2].bias.any()
    assert not any(isinstance(m, torch.nn.LayerNorm) for h in (wm.reward_head, wm.value_net.head)
                   for m in h)
    obs = torch.randn(2, 3, 4)
    full, _ = model(obs, torch.randint(0, 3, (2, 3)))
    assert torch.allclose(full.dynamics.next_slots, torch.full((2, 3, 1, 32), 1 / 8))
    assert not full.dynamics.reward.any() and not full.prediction.value.any()
    assert not full.prediction.policy.any()
    # COMET keeps the release's heads: LN, Linear(E, 4E), LN, GELU, Linear
    comet = WorldModel(WorldModelConfig(num_slots=2, slot_dim=8, embed_dim=32, num_heads=4))
    assert [type(m) for m in comet.reward_head] == [torch.nn.LayerNorm, torch.nn.Linear,
                                                    torch.nn.LayerNorm, torch.nn.GELU,
                                                    torch.nn.Linear]
    assert comet.reward_head[1].weight.shape == (128, 32)


def test_unizero_rejects_bad_spaces():
    config = unizero_config(embed_dim=32, num_heads=4, decision_heads=4)
    with pytest.raises(ValueError):
        UniZeroModel(config, gym.spaces.Box(0, 1, (3, 4, 5)))
    with pytest.raises(ValueError, match="num_slots=1"):
        UniZeroModel(WorldModelConfig(embed_dim=32, num_heads=4, decision_heads=4),
                     gym.spaces.Box(0, 1, (4,)))


def test_squashed_gaussian_density_integrates_to_one():
    dist = SquashedGaussian(torch.tensor([[0.3]], dtype=torch.float64),
                            torch.tensor([[math.log(0.8)]], dtype=torch.float64))
    a = torch.linspace(-1 + 1e-7, 1 - 1e-7, 200001, dtype=torch.float64)[:, None, None]
    density = dist.log_prob(a).exp()[:, 0]
    assert torch.trapezoid(density, a[:, 0, 0]).item() == pytest.approx(1.0, abs=1e-4)
    # matches the change of variables p(a) = N(atanh a) / (1 - a^2)
    x = torch.tensor([[[0.5]]], dtype=torch.float64)
    u = torch.atanh(x)
    normal = torch.exp(-0.5 * ((u - 0.3) / 0.8) ** 2) / (0.8 * math.sqrt(2 * math.pi))
    assert torch.allclose(dist.log_prob(x).exp(), (normal / (1 - x**2))[..., 0])


def test_squashed_gaussian_samples():
    dist = SquashedGaussian(torch.tensor([0.5, -1.0]), torch.tensor([-2.0, -2.0]))
    s = dist.sample(5000, torch.Generator().manual_seed(0))
    assert s.shape == (5000, 2) and s.abs().max() < 1
    assert torch.allclose(s.mean(0), torch.tanh(torch.tensor([0.5, -1.0])), atol=0.02)


def test_continuous_world_model_policy_distribution():
    config = WorldModelConfig(num_slots=2, slot_dim=8, embed_dim=16, num_heads=2,
                              decision_heads=2, continuous=True, num_actions=3,
                              value_support_size=21, reward_support_size=21)
    model = WorldModel(config).eval()
    out = model(torch.randn(2, 3, 2, 8), torch.rand(2, 3, 3) * 2 - 1)
    assert out.prediction.policy.shape == (2, 3, 6)
    dist = model.policy_distribution(out.prediction.policy)
    assert torch.allclose(dist.mode(), torch.zeros(2, 3, 3))  # zero-initialised head
    with pytest.raises(ValueError, match="must end in dimension 3"):
        model(torch.randn(2, 3, 2, 8), torch.rand(2, 3, 2))
