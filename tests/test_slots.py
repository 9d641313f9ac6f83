"""Slot Attention, the extractors, oracle slots, checkpoints and FG-ARI."""

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from comet.envs import make_env
from comet.errors import CometError
from comet.slots import OracleExtractor, build_extractor, load_extractor, save_extractor
from comet.slots.decoders import SoftPositionEmbedding
from comet.slots.metrics import adjusted_rand_index, fg_ari
from comet.slots.probe import object_slots, probe_accuracy
from comet.slots.slot_attention import SlotAttention
from comet.slots.vit import ViT, ViTConfig

ROOT = Path(__file__).resolve().parents[1]

TINY = {
    "slate": ["num_slots=4", "slot_dim=32", "mlp_hidden=32", "cnn_channels=16", "cnn_stride=4",
              "vocab_size=32", "dvae_channels=16", "d_model=32", "decoder_layers=1",
              "decoder_heads=2", "dropout=0.0", "warmup_steps=1", "tau_steps=10"],
    "dinosaur": ["num_slots=4", "slot_dim=32", "image_size=64", "backbone=patches:8",
                 "decoder_hidden=[64,64]"],
    "dinosaur_pixel_masks": ["num_slots=4", "slot_dim=32", "image_size=64", "backbone=patches:8",
                             "decoder_hidden=[64,64]", "pixel_masks=true"],
    "dinosaur_positions": ["num_slots=4", "slot_dim=32", "image_size=64",
                           "backbone=patches:8", "decoder_hidden=[64,64]", "pixel_masks=true",
                           "slot_positions=true"],
    "slotcontrast": ["num_slots=4", "slot_dim=32", "image_size=56",
                     "backbone=vit_small_patch14_dinov2.lvd142m",
                     "backbone_vit={dim: 32, depth: 2, heads: 2}", "decoder_hidden=[64]",
                     "contrastive_weight=0.5", "clip_length=2"],
    "slotcontrast_positions": ["num_slots=4", "slot_dim=32", "image_size=56",
                               "backbone=vit_small_patch14_dinov2.lvd142m",
                               "backbone_vit={dim: 32, depth: 2, heads: 2}",
                               "decoder_hidden=[64]", "clip_length=2", "slot_positions=true"],
}


def frames(n=8, task="RandomObjs", seed=0):
    env = make_env(task)
    out = []
    for i in range(n):
        obs, _ = env.reset(seed=seed + i)
        out.append(obs)
    return torch.from_numpy(np.stack(out))


def test_slot_attention_is_permutation_equivariant():
    torch.manual_seed(0)
    sa = SlotAttention(5, 16, 8, iterations=3)
    inputs = torch.randn(2, 30, 8)
    init = torch.randn(2, 5, 16)
    perm = torch.tensor([3, 0, 4, 1, 2])
    a, attn_a = sa(inputs, init)
    b, attn_b = sa(inputs, init[:, perm])
    assert torch.allclose(b, a[:, perm], atol=1e-5)
    assert torch.allclose(attn_b, attn_a[:, perm], atol=1e-5)
    assert torch.allclose(attn_a.sum(dim=1), torch.ones(2, 30), atol=1e-5)  # softmax over slots
    # and invariant to the order of the inputs
    order = torch.randperm(30)
    c, attn_c = sa(inputs[:, order], init)
    assert torch.allclose(c, a, atol=1e-5)
    assert torch.allclose(attn_c, attn_a[:, :, order], atol=1e-5)


def test_slot_attention_init_modes():
    sa = SlotAttention(4, 8, 8, init="learned")
    x = torch.randn(3, 10, 8)
    assert torch.equal(sa(x)[0], sa(x)[0])  # fixed learned init: deterministic
    g = SlotAttention(4, 8, 8, init="gaussian")
    assert not torch.equal(g(x)[0], g(x)[0])  # resampled every call
    with pytest.raises(ValueError):
        g(x, init_slots=torch.zeros(3, 5, 8))
    with pytest.raises(ValueError):
        SlotAttention(4, 8, 8, init="bogus")


