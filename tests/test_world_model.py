"""World model: the mask against a rule-by-rule reference, KV-cache exactness, slot
permutation symmetry, no leak from the future, config and input checks, and overfitting."""


import copy

import pytest
import torch
from model_helpers import random_model, small_config
from torch import nn

from comet.model import WorldModel
from comet.model.masks import block_attention_mask, block_tokens

torch.manual_seed(0)


def reference_mask(k, blocks):
    """Direct transcription of SPEC §4's rules, one (query, key) pair at a time."""
    per = 2 * k
    t = per * blocks
    mask = torch.zeros(t, t, dtype=torch.bool)
    for q in range(t):
        qb, qp = divmod(q, per)
        q_slot, qi = qp < k, qp % k
        for key in range(t):
            kb, kp = divmod(key, per)
            k_slot, ki = kp < k, kp % k
            if kb > qb:
                continue
            if q_slot and k_slot:
                ok = True  # slots see all slots of blocks <= b
            elif q_slot and not k_slot:
                ok = kb < qb and ki == qi  # same-index action tokens of earlier blocks
            elif not q_slot and k_slot:
                ok = True  # actions see all slots of blocks <= b
            else:
                ok = key == q  # an action token sees only itself among actions
            mask[q, key] = ok
    return mask


@pytest.mark.parametrize("k,blocks", [(1, 1), (1, 4), (2, 3), (3, 1), (4, 5), (6, 10)])
def test_block_attention_mask_matches_rules(k, blocks):
    assert torch.equal(block_attention_mask(k, blocks), reference_mask(k, blocks))