@pytest.mark.parametrize("name", ["dinosaur", "slate"])
def test_seeding_follows_the_given_slots(name):
    """Seeded runs start from the given slots: permuting the seed permutes the result,
    the first frame runs twice (prior, then seeded), and a seeded result differs from a
    fresh one. (Slot order along episodes of a trained extractor is measured by
    benchmarks/pretrain_extractor.py.)"""
    torch.manual_seed(0)
    extractor = build_extractor(name, overrides=TINY[name]).eval()
    frame = frames(1, "ObjectGoal")
    with torch.no_grad():
        torch.manual_seed(5)
        slots, _ = extractor.encode(frame)
        torch.manual_seed(5)
        prior, _ = extractor.slots_from_images(extractor_images(extractor, frame), None)
        again, _ = extractor.slots_from_images(extractor_images(extractor, frame), prior)
        assert torch.allclose(slots, again, atol=1e-6)  # reset: prior, then seeded once
        perm = torch.tensor([2, 3, 0, 1])
        a, masks_a = extractor.encode(frame, slots)
        b, masks_b = extractor.encode(frame, slots[:, perm])
        assert torch.allclose(b, a[:, perm], atol=1e-5)
        assert torch.allclose(masks_b, masks_a[:, perm], atol=1e-5)
        fresh, _ = extractor.encode(frame)
        assert not torch.allclose(fresh, a, atol=1e-3)


def extractor_images(extractor, batch):
    from comet.slots.extractor import to_images

    return to_images(batch, extractor.config.image_size)


@pytest.mark.parametrize("name", list(TINY))
def test_extractors_shapes_and_learning(name):
    torch.manual_seed(0)
    extractor = build_extractor(name.split("_")[0], overrides=TINY[name])
    c = extractor.config
    batch = frames(8)
    slots, masks = extractor.encode(batch)
    width = c.slot_dim + (2 if name.endswith("positions") else 0)  # then the slot's (x, y)
    assert extractor.slot_dim == width
    assert slots.shape == (8, c.num_slots, width)
    assert masks.shape[:2] == (8, c.num_slots)
    assert torch.allclose(masks.sum(dim=1), torch.ones_like(masks[:, 0]), atol=1e-5)
    float_slots, _ = extractor.eval().encode(batch.permute(0, 3, 1, 2).float() / 255)
    assert float_slots.shape == slots.shape
    extractor.train()
    images = torch.nn.functional.interpolate(batch.permute(0, 3, 1, 2).float() / 255,
                                             size=(c.image_size,) * 2)
    if name.startswith("slotcontrast"):
        images = torch.stack([images, images.roll(1, dims=-1)], dim=1)  # clips of 2 frames
    opt = torch.optim.Adam([p for p in extractor.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for step in range(60):
        torch.manual_seed(step)
        loss = extractor.loss(images, step)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])


@pytest.mark.parametrize("name", ["dinosaur_pixel_masks", "slate"])
def test_segmentations_are_the_attention_and_where_it_has_them_the_decoder_masks(name):
    torch.manual_seed(0)
    extractor = build_extractor(name.split("_")[0], overrides=TINY[name]).eval()
    batch = frames(4)
    torch.manual_seed(1)
    kinds = extractor.segmentations(batch)
    torch.manual_seed(1)  # the same draw of the slot prior
    slots, attention = extractor.encode(batch)
    assert torch.equal(kinds["attention"], attention)
    if name == "slate":  # its segmentation is its attention: one reading only
        assert list(kinds) == ["attention"]
        return
    decoder = extractor.slot_masks(slots, attention)
    assert torch.equal(kinds["decoder"], decoder)
    assert decoder.shape[-1] == 64 and attention.shape[-1] == 8  # pixels against patches
    assert not torch.allclose(torch.nn.functional.interpolate(attention, size=64), decoder,
                              atol=1e-2)


def test_raw_patch_inputs_tell_same_coloured_objects_apart_by_position():
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur"])  # patches:8
    image = torch.zeros(1, 3, 64, 64)
    image[:, 0, 0:8, 0:8] = image[:, 0, 40:48, 40:48] = 1.0  # two identical red patches
    feats = extractor.features(image)
    first, second = 0, 5 * 8 + 5
    assert torch.equal(feats[0, first], feats[0, second])  # the pixels alone are the same
    inputs = extractor.project(feats)
    assert not torch.allclose(inputs[0, first], inputs[0, second], atol=1e-3)


def test_pixel_mask_decoder_against_a_per_pixel_loop():
    from comet.slots.decoders import MLPDecoder
    torch.manual_seed(0)
    decoder = MLPDecoder(8, 3 * 4, num_patches=5, hidden=(16,), alphas_per_patch=4).double()
    slots = torch.randn(2, 3, 8, dtype=torch.float64)
    recon, masks = decoder(slots)
    out = decoder.mlp(slots[:, :, None] + decoder.pos)  # (B, K, N, 12 + 4)
    for b, n, ch, a in itertools.product(range(2), range(5), range(3), range(4)):
        alpha = torch.softmax(out[b, :, n, 12 + a], dim=0)
        assert torch.allclose(masks[b, :, n, a], alpha)
        expect = (alpha * out[b, :, n, ch * 4 + a]).sum()  # Unfold's order: channel, cell
        assert torch.allclose(recon[b, n, ch * 4 + a], expect)
    assert torch.allclose(decoder.masks(slots), masks)  # the masks alone, from alpha rows
    linear = MLPDecoder(8, 3 * 4, num_patches=5, hidden=(), alphas_per_patch=4).double()
    assert torch.allclose(linear.masks(slots), linear(slots)[1])  # first layer = last


def test_pixel_masks_lie_where_unfold_takes_the_pixels_from():
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_pixel_masks"]).eval()
    slots, _ = extractor.encode(frames(2))
    masks = extractor.slot_masks(slots, None)
    assert masks.shape == (2, 4, 64, 64)
    assert torch.allclose(masks.sum(1), torch.ones(2, 64, 64), atol=1e-5)
    _, decoded = extractor.decoder(slots)  # (B, K, N, 64): slot 0's alphas as pixel values
    as_features = decoded[:, 0].repeat(1, 1, 3).transpose(1, 2)  # (B, 3 * 64, N)
    image = torch.nn.functional.fold(as_features, 64, kernel_size=8, stride=8)
    assert torch.allclose(image[:, 0], masks[:, 0])
    assert torch.allclose(extractor.features(image), decoded[:, 0].repeat(1, 1, 3))


def test_decode_fraction_is_the_loss_over_a_random_subset_of_patches():
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_pixel_masks"]
                                + ["decode_fraction=0.25"]).double().train()
    images = frames(3).permute(0, 3, 1, 2).double() / 255
    feats = extractor.features(images)
    slots, _ = extractor._slots(feats, None)
    torch.manual_seed(7)
    loss, masks = extractor._reconstruction_loss(feats, slots)
    torch.manual_seed(7)
    chosen = torch.randperm(64)[:16]  # 25% of the 8x8 patch grid
    full, full_masks = extractor.decoder(slots)
    assert torch.allclose(loss, ((full[:, chosen] - feats[:, chosen]) ** 2).mean())
    assert torch.allclose(masks, full_masks[:, :, chosen])
    assert not torch.allclose(loss, ((full - feats) ** 2).mean())
    extractor.eval()  # validation and segmentation decode every patch
    loss, masks = extractor._reconstruction_loss(feats, slots)
    assert masks.shape[2] == 64 and torch.allclose(loss, ((full - feats) ** 2).mean())
    with pytest.raises(CometError, match="decode_fraction"):
        build_extractor("dinosaur", overrides=TINY["dinosaur"] + ["decode_fraction=1.5"])


def test_feature_slot_configs_keep_their_own_defaults_and_share_the_checks():
    """DINOSAUR and Slot Contrast share one config base: each keeps its paper defaults,
    and the shared fields are validated for both, their own fields for each."""
    from comet.config import load_config
    from comet.slots import DinosaurConfig, SlotContrastConfig

    dino, contrast = DinosaurConfig(), SlotContrastConfig()
    assert (dino.num_slots, dino.image_size, dino.iterations, dino.init, dino.grad_clip,
            dino.steps, dino.warmup_steps) == (5, 224, 3, "gaussian", 1.0, 500_000, 10_000)
    assert (contrast.num_slots, contrast.image_size, contrast.iterations,
            contrast.first_iterations, contrast.init, contrast.grad_clip, contrast.steps,
            contrast.warmup_steps) == (7, 336, 2, 3, "learned", 0.05, 100_000, 2_500)
    assert contrast.backbone.startswith("vit_small_patch14_dinov2")
    for cls, bad in ((DinosaurConfig, "restarts=0"), (SlotContrastConfig, "first_iterations=0"),
                     (DinosaurConfig, "slot_dim=0"), (SlotContrastConfig, "slot_dim=0"),
                     (SlotContrastConfig, "decode_fraction=2"),
                     (DinosaurConfig, "first_iterations=3"), (SlotContrastConfig, "restarts=2")):
        with pytest.raises(CometError, match=bad.split("=")[0]):
            load_config(cls, overrides=[bad])