def inputs(model, b=4, h=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = model.config
    slots = torch.randn(b, h, c.num_slots, c.slot_dim, generator=g)
    if c.continuous:
        actions = torch.rand(b, h, c.num_actions, generator=g) * 2 - 1
    else:
        actions = torch.randint(0, c.num_actions, (b, h), generator=g)
    return slots, actions


def test_zero_initialised_heads_start_neutral():
    model = WorldModel(small_config()).eval()
    slots, actions = inputs(model)
    out = model(slots, actions)
    assert torch.all(out.dynamics.next_slots == 0)
    assert torch.all(out.prediction.policy == 0)  # uniform policy
    assert torch.allclose(model.value_scalar(out.prediction.value), torch.zeros(4, 6), atol=1e-5)
    assert out.prediction.alpha_policy.min() > 0 and out.prediction.alpha_policy.max() < 1


@pytest.mark.parametrize("overrides", [{}, {"slot_dim": 32}, {"continuous": True, "num_actions": 2},
                                       {"residual_slots": True},
                                       {"num_slots": 1, "action_fusion": False,
                                        "object_causal": False, "actions_see_past_actions": True}])
def test_kv_cached_inference_equals_full_forward(overrides):
    model = random_model(**overrides)
    slots, actions = inputs(model, b=3, h=6)
    full = model(slots, actions)
    assert full.prediction.value.std() > 0  # the value head is randomised, not zero
    assert torch.allclose(model.sequence_values(slots, actions), full.prediction.value, atol=1e-6)
    picked = torch.tensor([[5, 0, 2], [1, 1, 4], [3, 5, 0]])  # per row, repeats allowed
    assert torch.allclose(model.sequence_values(slots, actions, blocks=picked),
                          full.prediction.value[torch.arange(3)[:, None], picked], atol=1e-5)
    # the picked blocks' rows alone through the last layer: the same sums in float64
    double = copy.deepcopy(model).double()
    s64, a64 = slots.double(), actions.double() if actions.is_floating_point() else actions
    torch.testing.assert_close(
        double.sequence_values(s64, a64, blocks=picked),
        double(s64, a64).prediction.value[torch.arange(3)[:, None], picked],
        rtol=0, atol=1e-12)
    for length in (1, 3, 5):
        pred, ctx = model.initial_inference(slots[:, :length], actions[:, :length - 1])
        t = length - 1
        assert torch.allclose(pred.policy, full.prediction.policy[:, t], atol=1e-5)
        assert torch.allclose(pred.value, full.prediction.value[:, t], atol=1e-5)
        dyn, next_pred, ctx2 = model.recurrent_inference(ctx, slots[:, t], actions[:, t])
        assert torch.allclose(dyn.next_slots, full.dynamics.next_slots[:, t], atol=1e-5)
        assert torch.allclose(dyn.reward, full.dynamics.reward[:, t], atol=1e-5)
        assert len(ctx2) == len(ctx) + 2 * model.config.num_slots
        # the step that appends predicted slots equals a full pass over those slots
        imagined = torch.cat([slots[:, :t + 1], dyn.next_slots[:, None]], dim=1)
        ref = model(imagined, actions[:, :t + 2])
        assert torch.allclose(next_pred.policy, ref.prediction.policy[:, t + 1], atol=1e-5)
        assert torch.allclose(next_pred.value, ref.prediction.value[:, t + 1], atol=1e-5)
        # and a second imagined step from the cache matches too
        dyn2, pred2, _ = model.recurrent_inference(ctx2, dyn.next_slots, actions[:, t + 1])
        assert torch.allclose(dyn2.next_slots, ref.dynamics.next_slots[:, t + 1], atol=1e-5)


def test_residual_slots_predict_the_change_from_the_current_slot():
    """With residual_slots the (zero-initialised) head starts at "nothing moves", and
    the next slots are always the current slots plus the plain head's output."""
    model = WorldModel(small_config(residual_slots=True)).eval()
    slots, actions = inputs(model)
    assert torch.equal(model(slots, actions).dynamics.next_slots, slots)
    trained = random_model(residual_slots=True)
    plain = random_model()
    plain.load_state_dict(trained.state_dict())
    out, ref = trained(slots, actions), plain(slots, actions)
    assert torch.allclose(out.dynamics.next_slots, slots + ref.dynamics.next_slots, atol=1e-6)
    assert torch.allclose(out.dynamics.reward, ref.dynamics.reward)
    with pytest.raises(ValueError, match="residual_slots"):
        small_config(residual_slots=True, simnorm_groups=4)


def test_rows_with_different_start_blocks_match_their_own_forward():
    """Training shares one attention mask across rows (their token patterns differ only
    by a shift of blocks); each row must still equal its own pass at its own start."""
    model = random_model(max_blocks=12)
    slots, actions = inputs(model, b=3, h=5)
    start = torch.tensor([0, 3, 7])
    out = model(slots, actions, start)
    for row, first in enumerate(start.tolist()):
        own = model(slots[row:row + 1], actions[row:row + 1], first)
        assert torch.allclose(out.prediction.value[row], own.prediction.value[0], atol=1e-5)
        assert torch.allclose(out.dynamics.next_slots[row], own.dynamics.next_slots[0],
                              atol=1e-5)
    assert not torch.allclose(out.prediction.value[1], model(slots[1:2], actions[1:2], 0)
                              .prediction.value[0], atol=1e-4)  # positions do count
    meta = block_tokens(model.config.num_slots, start, 5)
    x = torch.randn(3, len(meta), model.config.embed_dim)
    per_row, _ = model.backbone(x, meta)
    shared, _ = model.backbone(x, meta, shared_pattern=True)
    assert torch.allclose(shared, per_row, atol=1e-6)


def test_left_padded_histories_match_their_own_forward():
    model = random_model()
    slots, actions = inputs(model, b=3, h=5)
    lengths = torch.tensor([5, 2, 1])
    pred, ctx = model.initial_inference(slots, actions[:, :4], lengths)
    for row, n in enumerate(lengths.tolist()):
        own = model(slots[row:row + 1, 5 - n:], actions[row:row + 1, 5 - n:])
        assert torch.allclose(pred.value[row], own.prediction.value[0, -1], atol=1e-5)
    dyn, _, _ = model.recurrent_inference(ctx, slots[:, -1], actions[:, -1])
    own = model(slots[1:2, 3:], actions[1:2, 3:])
    assert torch.allclose(dyn.next_slots[1], own.dynamics.next_slots[0, -1], atol=1e-5)


def test_slot_permutation_equivariance():
    model = random_model()
    slots, actions = inputs(model)
    perm = torch.tensor([2, 0, 1])
    a = model(slots, actions)
    b = model(slots[:, :, perm], actions)
    assert torch.allclose(b.dynamics.next_slots, a.dynamics.next_slots[:, :, perm], atol=1e-5)
    assert torch.allclose(b.dynamics.reward, a.dynamics.reward, atol=1e-5)
    assert torch.allclose(b.prediction.policy, a.prediction.policy, atol=1e-5)
    assert torch.allclose(b.prediction.value, a.prediction.value, atol=1e-5)
    assert torch.allclose(b.prediction.alpha_value, a.prediction.alpha_value[:, :, perm], atol=1e-5)


def test_future_blocks_do_not_leak():
    model = random_model()
    slots, actions = inputs(model, b=2, h=6)
    a = model(slots, actions)
    slots2, actions2 = slots.clone(), actions.clone()
    slots2[:, 4:] = torch.randn_like(slots2[:, 4:])
    actions2[:, 3:] = (actions2[:, 3:] + 1) % 4
    b = model(slots2, actions2)
    # predictions at s_t use actions < t; dynamics at t use s_<=t and a_t
    assert torch.allclose(a.prediction.value[:, :4], b.prediction.value[:, :4], atol=1e-6)
    assert torch.allclose(a.dynamics.next_slots[:, :3], b.dynamics.next_slots[:, :3], atol=1e-6)
    assert not torch.allclose(a.prediction.value[:, 4], b.prediction.value[:, 4], atol=1e-4)
    assert not torch.allclose(a.dynamics.next_slots[:, 3], b.dynamics.next_slots[:, 3], atol=1e-4)


def test_slot_tokens_do_not_see_their_own_action():
    model = random_model()
    slots, actions = inputs(model, b=2, h=3)
    a = model(slots, actions)
    actions[:, 2] = (actions[:, 2] + 1) % 4
    b = model(slots, actions)
    assert torch.allclose(a.prediction.policy[:, 2], b.prediction.policy[:, 2], atol=1e-6)
    assert not torch.allclose(a.dynamics.reward[:, 2], b.dynamics.reward[:, 2], atol=1e-4)


def test_bad_inputs_are_rejected():
    model = random_model()
    slots, actions = inputs(model, h=4)
    with pytest.raises(ValueError, match="slots must be"):
        model(slots[..., :5], actions)
    with pytest.raises(ValueError, match="actions must start"):
        model(slots, actions[:, :3])
    with pytest.raises(ValueError, match="discrete actions must lie"):
        model(slots, actions + 10)
    with pytest.raises(ValueError, match="max_blocks"):
        model(slots, actions, start_block=14)
    with pytest.raises(ValueError, match="lengths"):
        model.initial_inference(slots, actions[:, :3], torch.tensor([0, 1, 2, 3]))
    for bad in [dict(embed_dim=30), dict(dropout=1.5), dict(value_support_size=20),
                dict(num_slots=0), dict(action_fusion=False)]:
        with pytest.raises(ValueError):
            small_config(**bad)


def test_overfits_a_handful_of_sequences():
    torch.manual_seed(0)
    model = WorldModel(small_config(num_layers=2)).train()
    slots, actions = inputs(model, b=4, h=5, seed=3)
    g = torch.Generator().manual_seed(4)
    reward_t = torch.randint(0, 21, (4, 5), generator=g)
    value_t = torch.randint(0, 21, (4, 5), generator=g)
    policy_t = torch.randint(0, 4, (4, 5), generator=g)
    ce = nn.CrossEntropyLoss()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)

    def loss_fn():
        out = model(slots, actions)
        obs = ((out.dynamics.next_slots[:, :-1] - slots[:, 1:]) ** 2).mean()
        return (obs + ce(out.dynamics.reward.flatten(0, 1), reward_t.flatten())
                + ce(out.prediction.value.flatten(0, 1), value_t.flatten())
                + ce(out.prediction.policy.flatten(0, 1), policy_t.flatten()))

    first = loss_fn().item()
    for _ in range(300):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    model.eval()
    assert loss_fn().item() < 0.05 * first and loss_fn().item() < 0.3