def naive_slot_attention_step(sa, inputs, slots, positions):
    """One iteration of Slot Attention with slot positions, a loop over slots and inputs:
    key_kn = k_n + W rel_kn and value_kn = v_n + W rel_kn, rel_kn the quadratic features
    of input n's position relative to slot k's (in RELATIVE_SCALE units)."""
    from comet.slots.slot_attention import RELATIVE_SCALE

    x = sa.norm_inputs(inputs)
    k_in, v_in = sa.to_k(x), sa.to_v(x)
    q = sa.to_q(sa.norm_slots(slots))
    b_size, n_slots, n_in = len(inputs), slots.shape[1], inputs.shape[1]
    logits = torch.zeros(b_size, n_slots, n_in, dtype=inputs.dtype)
    values = torch.zeros(b_size, n_slots, n_in, sa.slot_dim, dtype=inputs.dtype)
    for b, k, n in itertools.product(range(b_size), range(n_slots), range(n_in)):
        offset = sa.coords[n] - positions[b, k]
        dx, dy = offset * RELATIVE_SCALE
        rel = sa.to_relative(torch.stack([dx, dy, dx * dx, dy * dy, dx * dy]))
        logits[b, k, n] = q[b, k] @ (k_in[b, n] + rel) / sa.slot_dim**0.5
        values[b, k, n] = v_in[b, n] + rel
    attn = torch.softmax(logits, dim=1)
    weights = attn / (attn.sum(-1, keepdim=True) + sa.eps)
    new_positions = torch.zeros_like(positions)
    updates = torch.zeros_like(slots)
    for b, k in itertools.product(range(b_size), range(n_slots)):
        updates[b, k] = (weights[b, k, :, None] * values[b, k]).sum(0)
        new_positions[b, k] = (weights[b, k, :, None] * sa.coords).sum(0)
    new = sa.gru(updates.reshape(-1, sa.slot_dim), slots.reshape(-1, sa.slot_dim))
    new = new.view_as(slots)
    return new + sa.mlp(sa.norm_mlp(new)), new_positions, attn


def test_slot_positions_against_a_loop_over_slots_and_inputs():
    torch.manual_seed(0)
    sa = SlotAttention(3, 8, 6, iterations=1, grid=4).double()
    inputs = torch.randn(2, 16, 6, dtype=torch.float64)
    vectors = torch.randn(2, 3, 8, dtype=torch.float64)
    positions = torch.rand(2, 3, 2, dtype=torch.float64) * 2 - 1
    out, attn = sa(inputs, torch.cat([vectors, positions], -1))
    expect, expect_positions, expect_attn = naive_slot_attention_step(sa, inputs, vectors,
                                                                      positions)
    assert out.shape == (2, 3, 10)
    assert torch.allclose(out[..., :8], expect)
    assert torch.allclose(out[..., 8:], expect_positions)  # the attended cells' mean position
    assert torch.allclose(attn, expect_attn)
    assert torch.allclose(sa.coords[[0, 3, 12]], torch.tensor(
        [[-0.75, -0.75], [0.75, -0.75], [-0.75, 0.75]], dtype=torch.float64))  # x, y; row-major
    # where a slot starts decides what it takes: two identical inputs, two slots with
    # the same vector starting on one each differ (without positions they stay equal)
    two = SlotAttention(2, 8, 6, iterations=2, grid=4).double()
    same = torch.zeros(1, 16, 6, dtype=torch.float64)
    same[0, [0, 15], 0] = 5.0
    vector = vectors[:1, :1].expand(1, 2, 8)
    moved, _ = two(same, torch.cat([vector, two.coords[[0, 15]][None]], -1))
    assert not torch.allclose(moved[0, 0, :8], moved[0, 1, :8], atol=1e-4)
    plain = SlotAttention(2, 8, 6, iterations=2).double()
    alike, _ = plain(same, vector)
    assert torch.allclose(alike[0, 0], alike[0, 1])


def test_slot_positions_see_positions_only_relative_to_the_slots():
    """Moving every input cell and every slot by the same offset changes nothing but the
    slots' positions (no absolute position reaches the vectors), in Slot Attention and in
    the decoder, which draws each slot in its own frame."""
    torch.manual_seed(0)
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_positions"]).double()
    assert not any(isinstance(m, SoftPositionEmbedding) for m in extractor.project)
    images = frames(2).permute(0, 3, 1, 2).double() / 255
    init = extractor.slot_attention.initial_slots(2).double()
    slots, attn = extractor.slots_from_images(images, init)
    recon, masks = extractor.decoder(slots)
    offset = torch.tensor([0.3, -0.2], dtype=torch.float64)
    for module in (extractor.slot_attention, extractor.decoder):
        module.coords += offset
    shifted = init.clone()
    shifted[..., -2:] += offset
    moved, moved_attn = extractor.slots_from_images(images, shifted)
    assert torch.allclose(moved[..., :-2], slots[..., :-2], atol=1e-9)
    assert torch.allclose(moved[..., -2:], slots[..., -2:] + offset, atol=1e-9)
    assert torch.allclose(moved_attn, attn, atol=1e-9)
    moved_recon, moved_masks = extractor.decoder(moved)
    assert torch.allclose(moved_recon, recon, atol=1e-9)
    assert torch.allclose(moved_masks, masks, atol=1e-9)


def test_restarts_keep_the_draw_that_reconstructs_each_image_best(tmp_path):
    """R draws of the prior (the same random numbers as one plain encode of R copies of
    the batch) and, per image, the one with the lowest feature reconstruction error."""
    from comet.slots.dinosaur import Dinosaur
    from comet.slots.extractor import to_images

    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_positions"]
                                + ["restarts=3"]).eval()
    batch = frames(4)
    images = to_images(batch, extractor.config.image_size)
    with torch.no_grad():
        torch.manual_seed(5)
        slots, attn = extractor.encode(batch)
        torch.manual_seed(5)
        every, every_attn = super(Dinosaur, extractor).encode_first(images.repeat(3, 1, 1, 1))
        error = (extractor.decoder(every)[0] - extractor.features(images).repeat(3, 1, 1)
                 ).pow(2).mean((1, 2)).view(3, 4)
    best = error.argmin(0)
    assert len(set(best.tolist())) > 1  # the draws differ, and not one wins everywhere
    for i in range(4):
        assert torch.equal(slots[i], every[best[i] * 4 + i])
        assert torch.equal(attn[i], every_attn[best[i] * 4 + i])
    extractor.train()
    assert extractor.encode(batch)[0].shape == slots.shape  # training: one draw
    save_extractor(extractor, tmp_path / "x.safetensors")
    assert load_extractor(tmp_path / "x.safetensors", overrides=["restarts=1"]).config.restarts == 1
    with pytest.raises(CometError, match="init: gaussian"):
        build_extractor("dinosaur", overrides=TINY["dinosaur"] + ["restarts=2", "init=learned"])


def test_relative_decoder_draws_a_slot_in_its_own_frame():
    """A slot moved by one cell draws the same thing one cell over; its hidden state is
    first(vector) + W rel(cell - position), as a loop computes it; ``patches`` indexes
    the full decode."""
    from comet.slots.decoders import MLPDecoder
    from comet.slots.slot_attention import relative_features
    torch.manual_seed(0)
    decoder = MLPDecoder(8, 12, num_patches=16, hidden=(16, 16), alphas_per_patch=4,
                         relative=True).double()
    slot = torch.cat([torch.randn(1, 1, 8, dtype=torch.float64),
                      torch.tensor([[[-0.25, 0.25]]], dtype=torch.float64)], -1)
    def per_slot(s):  # the slot's own output (features and alpha logits) at every cell
        hidden = decoder.mlp[0](s[..., :8])[:, :, None] + decoder.pos(
            relative_features(decoder.coords, s[..., 8:]))
        return decoder.mlp[1:](hidden)[0, 0]
    out = per_slot(slot)
    for n in range(16):
        rel = relative_features(decoder.coords[n:n + 1], slot[..., 8:])[0, 0, 0]
        hidden = decoder.mlp[0](slot[0, 0, :8]) + decoder.pos.weight @ rel
        assert torch.allclose(out[n], decoder.mlp[1:](hidden))
    right = slot.clone()
    right[..., 8] += 0.5  # one cell of the 4x4 grid
    moved = per_slot(right).view(4, 4, -1)
    assert torch.allclose(moved[:, 1:], out.view(4, 4, -1)[:, :-1])
    slots = torch.cat([slot, right], 1)
    recon, masks = decoder(slots)
    chosen = torch.tensor([1, 6, 11])
    part, part_masks = decoder(slots, chosen)
    assert torch.allclose(part, recon[:, chosen])
    assert torch.allclose(part_masks, masks[:, :, chosen])
    assert torch.allclose(decoder.masks(slots), masks)


def test_slot_contrast_carries_positions_to_the_next_frame():
    extractor = build_extractor("slotcontrast", overrides=TINY["slotcontrast_positions"])
    slots = torch.randn(2, 4, 34)
    predicted = extractor.predict(slots)
    assert torch.equal(predicted[..., 32:], slots[..., 32:])
    assert torch.allclose(predicted[..., :32], extractor.predictor(slots[..., :32]))


def test_eval_iterations_apply_outside_training_only():
    torch.manual_seed(0)
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur"] + ["eval_iterations=5"])
    images = frames(2).permute(0, 3, 1, 2).float() / 255
    init = extractor.slot_attention.initial_slots(2)
    feats = extractor.features(images)
    with torch.no_grad():
        three, _ = extractor._slots(feats, init, 3)
        five, _ = extractor._slots(feats, init, 5)
        assert not torch.allclose(three, five, atol=1e-4)
        assert torch.allclose(extractor.eval().slots_from_images(images, init)[0], five)
        assert torch.allclose(extractor.train().slots_from_images(images, init)[0], three)
    with pytest.raises(CometError, match="eval_iterations"):
        build_extractor("dinosaur", overrides=TINY["dinosaur"] + ["eval_iterations=0"])


def test_pixel_masks_need_a_raw_patch_backbone():
    with pytest.raises(CometError, match="raw-patch backbone"):
        build_extractor("slotcontrast", overrides=TINY["slotcontrast"] + ["pixel_masks=true"])


def test_a_median_background_is_subtracted_before_the_patches_and_added_back_after():
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_positions"]
                                + ["background=median"])
    backbone = extractor.backbone
    torch.manual_seed(0)
    scenes = torch.rand(6, 3, 64, 64)
    backbone.fit_background(scenes)
    # the reference median: each pixel's six values sorted, the middle two averaged
    ordered = scenes.double().sort(0).values
    median = (ordered[2] + ordered[3]) / 2
    assert torch.allclose(backbone.background.double(), median, atol=1e-7)
    image = torch.rand(1, 3, 64, 64)
    features = extractor.features(image)
    residual = (image - median.float())[0]
    for row, col in [(0, 0), (3, 5), (7, 7)]:  # patch (row, col): channel-major pixels
        patch = residual[:, 8 * row:8 * row + 8, 8 * col:8 * col + 8].reshape(-1)
        assert torch.allclose(features[0, 8 * row + col], patch, atol=1e-6)
    assert torch.allclose(backbone.pixels(features, 64), image, atol=1e-6)
    # saved and loaded with the weights
    path = ROOT / "runs" / "test_background.safetensors"
    save_extractor(extractor, path)
    try:
        assert torch.equal(load_extractor(path).backbone.background, backbone.background)
    finally:
        path.unlink()
    with pytest.raises(ValueError, match=r"\(N, \*\(3, 64, 64\)\)"):
        backbone.fit_background(torch.rand(2, 3, 32, 32))


def test_a_background_needs_a_raw_patch_backbone_and_a_known_kind():
    with pytest.raises(CometError, match="raw-patch backbone"):
        build_extractor("slotcontrast", overrides=TINY["slotcontrast"] + ["background=median"])
    with pytest.raises(CometError, match="'none' or 'median'"):
        build_extractor("dinosaur", overrides=TINY["dinosaur"] + ["background=mean"])
    plain = build_extractor("dinosaur", overrides=TINY["dinosaur"])
    assert "backbone.background" not in plain.state_dict()  # older checkpoints still load
    with pytest.raises(ValueError, match="no background"):
        plain.backbone.fit_background(torch.rand(2, 3, 64, 64))


def test_frozen_backbone_gets_no_gradient():
    extractor = build_extractor("slotcontrast", overrides=TINY["slotcontrast"])
    assert all(not p.requires_grad for p in extractor.backbone.parameters())
    extractor.train()
    assert not extractor.backbone.training


@pytest.mark.parametrize("suffix", [".safetensors", ".pt"])
def test_vit_backbone_loads_from_a_local_checkpoint(tmp_path, suffix):
    torch.manual_seed(1)
    vit = ViT(ViTConfig(image_size=56, patch_size=14, dim=32, depth=2, heads=2, layer_scale=True))
    path = tmp_path / f"vit{suffix}"
    state = {k: v.contiguous() for k, v in vit.state_dict().items()}
    if suffix == ".pt":
        torch.save({"model": state}, path)  # wrapped, as many checkpoints are
    else:
        save_file(state, str(path))
    extractor = build_extractor("slotcontrast", overrides=[
        *TINY["slotcontrast"], f"backbone_weights={path}"])
    x = torch.rand(2, 3, 56, 56)
    assert torch.allclose(extractor.backbone(x), vit(x), atol=1e-6)
    # the position embedding is interpolated for other image sizes
    assert vit(torch.rand(1, 3, 84, 84)).shape == (1, 36, 32)
    path.write_bytes(b"garbage")
    with pytest.raises(CometError, match="could not read"):
        build_extractor("slotcontrast", overrides=[*TINY["slotcontrast"],
                                                   f"backbone_weights={path}"])


def test_vit_without_weights_or_timm_says_so():
    with pytest.raises(CometError, match="timm|checkpoint"):
        build_extractor("dinosaur", overrides=["image_size=224"])


def test_oracle_slots_match_the_info_table():
    env = make_env("ObjectGoal")
    _, info = env.reset(seed=3)
    objects = torch.from_numpy(info["objects"][None])
    oracle = OracleExtractor()
    slots, masks = oracle.encode(objects)
    assert masks is None and slots.shape == (1, 6, 16)
    for i, (colour, shape, scale, x, y) in enumerate(info["objects"]):
        s = slots[0, i]
        assert s[:4].argmax() == colour and s[:4].sum() == 1
        assert s[4:8].argmax() == shape and s[4:8].sum() == 1
        assert torch.allclose(s[8:12], torch.tensor([scale, x, y, 1.0]))
        assert (s[12:] == 0).all()
    assert (slots[0, 5:] == 0).all()  # 5 rows, the 6th slot is padding
    with pytest.raises(ValueError):
        oracle.encode(torch.zeros(1, 7, 5))


def test_checkpoint_round_trip_and_bad_files(tmp_path):
    torch.manual_seed(0)
    extractor = build_extractor("slate", overrides=TINY["slate"]).eval()
    path = tmp_path / "slate.safetensors"
    save_extractor(extractor, path, step=7)
    loaded = load_extractor(path)
    assert loaded.config == extractor.config
    assert not any(p.requires_grad for p in loaded.parameters())
    batch = frames(2)
    init = torch.randn(2, 4, 32)
    assert torch.allclose(loaded.encode(batch, init)[0], extractor.encode(batch, init)[0])
    with pytest.raises(CometError, match="no extractor checkpoint"):
        load_extractor(tmp_path / "missing.safetensors")
    (tmp_path / "bad.safetensors").write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CometError):
        load_extractor(tmp_path / "bad.safetensors")
    save_file({"x": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(CometError, match="not a COMET extractor"):
        load_extractor(tmp_path / "foreign.safetensors")


def brute_force_ari(a, b):
    """ARI from pair counts, O(n^2) over all pairs of points."""
    n = len(a)
    pairs = list(itertools.combinations(range(n), 2))
    same_a = np.array([a[i] == a[j] for i, j in pairs])
    same_b = np.array([b[i] == b[j] for i, j in pairs])
    index = (same_a & same_b).sum()
    expected = same_a.sum() * same_b.sum() / len(pairs)
    maximum = (same_a.sum() + same_b.sum()) / 2
    return (index - expected) / (maximum - expected)


def test_adjusted_rand_index_against_pair_counting(rng):
    for _ in range(20):
        a = rng.integers(0, 3, 25)
        b = rng.integers(0, 4, 25)
        ours = adjusted_rand_index(torch.from_numpy(a), torch.from_numpy(b))
        assert ours == pytest.approx(brute_force_ari(a, b), abs=1e-9)
    a = torch.tensor([0, 0, 1, 1, 2, 2])
    assert adjusted_rand_index(a, (a + 1) % 3) == pytest.approx(1.0)  # relabelled
    assert adjusted_rand_index(torch.zeros(5), torch.zeros(5)) == 1.0


def test_fg_ari_ignores_background():
    labels = torch.zeros(1, 8, 8, dtype=torch.long)
    labels[0, :4, :4], labels[0, 4:, 4:] = 1, 2
    masks = torch.zeros(1, 3, 8, 8)
    masks[0, 0] = 1.0  # everything to slot 0 ...
    masks[0, 0, 4:, 4:], masks[0, 1, 4:, 4:] = 0.0, 1.0  # ... except object 2
    assert fg_ari(labels, masks) == pytest.approx(1.0)  # background pixels do not count
    masks[0, 0, 4:, 4:], masks[0, 1, 4:, 4:] = 1.0, 0.0  # now both objects in one slot
    assert fg_ari(labels, masks) == pytest.approx(0.0)


def test_probe_accuracy_finds_a_property_that_is_there_and_not_one_that_is_not():
    rng = np.random.default_rng(0)
    labels = rng.integers(4, size=600)
    carries = np.c_[np.eye(4)[labels] * 0.5, rng.normal(size=(600, 12))]
    noise = rng.normal(size=(600, 16))
    assert probe_accuracy(carries, labels) > 0.95
    assert probe_accuracy(noise, labels) < 0.4  # chance is 0.25
    with pytest.raises(ValueError, match="both sides"):
        probe_accuracy(noise[:1], labels[:1])


def test_object_slots_pair_each_object_with_the_slot_covering_most_of_it():
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_pixel_masks"]).eval()
    torch.manual_seed(3)
    slots, rows = object_slots(extractor, episodes=2, steps=3)
    assert len(slots) == len(rows) and slots.shape[1] == extractor.slot_dim
    env = make_env("ObjectGoal", masks=True)
    obs, info = env.reset(seed=1000)
    torch.manual_seed(3)
    with torch.no_grad():
        first, masks = extractor.encode(torch.from_numpy(obs[None]))
        soft = extractor.slot_masks(first, masks)[0]  # (K, 64, 64): the frame's resolution
    n = len(info["objects"])
    assert np.array_equal(rows[:n], info["objects"])
    for i in range(n):
        owner = int((soft * torch.from_numpy(info["masks"][i + 1]).float()).sum((1, 2)).argmax())
        assert np.allclose(slots[i], first[0, owner].double().numpy())




def test_extractor_checkpoints_saved_with_the_removed_options_still_load(tmp_path):
    """Checkpoints of the removed options' era record them at the values where they did
    nothing; those load, and one that used them is refused with a message."""
    import json

    from safetensors import safe_open

    from comet.slots.checkpoint import METADATA_KEY

    path = tmp_path / "dino.safetensors"
    extractor = build_extractor("dinosaur", overrides=TINY["dinosaur_positions"])
    save_extractor(extractor, path)
    with safe_open(str(path), framework="pt") as f:
        meta = json.loads(f.metadata()[METADATA_KEY])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    for removed, used in (({"decoder": "mlp", "bilevel": False, "encoder_channels": None,
                            "slot_scales": False, "decoder_octaves": 0}, None),
                          ({"decoder_octaves": 2}, "decoder_octaves=2 was removed"),
                          ({"decoder": "conv"}, "decoder='conv' was removed")):
        old = {**meta, "config": {**meta["config"], **removed}}
        save_file(tensors, str(path), metadata={METADATA_KEY: json.dumps(old)})
        if used is None:
            loaded = load_extractor(path)
            for k, v in extractor.state_dict().items():
                assert torch.equal(loaded.state_dict()[k], v)
        else:
            with pytest.raises(CometError, match=used):
                load_extractor(path)


# the release's extractor per task (reference: the authors' release, table (c)): K, D, px
RELEASE_SIZES = {"slotcontrast_defend_the_line": (7, 64, 336),
                 "slate_object_reaching": (10, 192, 64),
                 "dinosaur_block_lifting": (5, 64, 224),
                 "slotcontrast_cube_pushing": (3, 64, 336),
                 "slate_2d": (6, 192, 64)}
SLOT_CONFIGS = sorted((ROOT / "configs" / "slots").glob("*.yaml"))


@pytest.mark.parametrize("path", SLOT_CONFIGS, ids=[p.stem for p in SLOT_CONFIGS])
def test_every_shipped_slot_config_builds_and_encodes_a_frame(path):
    """Each file's name starts with its extractor; the paper-size ones are built without
    weights (none can be downloaded here) at the release's slot count, width and size."""
    torch.manual_seed(0)
    extractor = build_extractor(path.stem.split("_")[0], path, load_weights=False).eval()
    c = extractor.config
    if path.stem in RELEASE_SIZES:
        assert (c.num_slots, c.slot_dim, c.image_size) == RELEASE_SIZES[path.stem]
    frame = torch.from_numpy(make_env("RandomObjs", render_size=c.image_size).reset(seed=0)[0])
    with torch.no_grad():
        slots, _ = extractor.encode(frame[None])
    assert slots.shape == (1, extractor.num_slots, extractor.slot_dim)  # + (x, y) with positions
    assert torch.isfinite(slots).all()
    assert slots.std(1).mean() > 1e-3  # the slots differ from one another
