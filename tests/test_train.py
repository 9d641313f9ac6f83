"""Training pipeline: targets, replay, learner, reanalyse, actor histories, checkpoints
and tiny end-to-end runs of both algorithms."""

import json
import math
import os
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from model_helpers import randomise

from comet.config import load_config
from comet.envs import make_env
from comet.errors import CometError
from comet.train.buffer import ReplayBuffer, Segment
from comet.train.checkpoint import load_buffer, save_buffer
from comet.train.config import TrainConfig
from comet.train.reanalyze import reanalyze
from comet.train.run import Trainer, evaluate_run, train, write_config
from comet.train.targets import n_step_targets

TINY = ["env.num_envs=3", "run.total_env_steps=90", "search.num_simulations=4",
        "eval.simulations=4", "eval.every=90", "eval.episodes=3", "eval.envs=3",
        "run.checkpoint_every=45", "run.log_every=30", "optim.batch_size=4",
        "replay.unroll_steps=4", "replay.td_steps=2", "acting.context_length=3",
        "replay.segment_length=20", "model.embed_dim=16", "model.num_heads=2",
        "model.decision_heads=2", "model.support_size=11", "model.max_blocks=12"]


def tiny(*more, short_episodes=True):
    """A tiny config; 20-step episodes on the 2D tasks unless ``short_episodes`` is False."""
    episodes = ["env.kwargs={max_steps: 20}"] if short_episodes else []
    return load_config(TrainConfig, overrides=TINY + episodes + list(more))


def test_reward_scale_scales_what_is_learnt_from_and_not_what_is_evaluated():
    from comet.train.run import build_task

    c = tiny("env.reward_scale=25", "env.num_envs=8", "eval.envs=8")
    envs, eval_envs, _ = build_task(c, "cpu")
    rng = np.random.default_rng(0)
    envs.reset(seed=3)
    eval_envs.reset(seed=3)  # the same episodes in both
    paid = 0
    for _ in range(200):
        actions = rng.integers(0, 4, size=8)
        _, r, _, _, info = envs.step(actions)
        _, r_eval, _, _, info_eval = eval_envs.step(actions)
        assert np.array_equal(r, 25 * r_eval)
        assert np.array_equal(info["is_success"], info_eval["is_success"])
        paid += int((r_eval > 0).sum())
    assert paid > 0 and set(np.unique(r_eval)) <= {0.0, 1.0}
    envs.close()
    eval_envs.close()
    with pytest.raises(CometError, match="reward_scale"):
        tiny("env.reward_scale=0")


def one_sequence(r, terminated, start, horizon, td_steps, discount):
    """n_step_targets of one sequence of segment rewards r from ``start``."""
    window = np.zeros(horizon + td_steps)
    window[:len(r) - start] = r[start:start + horizon + td_steps]
    out = n_step_targets(window[None], np.array([len(r) - start]), np.array([terminated]),
                         horizon, td_steps, discount)
    return [x[0] for x in out]


def test_n_step_targets_by_hand():
    r = np.array([0.0, 0.0, 1.0, 0.0, 2.0])
    sums, index, scale, valid = one_sequence(r, True, 0, 4, 2, 0.5)
    assert np.allclose(sums, [0.0, 0.5, 1.0, 1.0])
    assert index.tolist() == [2, 3, 4, 5]
    assert np.allclose(scale, [0.25, 0.25, 0.25, 0.0])  # the last reaches the episode's end
    assert valid.all()
    _, _, scale, _ = one_sequence(r, False, 0, 4, 2, 0.5)
    assert np.allclose(scale, [0.25] * 4)  # a cut segment bootstraps from its last state
    sums, index, scale, valid = one_sequence(r, True, 4, 3, 2, 0.5)
    assert np.allclose(sums, [2.0, 0, 0]) and index[0] == 1 and scale[0] == 0
    assert valid.tolist() == [True, False, False]


def test_batched_n_step_targets_equal_a_loop_over_steps_in_float64():
    rng = np.random.default_rng(3)
    horizon, discount, b = 5, 0.9, 40
    segs = [rng.normal(size=rng.integers(1, 12)) for _ in range(b)]
    starts = np.array([rng.integers(len(r)) for r in segs])
    terminated = rng.random(b) < 0.5
    td = rng.integers(1, 4, b)  # per-sequence horizons (td_age_steps)
    window = np.zeros((b, horizon + 3))
    for row, (r, start) in enumerate(zip(segs, starts, strict=True)):
        part = r[start:start + horizon + 3]
        window[row, :len(part)] = part
    sums, index, scale, valid = n_step_targets(window, np.array([len(r) for r in segs]) - starts,
                                               terminated, horizon, td, discount)
    for row, r in enumerate(segs):
        for t in range(horizon):
            j = starts[row] + t
            if j >= len(r):
                assert not valid[row, t] and sums[row, t] == scale[row, t] == 0
                assert index[row, t] == len(r) - starts[row]  # the end's block
                continue
            n = min(td[row], len(r) - j)
            expected = sum(discount ** i * r[j + i] for i in range(n))
            assert valid[row, t] and sums[row, t] == pytest.approx(expected, abs=1e-12)
            assert index[row, t] == t + n
            ends = terminated[row] and j + n == len(r)
            assert scale[row, t] == (0.0 if ends else discount ** n)
    with pytest.raises(ValueError, match="horizon \\+ td_steps - 1"):
        n_step_targets(window[:, :4], np.ones(b, int), terminated, horizon, 3, discount)


def segment(length, k=2, d=3, value=0.0, terminated=True):
    steps = np.arange(length + 1, dtype=np.float32)[:, None, None]
    return Segment(np.full((length + 1, k, d), value, np.float32) + steps,
                   np.arange(length) % 4, np.ones(length, np.float32), np.full((length, 4), 0.25),
                   terminated)


def test_sequence_padding_and_masks():
    def pad(k):
        return np.full(k, 7)
    # a terminated segment, a cut one, and one from its first step (nothing padded)
    batch = ReplayBuffer.assemble([segment(3), segment(3, terminated=False), segment(9)],
                                  np.array([2, 2, 0]), 4, 2, 2, 0.9, pad)
    assert batch.mask.tolist()[0] == [True, False, False, False]
    assert batch.absorbing.tolist()[0] == [False, True, True, True]
    assert np.allclose(batch.states[0, :, 0, 0], [2, 3, 3, 3, 3, 3])  # the terminal state stays
    assert batch.actions[0].tolist() == [2, 7, 7, 7, 7, 7]
    assert batch.rewards[0].tolist() == [1, 0, 0, 0]
    assert batch.bootstrap_index[0, 0] == 1 and batch.bootstrap_scale[0, 0] == 0  # terminal
    assert not batch.absorbing[1].any() and (batch.states[1, 2:] == 0).all()  # future unknown
    assert batch.mask[2].all() and not batch.absorbing[2].any()
    assert np.allclose(batch.states[2, :, 0, 0], np.arange(6))
    assert batch.actions[2].tolist() == [0, 1, 2, 3, 0, 1]
    assert np.allclose(batch.bootstrap_scale[2], 0.81) and batch.bootstrap_index[2].tolist() == [
        2, 3, 4, 5]


@pytest.mark.parametrize("absorbing", [True, False])
def test_terminal_states_learn_value_zero_only_when_absorbing(absorbing):
    """Every step pays 1 until the episode ends: the value is high along the way, and
    only the absorbing-state targets teach the model that the terminal state is worth 0."""
    torch.manual_seed(0)
    t = Trainer(tiny("optim.batch_size=16", f"loss.absorbing_terminal={absorbing}",
                     "optim.lr=3e-3"))
    rng = np.random.default_rng(0)
    k, d = t.states.num_slots, t.states.slot_dim
    for _ in range(8):
        n = 6
        states = rng.normal(size=(n + 1, k, d)).astype(np.float32)
        states[-1, :, 0] = 5.0  # terminal states share a mark the model can read
        t.buffer.add(Segment(states, rng.integers(0, 4, n), np.ones(n, np.float32),
                             np.full((n, 4), 0.25, np.float32), True))
    for _ in range(150):
        t.learner.step(t.buffer.sample(rng, 16, 4, 2, 0.9, t.pad_actions), rng)
    wm = t.net.world_model
    with torch.no_grad():
        seg = t.buffer.segments[0]
        tokens = t.net.encode(torch.as_tensor(seg.states[None]))
        actions = torch.as_tensor(np.r_[seg.actions, 0][None])
        values = wm.value_scalar(wm.sequence_values(tokens, actions, torch.zeros(1, dtype=int)))
    assert values[0, 0] > 1.0  # 6 rewards of 1 ahead
    if absorbing:
        assert abs(values[0, -1]) < 0.2
    else:
        assert values[0, -1] > 0.5  # never trained there: it extrapolates from its neighbours


def test_buffer_samples_transitions_uniformly_and_evicts():
    buf = ReplayBuffer(capacity=14)
    buf.add(segment(1, value=100))
    buf.add(segment(9))
    rng = np.random.default_rng(0)
    batch = buf.sample(rng, 2000, 2, 1, 0.9, lambda k: np.zeros(k, np.int64))
    from_short = (batch.states[:, 0, 0, 0] >= 100).mean()
    assert 0.07 < from_short < 0.13  # 1 transition of 10
    buf.add(segment(5))
    assert len(buf) == 14 and len(buf.segments) == 2  # the oldest went
    assert buf.segment(0) is None and buf.segment(2) is buf.segments[-1]


def test_older_segments_get_shorter_n_step_horizons():
    buf = ReplayBuffer(capacity=100)
    for n in (4, 10, 6):  # ages 16, 6 and 0 transitions
        buf.add(segment(n, terminated=False))
    assert [buf.horizon(i, 3, 5) for i in range(3)] == [1, 2, 3]
    assert [buf.horizon(i, 3, 0) for i in range(3)] == [3, 3, 3]  # off
    rng = np.random.default_rng(0)
    batch = buf.sample(rng, 500, 2, 3, 0.9, lambda k: np.zeros(k, np.int64), td_age_steps=5)
    for sid, td in zip(buf.ids, (1, 2, 3), strict=True):
        rows = batch.segment_ids == sid
        length = len(buf.segment(sid))
        expected = np.minimum(td, length - batch.starts[rows])  # cut at the segment's end
        assert rows.any() and np.array_equal(batch.bootstrap_index[rows, 0], expected)
        assert np.allclose(batch.bootstrap_scale[rows, 0], 0.9 ** expected)
    buf.capacity = 18
    buf.add(segment(2, terminated=False))  # evicts the oldest; ages stay with their segments
    assert [buf.horizon(i, 3, 5) for i in range(len(buf.segments))] == [2, 3, 3]


def test_buffer_file_round_trip(tmp_path):
    buf = ReplayBuffer(100)
    for n in (3, 5, 1):
        buf.add(segment(n, terminated=n != 5))
    save_buffer(buf, tmp_path / "b.npz")
    back = load_buffer(tmp_path / "b.npz", 100)
    assert back.ids == buf.ids and back.next_id == buf.next_id
    assert back.added_at == buf.added_at and back.added == buf.added
    with np.load(tmp_path / "b.npz") as data:  # a buffer saved before ages were kept
        np.savez(tmp_path / "old.npz", **{k: data[k] for k in data.files
                                          if k not in ("added_at", "added")})
    assert load_buffer(tmp_path / "old.npz", 100).added_at == [3, 8, 9]
    for a, b in zip(buf.segments, back.segments, strict=True):
        assert np.array_equal(a.states, b.states) and np.array_equal(a.actions, b.actions)
        assert a.terminated == b.terminated


def trainer_with_replay(*more):
    """A tiny Trainer whose buffer holds four collected steps of each environment."""
    t = Trainer(tiny(*more))
    for _ in range(4):
        t.collector.step(temperature=1.0)
    for i, b in enumerate(t.collector.builders):
        if len(b):
            t.buffer.add(b.close(t.collector.current[i], False))
    return t


def test_learner_step_changes_parameters_and_lowers_loss():
    t = trainer_with_replay()
    batch = t.buffer.sample(t.rng, 8, 4, 2, 0.997, t.pad_actions)
    before = [p.detach().clone() for p in t.net.parameters()]
    t.learner.config = replace(t.config, optim=replace(t.config.optim, lr=3e-3))
    first = t.learner.step(batch, np.random.default_rng(0))["loss"]
    assert any(not torch.equal(a, b) for a, b in zip(before, t.net.parameters(), strict=True))
    for _ in range(40):
        last = t.learner.step(batch, np.random.default_rng(0))["loss"]
    assert last < 0.5 * first
    # the target network moved toward the online one by the momentum, not all the way
    online = next(t.net.parameters())
    target = next(t.learner.target.parameters())
    assert not torch.equal(online, target)
    # exactly: target <- target + momentum (online - target), for every parameter
    old = [p.detach().clone() for p in t.learner.target.parameters()]
    t.learner.step(batch, np.random.default_rng(0))
    m = t.config.optim.target_momentum
    for o, new, net in zip(old, t.learner.target.parameters(), t.net.parameters(), strict=True):
        torch.testing.assert_close(new, o + m * (net - o))
    t.close()


def test_the_compiled_unizero_learner_computes_the_eager_loss_and_gradients():
    from comet.train.learner import Learner

    t = trainer_with_replay("algo=unizero", "model.encoder_channels=[8,8,8,8]")
    batch = t.buffer.sample(t.rng, 4, 4, 2, 0.997, t.pad_actions)
    randomise(t.net)  # the zero heads would pass no gradient to the encoder
    eager = Learner(t.net, t.config, "cpu", 10)
    compiled = Learner(t.net, replace(t.config, compile=True), "cpu", 10)
    assert compiled.encode is not eager.encode  # its encoders go through torch.compile
    with torch.no_grad():  # a target apart from the online net, the same in both
        for p in eager.target.parameters():
            p.mul_(1.1)
    compiled.target.load_state_dict(eager.target.state_dict())
    starts = torch.zeros(4, dtype=torch.long)

    def compare():
        found = []
        for learner in (eager, compiled):
            t.net.zero_grad()
            parts = learner.losses(batch, starts)
            parts["loss"].backward()
            found.append((parts, torch.cat([p.grad.flatten()
                                            for p in t.net.encoder.parameters()])))
        (plain, plain_grad), (fused, fused_grad) = found
        for name in plain:  # the compiled kernels sum in another order: rounding only
            torch.testing.assert_close(fused[name], plain[name], rtol=1e-4, atol=1e-5)
        # entries near 0 (a convolution's bias before a one-channel group norm has none
        # but rounding) held to the gradient's scale
        scale = float(plain_grad.abs().max())
        assert scale > 0
        torch.testing.assert_close(fused_grad, plain_grad, rtol=1e-3, atol=1e-3 * scale)

    compare()
    with torch.no_grad():  # as an optimiser step does: the compiled graphs read them anew
        for p in list(t.net.parameters()) + list(eager.target.parameters()):
            p.mul_(0.9)
    compiled.target.load_state_dict(eager.target.state_dict())
    compare()
    t.close()


def test_the_learner_uses_dropout_in_its_steps_and_the_search_never_does():
    for dropout in (0.0, 0.3):
        t = trainer_with_replay(f"model.dropout={dropout}")
        seen = []
        t.net.world_model.backbone.register_forward_hook(
            lambda module, args, out, seen=seen: seen.append(module.training))
        batch = t.buffer.sample(t.rng, 8, 4, 2, 0.997, t.pad_actions)
        t.learner.step(batch, np.random.default_rng(0))
        t.collector.step(temperature=1.0)
        # at p > 0 the learner's pass drops out and the search's does not; at p = 0 no
        # module depends on the mode, and the net is never switched
        assert seen[0] == (dropout > 0) and not seen[-1] and not t.net.training
        if dropout > 0:  # same batch, same weights: two passes differ only by dropout
            with torch.no_grad():
                t.net.train()
                starts = torch.zeros(8, dtype=torch.long)
                a, b = (t.learner.losses(batch, starts)["loss"] for _ in range(2))
                t.net.eval()
            assert a != b
        t.close()


def test_position_weight_scales_the_position_dims_of_the_next_slot_loss():
    from comet.train.states import SlotLayout

    t = trainer_with_replay("slots.oracle_slot_dim=12")  # unpadded oracle slots: last dims not 0
    batch = t.buffer.sample(t.rng, 6, 4, 2, 0.997, t.pad_actions)
    start = torch.zeros(6, dtype=torch.long)
    layout = SlotLayout(vector_dims=10, position_dims=2)  # read the last two dims as (x, y)
    assert layout.loss_weights(1.0) is None and layout.position == slice(10, 12)
    obs = {}
    for weight in (1.0, 3.0):
        t.learner.slot_weights = layout.loss_weights(weight)
        with torch.no_grad():
            obs[weight] = t.learner.losses(batch, start)["obs"]
    with torch.no_grad():  # the last two dims' share at weight 1, computed directly
        states = torch.as_tensor(batch.states)
        out = t.net.world_model(t.net.encode(states[:, :4]), torch.as_tensor(batch.actions[:, :4]))
        err = (out.dynamics.next_slots - t.learner.target.encode(states)[:, 1:5]).pow(2)
        share = err[..., -2:].sum(-1) / err.shape[-1]
        share = (share.mean(-1) * torch.as_tensor(batch.mask, dtype=torch.float32)).sum(1).mean()
    assert share > 0
    assert torch.allclose(obs[3.0] - obs[1.0], 2 * share, rtol=1e-4)
    t.close()
    with pytest.raises(CometError, match="slot_positions"):
        SlotLayout(vector_dims=12).loss_weights(3.0)  # oracle slots have no position
    with pytest.raises(CometError, match="slot_positions"):
        Trainer(tiny("loss.position_weight=3"))


def test_vector_scale_scales_vectors_not_positions_and_seeds_from_raw_slots():
    from comet.slots import build_extractor
    from comet.train.states import SlotStates

    extractor = build_extractor("dinosaur", overrides=[
        "num_slots=3", "slot_dim=8", "image_size=32", "backbone=patches:8",
        "decoder_hidden=[16]", "slot_positions=true"]).freeze()
    plain, scaled = SlotStates(extractor, "cpu"), SlotStates(extractor, "cpu", 0.1)
    assert scaled.layout.vector == slice(0, 8) and scaled.layout.position == slice(8, 10)
    obs = np.random.default_rng(0).integers(0, 255, (2, 32, 32, 3), dtype=np.uint8)
    torch.manual_seed(0)
    a, raw_a = plain.encode(obs)
    torch.manual_seed(0)
    b, raw_b = scaled.encode(obs)
    assert np.allclose(b[..., :-2], 0.1 * a[..., :-2]) and np.allclose(b[..., -2:], a[..., -2:])
    assert torch.equal(raw_a, raw_b) and np.allclose(raw_a.numpy(), a)  # the extractor's own
    first = np.array([False, True])
    torch.manual_seed(1)  # row 1 starts a new episode: the same draws of the prior
    seeded_a, next_raw = plain.encode(obs, prev=raw_a, first=first)
    torch.manual_seed(1)
    seeded_b, _ = scaled.encode(obs, prev=raw_b, first=first)
    assert np.allclose(seeded_b[..., :-2], 0.1 * seeded_a[..., :-2], atol=1e-6)
    assert np.allclose(seeded_b[..., -2:], seeded_a[..., -2:], atol=1e-6)
    slots, _ = extractor.encode(torch.as_tensor(obs[:1]), raw_a[:1])  # row 0 seeded by raw_a
    assert torch.allclose(next_raw[:1], slots)
    with pytest.raises(CometError, match="slot_positions"):
        SlotStates(build_extractor("dinosaur", overrides=[
            "num_slots=3", "slot_dim=8", "image_size=32", "backbone=patches:8",
            "decoder_hidden=[16]"]), "cpu", 0.1)
    with pytest.raises(CometError, match="pretrained extractor"):
        tiny("slots.vector_scale=0.1")  # oracle slots


def tiny_extractor(tmp_path) -> str:
    """A small randomly initialised slot-position extractor saved under tmp_path."""
    from comet.slots import build_extractor, save_extractor

    path = tmp_path / "isa.safetensors"
    save_extractor(build_extractor("dinosaur", overrides=[
        "num_slots=3", "slot_dim=8", "image_size=64", "backbone=patches:16",
        "decoder_hidden=[16]", "slot_positions=true"]), path)
    return str(path)


def test_slot_appearance_is_stored_beside_the_vector_and_kept_in_checkpoints(tmp_path):
    from comet.slots.appearance import slot_appearance, standardise
    from comet.slots.extractor import to_images
    from comet.train.checkpoint import load_checkpoint

    path = tiny_extractor(tmp_path)
    config = tiny(f"slots.extractor={path}", "slots.appearance=true", "slots.fit_episodes=3",
                  "slots.vector_scale=0.1", "run.total_env_steps=30", "eval.every=30")
    out = tmp_path / "appearance"
    train(config, out, progress=False)
    t = Trainer(config, fit_slots=False)
    obs = np.stack([make_env("ObjectGoal").reset(seed=s)[0] for s in (1, 2)])
    with pytest.raises(CometError, match="not been fitted"):
        t.states.encode(obs)
    state, buffer, _, _ = load_checkpoint(out, 10**6, "cpu")
    assert state["slots"]["layout"] == {"vector_dims": 8, "appearance_dims": 14,
                                        "position_dims": 2, "vector_scale": 0.1}
    t.load_state_dict(state)
    fitted = Trainer(config)  # fitting is deterministic given the seed
    assert torch.equal(fitted.states.geometry_scale, t.states.geometry_scale)
    layout = t.states.layout
    assert t.states.shape == (3, 8 + 14 + 2) and layout.appearance == slice(8, 22)
    torch.manual_seed(0)
    stored, raw = t.states.encode(obs)
    torch.manual_seed(0)
    ext = t.states.extractor
    slots, masks = ext.encode(torch.from_numpy(obs))
    masks = torch.nn.functional.interpolate(ext.slot_masks(slots, masks), size=(64, 64))
    direct = standardise(slot_appearance(to_images(torch.from_numpy(obs), 64), masks),
                         t.states.geometry_scale)
    assert np.allclose(stored[..., layout.appearance], direct.numpy(), atol=1e-5)
    assert np.allclose(stored[..., layout.vector], 0.1 * slots[..., :8].numpy(), atol=1e-6)
    assert np.allclose(stored[..., layout.position], slots[..., 8:].numpy(), atol=1e-6)
    assert torch.allclose(raw, slots)
    replayed = np.concatenate([s.states for s in buffer.segments])
    assert replayed.shape[-1] == 24 and np.abs(replayed[..., 11:22]).max() <= 1
    assert evaluate_run(out, 2)["episodes"] == 2
    del state["slots"]["geometry_scale"]
    with pytest.raises(CometError, match="does not fit"):
        t.load_state_dict(state)
    state["slots"] = {"layout": {**layout.state_dict(), "appearance_dims": 0}}
    with pytest.raises(CometError, match="slot layout"):
        t.load_state_dict(state)
    with pytest.raises(CometError, match="COMET's slots"):
        tiny("algo=unizero", f"slots.extractor={path}", "slots.appearance=true")
    with pytest.raises(CometError, match="pretrained extractor"):
        tiny("slots.appearance=true")  # oracle slots
    for x in (t, fitted):
        x.close()


def test_extractor_overrides_change_how_the_extractor_infers(tmp_path):
    """Slot Attention draws any number of slots from its prior: the run plans over them."""
    path = tiny_extractor(tmp_path)
    t = Trainer(tiny(f"slots.extractor={path}", "slots.overrides=[num_slots=5]"))
    obs = np.stack([make_env("ObjectGoal").reset(seed=s)[0] for s in (1, 2)])
    assert t.states.shape == (5, 10) and t.states.encode(obs)[0].shape == (2, 5, 10)
    assert t.net.world_model.config.num_slots == 5
    t.close()
    with pytest.raises(CometError, match="pretrained extractor"):
        tiny("slots.overrides=[num_slots=5]")  # oracle slots
    with pytest.raises(CometError):
        Trainer(tiny(f"slots.extractor={path}", "slots.overrides=[no_such_key=1]"))


class Countdown(gym.Env):
    """An image env whose episodes last 2 + (first seed % 3) steps."""

    observation_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.length = 2

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.length = 2 + seed % 3
        self.t = 0
        return np.zeros((16, 16, 3), np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.full((16, 16, 3), self.t, np.uint8), 0.0, self.t == self.length, False, {}


def test_one_env_reset_keeps_the_others_history():
    if "test/Countdown-v0" not in gym.registry:
        gym.register("test/Countdown-v0", entry_point=Countdown)
    t = Trainer(tiny("algo=unizero", "env.task=test/Countdown-v0", "seed=0",
                     "acting.context_length=5", short_episodes=False))
    lengths = []
    for _ in range(4):
        t.collector.step()
        lengths.append([len(h) for h in t.collector.history])
    # episodes of 2, 3 and 4 steps: each history restarts only when its own episode ends
    assert lengths == [[1, 1, 1], [0, 2, 2], [1, 0, 3], [0, 1, 0]]
    t.close()


def test_on_search_sees_the_search_the_actor_acts_on():
    t = Trainer(tiny("search.num_simulations=6"))
    seen = []
    t.evaluator.on_search = seen.append
    t.evaluator.reset()
    for _ in range(3):
        actions, policies, values, _ = t.evaluator.act(greedy=True, temperature=1.0)
        result = seen[-1]
        assert np.array_equal(actions, result.root_visits.argmax(1))
        assert np.allclose(values, result.root_value)
        assert np.allclose(policies, result.policy(1.0))
        t.evaluator.step(greedy=True)
    assert len(seen) == 6 and all(r.tree.batch_size == t.evaluator.num_envs for r in seen)
    t.close()


def test_reanalyze_rewrites_visit_distributions():
    t = Trainer(tiny())
    t.collector.reset()
    for _ in range(25):
        for seg in t.collector.step()[1]:
            t.buffer.add(seg)
    assert t.buffer.segments
    for seg in t.buffer.segments:
        seg.policies[:] = 0.0  # mark the stored targets
    n = reanalyze(t.buffer, t.learner.target, replace(t.config.search, num_simulations=8), 3,
                  t.config.acting.policy_targets, np.random.default_rng(0), 8, t.device)
    touched = [s for s in t.buffer.segments if s.policies.sum() > 0]
    assert n == sum(len(s) for s in touched) and n > 0
    for s in touched:
        assert np.allclose(s.policies.sum(1), 1.0)
    t.close()


@pytest.mark.parametrize("algo", ["comet", "unizero"])
def test_tiny_end_to_end_run_writes_logs_and_resumes(tmp_path, algo):
    out = tmp_path / algo
    summary = train(tiny(f"algo={algo}"), out, progress=False)
    assert summary["env_steps"] == 90 and 0 <= summary["success_rate"] <= 1
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert any("train/loss" in x for x in lines) and any("eval/success_rate" in x for x in lines)
    assert (out / "latest.json").is_file() and any((out / "tb").iterdir())
    # the checkpoint holds the state exactly
    t = Trainer(load_config(TrainConfig, out / "config.yaml"))
    from comet.train.checkpoint import load_checkpoint
    state, buffer, counters, _ = load_checkpoint(out, 10**6, "cpu")
    t.load_state_dict(state)
    saved = torch.load(sorted((out / "checkpoints").glob("*.pt"))[-1], weights_only=True)
    for k, v in saved["net"].items():
        assert torch.equal(t.net.state_dict()[k], v)
    assert counters["env_steps"] == 90 and len(buffer) > 0
    t.close()
    # resuming continues from the checkpoint to a larger budget
    longer = load_config(TrainConfig, out / "config.yaml", ["run.total_env_steps=120"])
    summary = train(longer, out, resume=True, progress=False)
    assert summary["env_steps"] == 120 and summary["session_env_steps"] == 30
    assert "total_env_steps: 120" in (out / "config.yaml").read_text()
    # a config that would change what the run learns is refused, naming what changed,
    # and leaves the run's config alone; another algorithm's section may change
    wider = load_config(TrainConfig, out / "config.yaml", ["model.embed_dim=24"])
    with pytest.raises(CometError, match=r"another config.*model\.embed_dim: 16 -> 24"):
        train(wider, out, resume=True, progress=False)
    faster = load_config(TrainConfig, out / "config.yaml", ["optim.lr=0.01"])
    with pytest.raises(CometError, match=r"optim\.lr: "):
        train(faster, out, resume=True, progress=False)
    assert "embed_dim: 24" not in (out / "config.yaml").read_text()
    others = load_config(TrainConfig, out / "config.yaml", ["run.total_env_steps=150",
                                                             "dreamer.discount=0.5"])
    assert train(others, out, resume=True, progress=False)["env_steps"] == 150
    assert evaluate_run(out, 3)["env_steps"] == 150
    assert evaluate_run(out, 3, simulations=2)["episodes"] == 3
    with pytest.raises(CometError, match="simulations must be > 0"):
        evaluate_run(out, 3, simulations=0)
    with pytest.raises(CometError, match="not empty"):
        train(tiny(), out, progress=False)


@pytest.mark.parametrize("keep_weights", [False, True])
def test_keep_weights_keeps_every_checkpoints_networks_for_eval(tmp_path, keep_weights):
    from comet.train.checkpoint import load_weights

    out = tmp_path / "run"
    train(tiny("run.checkpoint_every=30", f"run.keep_weights={keep_weights}"), out,
          progress=False)
    ckpt = out / "checkpoints"
    assert sorted(p.name for p in ckpt.glob("*.npz")) == [
        "step-0000000060.npz", "step-0000000090.npz"]  # buffers: only the last two
    weights = sorted(p.name for p in ckpt.glob("*.pt"))
    assert weights == ["step-0000000030.pt"] * keep_weights + [
        "step-0000000060.pt", "step-0000000090.pt"]
    with pytest.raises(CometError, match=r"no checkpoint at step 45 .*\[(30, )?60, 90\]"):
        evaluate_run(out, 2, step=45)
    assert evaluate_run(out, 2, step=60)["env_steps"] == 60
    (early, _), (late, newest) = load_weights(out, "cpu", 60), load_weights(out, "cpu")
    early, late = early["net"], late["net"]
    assert newest == 90
    assert any(not torch.equal(early[k], late[k]) for k in early)
    (ckpt / "step-0000000060.pt").write_bytes(b"not a checkpoint" * 8)
    with pytest.raises(CometError, match="damaged"):
        evaluate_run(out, 2, step=60)
    if keep_weights:
        assert evaluate_run(out, 2, step=30)["episodes"] == 2
        # resuming still starts from the newest checkpoint, whole
        summary = train(load_config(TrainConfig, out / "config.yaml",
                                    ["run.total_env_steps=120"]), out, resume=True,
                        progress=False)
        assert summary["env_steps"] == 120
    newest = sorted(ckpt.glob("*.pt"))[-1]
    newest.write_bytes(b"not a checkpoint" * 8)  # the newest one, as resume and eval read it
    if keep_weights:  # an intact older one stands in
        with pytest.warns(UserWarning, match="damaged.*intact step-0000000090"):
            assert evaluate_run(out, 2)["episodes"] == 2
    else:
        with pytest.raises(CometError, match="damaged"):
            evaluate_run(out, 2)


@pytest.mark.parametrize("overrides,message", [
    (["algo=muzero"], "algo"),
    (["search.discount=1.5"], "discount"),
    (["env.num_envs=0"], "num_envs"),
    (["replay.unroll_steps=20"], "max_blocks"),
    # a search path as deep as the simulations, after the context, needs its positions
    (["search.num_simulations=10"], r"max_blocks=12 is too small.* needs 13"),
    (["eval.simulations=12"], "needs 15"),
    (["algo=unizero", "model.residual_slots=true"], "residual_slots are for COMET"),
    (["loss.position_weight=0"], "position_weight"),
    (["loss.value_coef=-1"], "value_coef must be >= 0"),
    (["model.num_heads=3"], "not divisible by model.num_heads=3"),
    (["model.support_size=10"], "support_size must be odd"),
    # the flat era's names are told their place in the tree
    (["lr=1e-3"], r"lr is now optim\.lr"),
    (["eval_episodes=5"], r"eval_episodes is now eval\.episodes"),
])
def test_config_checks(overrides, message):
    with pytest.raises(CometError, match=message):
        tiny(*overrides)


def test_a_config_at_the_limit_loads_and_removed_options_are_unknown_keys():
    assert tiny("search.num_simulations=9").search.num_simulations == 9
    with pytest.raises(CometError, match="unknown task"):
        Trainer(tiny("env.task=NoSuchTask"))
    for removed in ("model.termination_head=true", "model.position_octaves=4",
                    "slots.codes=3", "loss.termination_coef=1"):
        with pytest.raises(CometError, match=removed.split("=")[0].split(".")[-1]):
            tiny(removed)


def test_a_search_path_past_the_position_table_is_an_error_not_a_clamp():
    """One action: the tree is a chain, and the third expansion from a one-block root
    needs a fourth position in a table of three."""
    from comet.mcts import SearchConfig, run_search
    from comet.mcts.world_model_search import WorldModelSearch
    from comet.model import WorldModel, WorldModelConfig

    wm = WorldModel(WorldModelConfig(num_slots=2, slot_dim=4, embed_dim=8, num_heads=2,
                                     decision_heads=2, max_blocks=3, num_actions=1,
                                     value_support_size=5, reward_support_size=5)).eval()
    slots = torch.zeros(1, 1, 2, 4)
    for sims, fits in ((2, True), (3, False)):
        search = WorldModelSearch(wm, sims)
        config = SearchConfig(num_simulations=sims, random_ties=False)
        if fits:
            result = run_search(search, search.root(slots), config, add_noise=False)
            assert result.tree.depth.max() == 2
        else:
            with pytest.raises(ValueError, match="needs 4 block positions, past the model's "
                                                 "max_blocks=3"):
                run_search(search, search.root(slots), config, add_noise=False)
    _, context = wm.initial_inference(slots)  # called directly: torch's own index error
    dynamics, _, context = wm.recurrent_inference(context, slots[:, -1], torch.zeros(1).long())
    dynamics, _, context = wm.recurrent_inference(context, dynamics.next_slots,
                                                  torch.zeros(1).long())
    with pytest.raises(IndexError):
        wm.recurrent_inference(context, dynamics.next_slots, torch.zeros(1).long())


def test_every_shipped_config_loads():
    from pathlib import Path

    # the slot configs: test_slots.py::test_every_shipped_slot_config_builds_and_encodes_a_frame
    root = Path(__file__).resolve().parents[1] / "configs"
    train_configs = [p for p in root.rglob("*.yaml") if not {"slots", "sweeps"} & set(p.parts)]
    assert len(train_configs) >= 10
    for path in train_configs:
        # a recipe for pretrained slots refuses oracle slots, the default
        extractor = (["slots.extractor=ext.safetensors"] if "pretrained_slots" in path.name
                     else [])
        config = load_config(TrainConfig, path, extractor)
        assert config.env.task


def test_task_configs_are_the_shared_base_plus_their_own_lines():
    from dataclasses import asdict
    from pathlib import Path

    cpu = Path(__file__).resolve().parents[1] / "configs" / "cpu"
    base = load_config(TrainConfig, cpu / "base.yaml")
    for name, task in (("object_interaction", "ObjectInteraction"),
                       ("object_comparison", "ObjectComparison"),
                       ("property_comparison", "PropertyComparison")):
        config = load_config(TrainConfig, cpu / f"{name}.yaml")
        assert asdict(config) == asdict(replace(base, env=replace(base.env, task=task)))
    goal = load_config(TrainConfig, cpu / "object_goal.yaml")
    assert goal.model == base.model and goal.model.embed_dim == 64
    assert goal.search.discount == 0.95 and goal.loss.absorbing_terminal
    assert goal.search.num_simulations == 16 and goal.env.task == "ObjectGoal"


def test_yaml_bases_chain_and_bad_files_are_refused(tmp_path):
    (tmp_path / "a.yaml").write_text("optim: {lr: 0.5}\nmodel: {embed_dim: 32}\n")
    (tmp_path / "b.yaml").write_text("_base_: a.yaml\nmodel: {num_heads: 2}\n")
    (tmp_path / "c.yaml").write_text("_base_: b.yaml\noptim: {lr: 0.25}\n")
    c = load_config(TrainConfig, tmp_path / "c.yaml")
    assert (c.optim.lr, c.model.embed_dim, c.model.num_heads) == (0.25, 32, 2)  # deep merge
    (tmp_path / "loop.yaml").write_text("_base_: loop.yaml\n")
    with pytest.raises(CometError, match="cycle"):
        load_config(TrainConfig, tmp_path / "loop.yaml")
    (tmp_path / "orphan.yaml").write_text("_base_: nowhere.yaml\n")
    with pytest.raises(CometError, match="nowhere.yaml does not exist"):
        load_config(TrainConfig, tmp_path / "orphan.yaml")
    marker = tmp_path / "ran"
    (tmp_path / "hostile.yaml").write_text(
        f"seed: !!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(CometError, match="not valid YAML"):
        load_config(TrainConfig, tmp_path / "hostile.yaml")
    assert not marker.exists()
    (tmp_path / "broken.yaml").write_text("optim: {lr: [\n")
    with pytest.raises(CometError, match="not valid YAML"):
        load_config(TrainConfig, tmp_path / "broken.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(CometError, match="mapping"):
        load_config(TrainConfig, tmp_path / "list.yaml")


def test_a_flat_config_of_the_old_form_is_read_as_the_tree(tmp_path):
    flat = tmp_path / "flat.yaml"
    flat.write_text("task: ObjectComparison\nlr: 0.002\ndiscount: 0.9\neval_simulations: 7\n"
                    "context_length: 4\nnum_simulations: 16\n"
                    "buffer_capacity: 500\nposition_loss_weight: 1.0\nslot_codes: 0\n"
                    "sticky_appearance: false\ntermination_coef: 1.0\n"
                    "model: {embed_dim: 32, support_scale: 1.0, termination_head: false,\n"
                    "        position_octaves: 0, slot_encoder_hidden: 0}\n")
    c = load_config(TrainConfig, flat)
    assert (c.env.task, c.optim.lr, c.search.discount, c.eval.simulations) == (
        "ObjectComparison", 0.002, 0.9, 7)
    assert c.replay.capacity == 500 and c.model.embed_dim == 32
    assert c.model.max_blocks == 32  # the flat era's default, which its checkpoints have
    # a removed option at a value that changed what the run did cannot be reproduced
    for line in ("slot_codes: 4", "sticky_appearance: true",
                 "model: {termination_head: true}", "model: {support_scale: 50}"):
        flat.write_text(f"task: ObjectGoal\n{line}\n")
        with pytest.raises(CometError, match="was removed"):
            load_config(TrainConfig, flat)


def test_config_files_layer_in_order(tmp_path):
    from pathlib import Path

    cpu = Path(__file__).resolve().parents[1] / "configs" / "cpu"
    base, recipe = cpu / "object_goal.yaml", cpu / "object_goal_pretrained_slots.yaml"
    plain = load_config(TrainConfig, base)
    layered = load_config(TrainConfig, [base, recipe],
                          ["slots.extractor=ext.safetensors", "loss.position_weight=3"])
    assert layered.model.residual_slots and not plain.model.residual_slots
    assert layered.model.embed_dim == plain.model.embed_dim == 64  # merged, not replaced
    assert layered.slots.appearance and layered.slots.overrides == ["num_slots=6"]
    assert layered.loss.position_weight == 3  # the overrides come last
    assert layered.search.num_simulations == plain.search.num_simulations == 16
    assert layered.search.discount == 0.95  # the task's, kept under the recipe
    with pytest.raises(CometError, match="pretrained extractor"):
        load_config(TrainConfig, [base, recipe])  # with oracle slots
    second = tmp_path / "sims.yaml"
    second.write_text("search: {num_simulations: 3}\n")
    assert load_config(TrainConfig, [base, second]).search.num_simulations == 3
    assert load_config(TrainConfig, [second, base]).search.num_simulations == 16
    with pytest.raises(CometError, match="nope.yaml"):
        load_config(TrainConfig, [base, tmp_path / "nope.yaml"])
    from comet.cli import build_parser

    args = build_parser().parse_args(["train", "--config", str(base), "--config", str(second),
                                      "seed=2"])
    assert args.config == [str(base), str(second)] and args.overrides == ["seed=2"]
    # the recipe's options work together on a (tiny) pretrained extractor
    config = load_config(TrainConfig, [recipe], TINY + [
        f"slots.extractor={tiny_extractor(tmp_path)}", "slots.fit_episodes=2",
        "run.total_env_steps=30", "eval.every=30", "env.kwargs={max_steps: 20}"])
    summary = train(config, tmp_path / "recipe", progress=False)
    assert summary["env_steps"] == 30
    assert Trainer(config, fit_slots=False).states.shape == (6, 8 + 14 + 2)


def test_comet_with_an_image_extractor_and_unizero_with_continuous_actions(tmp_path):
    from comet.slots import build_extractor, save_extractor

    path = tmp_path / "dino.safetensors"
    save_extractor(build_extractor("dinosaur", overrides=[
        "num_slots=3", "slot_dim=8", "image_size=64", "backbone=patches:16",
        "decoder_hidden=[16]"]), path)
    summary = train(tiny(f"slots.extractor={path}", "run.total_env_steps=30", "eval.every=30"),
                    tmp_path / "image", progress=False)
    assert summary["env_steps"] == 30
    summary = train(tiny("algo=unizero", "env.task=MountainCarContinuous-v0",
                         "run.total_env_steps=30", "eval.every=30",
                         "search.num_sampled_actions=4", "eval.episodes=1", "eval.envs=1",
                         "env.kwargs={max_episode_steps: 25}", short_episodes=False),
                    tmp_path / "continuous", progress=False)
    assert summary["env_steps"] == 30


def test_policy_targets_use_their_own_temperature():
    sharp = Trainer(tiny("acting.policy_target_temperature=0.01", "search.num_simulations=8"))
    plain = Trainer(tiny("search.num_simulations=8"))
    sharp.collector.reset()
    plain.collector.reset()
    _, sharp_targets, _, _ = sharp.collector.act(greedy=False, temperature=1.0)
    _, plain_targets, _, _ = plain.collector.act(greedy=False, temperature=1.0)
    assert np.allclose(sharp_targets.max(axis=1), 1.0, atol=1e-3)  # argmax of the visits
    assert (plain_targets.max(axis=1) < 0.99).all()  # the visit distribution itself
    assert np.allclose(plain_targets.sum(axis=1), 1.0)
    sharp.close()
    plain.close()


def test_the_collector_records_completed_q_policy_targets():
    t = Trainer(tiny("acting.policy_target=completed_q", "search.num_simulations=4"))
    t.collector.reset()
    seen = []
    t.collector.on_search = seen.append
    _, targets, _, _ = t.collector.act(greedy=False, temperature=1.0)
    assert np.allclose(targets, seen[0].completed_q_policy())
    assert not np.allclose(targets, seen[0].policy())
    t.close()
    with pytest.raises(CometError, match="acting.policy_target must be"):
        tiny("acting.policy_target=gumbel")


def test_loading_a_large_buffer_reads_each_array_once(tmp_path):
    import tracemalloc

    buf = ReplayBuffer(10**6)
    for _ in range(400):
        buf.add(segment(10, k=6, d=16))
    save_buffer(buf, tmp_path / "big.npz")
    tracemalloc.start()
    back = load_buffer(tmp_path / "big.npz", 10**6)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(back) == 4000
    # every segment slicing a fresh copy of the whole file would need hundreds of MB
    assert peak < 30 * 2**20


OLD_EXTRACTOR = "/tmp/oldfix/pre_redesign/isa.safetensors"  # as the old run recorded it


@pytest.mark.parametrize("name", ["oracle", "appearance"])
def test_a_run_written_before_the_config_tree_resumes_and_evaluates(tmp_path, name):
    """tests/data/pre_redesign: tiny runs written by the flat-config code (commit caafa7d),
    one with oracle slots, one with a slot-position extractor, appearance and scaled
    vectors: their config.yaml is flat and their checkpoints keep the appearance's scales
    under the old key."""
    import shutil
    from pathlib import Path

    shutil.copytree(Path(__file__).parent / "data" / "pre_redesign", tmp_path / "old")
    run = tmp_path / "old" / name
    text = (run / "config.yaml").read_text()
    assert "eval_simulations: 4" in text and "run:" not in text  # the flat form
    (run / "config.yaml").write_text(text.replace(OLD_EXTRACTOR,
                                                  str(tmp_path / "old" / "isa.safetensors")))
    saved = torch.load(run / "checkpoints" / "step-0000000030.pt", weights_only=True)
    config = load_config(TrainConfig, run / "config.yaml")
    assert config.eval.simulations == 4 and config.slots.appearance == (name == "appearance")
    t = Trainer(config, fit_slots=False)
    t.load_state_dict(saved)
    for k, v in saved["net"].items():
        assert torch.equal(t.net.state_dict()[k], v)
    # saved by the unfused optimiser of that time: the fused kernel stays on after the load
    assert all(g["fused"] for g in t.learner.optimizer.param_groups)
    if name == "appearance":
        assert torch.equal(t.states.geometry_scale, saved["slot_geometry_scale"])
        assert t.states.layout.vector_scale == 0.1 and t.learner.slot_weights is not None
    t.close()
    assert evaluate_run(run, 2)["env_steps"] == 30
    longer = load_config(TrainConfig, run / "config.yaml", ["run.total_env_steps=45"])
    assert train(longer, run, resume=True, progress=False)["env_steps"] == 45
    assert "run:" in (run / "config.yaml").read_text()  # rewritten as the tree
    assert evaluate_run(run, 2)["env_steps"] == 45


def test_the_release_loss_variants_against_direct_computations():
    """SPEC §7's options from the authors' release: the next-slot loss summed over slots,
    and label smoothing of the value and reward targets, whose cross-entropy is linear in
    the target: CE(l, (1 - e) t + e / n) = (1 - e) CE(l, t) + e mean_j(-log softmax(l)_j)."""
    t = trainer_with_replay("optim.lr=3e-3")
    batch = t.buffer.sample(t.rng, 6, 4, 2, 0.997, t.pad_actions)
    start = torch.zeros(6, dtype=torch.long)
    for _ in range(5):  # the heads start uniform, where smoothing changes no loss
        t.learner.step(batch, np.random.default_rng(0))

    def parts(**loss):
        t.learner.config = replace(t.config, loss=replace(t.config.loss, **loss))
        with torch.no_grad():
            return t.learner.losses(batch, start)

    plain, eps = parts(), 0.1
    summed, smoothed = parts(obs_sum_over_slots=True), parts(label_smoothing=eps)
    assert plain["obs"] > 0
    assert torch.allclose(summed["obs"], t.states.num_slots * plain["obs"])
    with torch.no_grad():
        states = torch.as_tensor(batch.states)
        out = t.net.world_model(t.net.encode(states[:, :4]), torch.as_tensor(batch.actions[:, :4]),
                                start)
    mask = torch.as_tensor(batch.mask, dtype=torch.float32)
    for name, logits in (("value", out.prediction.value), ("reward", out.dynamics.reward)):
        uniform = (-torch.log_softmax(logits, -1).mean(-1) * mask).sum(1).mean()
        assert torch.allclose(smoothed[name], (1 - eps) * plain[name] + eps * uniform, rtol=1e-5)
        assert not torch.allclose(smoothed[name], plain[name])
    for name in ("policy", "entropy"):  # untouched by either option
        assert torch.equal(smoothed[name], plain[name]) and torch.equal(summed[name], plain[name])
    t.close()


def test_bootstrap_values_from_the_bootstrap_sequence_against_a_pass_per_row():
    """loss.bootstrap_context=bootstrap (LightZero's): each row's values come from a pass
    that starts at its first bootstrap block, here one pass per row over just its own
    valid steps' bootstrap blocks (a row near a cut segment's end included); the
    whole-sequence context gives other values."""
    t = trainer_with_replay("loss.bootstrap_context=bootstrap")
    batch = t.buffer.sample(t.rng, 8, 4, 2, 0.997, t.pad_actions)
    torch.manual_seed(0)
    with torch.no_grad():  # the value head starts at zero everywhere
        for p in t.learner.target.parameters():
            p.add_(0.3 * torch.randn_like(p))
    start = t.learner.start_blocks(np.random.default_rng(9), 8)
    index = torch.as_tensor(batch.bootstrap_index)
    assert len(set(index.min(1).values.tolist())) > 1  # rows start at different blocks
    valid = batch.mask
    assert (~valid).any(1).sum() >= 2  # rows that reach past their segment's end
    wm = t.learner.target.world_model
    with torch.no_grad():
        tokens = t.learner.target.encode(torch.as_tensor(batch.states))
        actions = torch.as_tensor(batch.actions)
        got = t.learner.bootstrap_values(tokens, actions, start, index)
        for b in range(8):
            lo, hi = int(index[b][valid[b]].min()), int(index[b][valid[b]].max())
            values = wm.value_scalar(wm.sequence_values(
                tokens[b:b + 1, lo:hi + 1], actions[b:b + 1, lo:hi + 1], start[b:b + 1] + lo))
            mine = torch.as_tensor(valid[b])
            assert torch.allclose(got[b][mine], values[0, index[b][mine] - lo], atol=1e-5), b
        t.learner.config = replace(t.config, loss=replace(t.config.loss,
                                                          bootstrap_context="sequence"))
        whole = t.learner.bootstrap_values(tokens, actions, start, index)
    assert got.std() > 1e-3
    assert not torch.allclose(got, whole, atol=1e-4)
    with pytest.raises(CometError, match="bootstrap_context must be"):
        tiny("loss.bootstrap_context=sometimes")
    t.close()


def test_hard_target_updates_copy_the_online_network_every_n_steps():
    t = trainer_with_replay("optim.target_hard_update=3", "optim.lr=1e-2")
    batch = t.buffer.sample(t.rng, 6, 4, 2, 0.997, t.pad_actions)

    def snapshot(net):
        return [p.detach().clone() for p in net.parameters()]

    last_copy = snapshot(t.learner.target)
    for step in range(1, 7):
        t.learner.step(batch, np.random.default_rng(step))
        target, online = snapshot(t.learner.target), snapshot(t.net)
        equal_online = all(torch.equal(a, b) for a, b in zip(target, online, strict=True))
        if step % 3 == 0:
            assert equal_online
            last_copy = target
        else:
            assert not equal_online
            assert all(torch.equal(a, b) for a, b in zip(target, last_copy, strict=True))
    t.close()


def test_the_adaptive_entropy_weight_tracks_its_target_and_is_checkpointed(tmp_path):
    import math

    from comet.train.checkpoint import load_checkpoint
    from comet.train.entropy import AdaptiveEntropy

    e = AdaptiveEntropy(4, decay_steps=100)
    log4 = math.log(4)
    assert e.target(0) == pytest.approx(0.98 * log4)
    assert e.target(50) == pytest.approx(0.515 * log4)
    assert e.target(10**6) == pytest.approx(0.05 * log4)
    assert e.alpha == pytest.approx(0.05)
    for _ in range(50):  # sharper than the target: the bonus grows
        e.update(0.1, step=0)
    assert e.alpha > 0.05 * 1.03
    high = e.alpha
    for _ in range(20):  # flatter than the target: it shrinks ...
        e.update(log4, step=100)
    assert e.alpha < high
    for _ in range(3000):  # ... down to its bound, no further
        e.update(log4, step=100)
    assert e.alpha == pytest.approx(0.05)
    # a run logs alpha and its checkpoints keep it
    config = tiny("loss.adaptive_entropy=true", "loss.entropy_decay_steps=10")
    out = tmp_path / "entropy"
    train(config, out, progress=False)
    state, _, _, _ = load_checkpoint(out, 10**6, "cpu")
    assert "log_alpha" in state["entropy"]
    assert "train/entropy_alpha" in (out / "metrics.jsonl").read_text()
    t = Trainer(config)
    for _ in range(30):
        t.learner.entropy.update(0.0, step=0)
    moved = t.learner.entropy.alpha
    assert moved > 0.05 * 1.02
    fresh = Trainer(config)
    fresh.load_state_dict(t.state_dict() | {"torch_rng": torch.get_rng_state()})
    assert fresh.learner.entropy.alpha == pytest.approx(moved)
    fresh.close()
    # the bonus's weight in the loss is alpha
    for _ in range(4):
        t.collector.step()
    for i, b in enumerate(t.collector.builders):
        if len(b):
            t.buffer.add(b.close(t.collector.current[i], False))
    batch = t.buffer.sample(t.rng, 6, 4, 2, 0.997, t.pad_actions)
    with torch.no_grad():
        parts = t.learner.losses(batch, torch.zeros(6, dtype=torch.long))
    c = config.loss
    expect = (c.obs_coef * parts["obs"] + c.reward_coef * parts["reward"]
              + c.policy_coef * parts["policy"] + c.value_coef * parts["value"]
              - moved * parts["entropy"])
    assert torch.allclose(parts["loss"], expect)
    t.close()
    with pytest.raises(CometError, match="discrete actions"):
        Trainer(tiny("algo=unizero", "env.task=MountainCarContinuous-v0",
                     "loss.adaptive_entropy=true", short_episodes=False))


def test_evaluation_reports_each_counted_episode_for_progress_bars(capsys):
    t = Trainer(tiny())
    calls = []
    result = t.evaluator.evaluate(5, on_episode=lambda: calls.append(1))
    assert result["episodes"] == 5 and len(calls) == 5  # not the extra ones played
    assert t.evaluate(4, progress=True, desc="eval test")["episodes"] == 4
    assert "eval test" in capsys.readouterr().err
    t.close()


def test_a_random_actor_plays_at_the_random_rate():
    from comet.train.actor import RandomActor

    t = Trainer(tiny("eval.envs=4", short_episodes=False))
    # Object Goal's uniform random success rate is 0.253 (1000 episodes, RESULTS.md);
    # an actor stuck on one action, or a biased one, is far from it
    result = RandomActor(t.eval_envs, t.states, seed=0).evaluate(200)
    assert abs(result["success_rate"] - 0.253) < 3 * (0.253 * 0.747 / 200) ** 0.5
    assert result["episodes"] == 200 and result["length"] > 10
    t.close()


def test_a_random_actor_with_continuous_actions_plays_uniformly_within_bounds():
    from slot_stubs import IdentityStates, same_step_vector
    from test_sold import ReachTheTarget

    from comet.train.actor import RandomActor

    envs = same_step_vector(ReachTheTarget, 8)
    actor = RandomActor(envs, IdentityStates(ReachTheTarget.observation_space.shape), seed=3)
    actions = np.concatenate([actor.act(True, 1.0)[0] for _ in range(200)])
    assert actions.dtype == np.float32 and actions.shape == (1600, 1)
    assert actions.min() >= -1 and actions.max() <= 1
    assert abs(actions.mean()) < 0.05 and abs(actions.var() - 1 / 3) < 0.03  # U(-1, 1)
    # a and the target both uniform on [-1, 1], d = a - x: E[1 - d^2] = 1 - 2/3 with
    # Var(d^2) = E[d^4] - (2/3)^2 = 16/15 - 4/9, and P(|d| < 0.2) = 0.19 from d's
    # triangular density
    result = actor.evaluate(1600)
    assert abs(result["return"] - 1 / 3) < 3 * ((16 / 15 - 4 / 9) / 1600) ** 0.5
    assert abs(result["success_rate"] - 0.19) < 3 * (0.19 * 0.81 / 1600) ** 0.5
    envs.close()


def test_the_random_baseline_plays_the_evaluators_episodes(tmp_path, capsys, monkeypatch):
    from comet.cli import main
    from comet.train.actor import RandomActor

    starts = []
    reset = RandomActor.reset

    def spy(self):
        reset(self)
        starts.append(self.current.clone() if hasattr(self.current, "clone")
                      else self.current.copy())

    monkeypatch.setattr(RandomActor, "reset", spy)
    config = tiny("eval.envs=2", "eval.beside_random=true", "seed=5")
    t = Trainer(config)
    t.evaluator.reset()
    expected = t.evaluator.current
    t.close()
    out = tmp_path / "run"
    write_config(tmp_path, config)
    # train's last evaluation (eval.beside_random) and comet eval --beside-random
    assert main(["train", "--config", str(tmp_path / "config.yaml"), "--out", str(out),
                 "--quiet"]) == 0
    assert main(["eval", "--run", str(out), "--episodes", "6", "--beside-random",
                 "--quiet"]) == 0
    assert len(starts) == 2
    for start in starts:  # the evaluator's episode seeds, not the run's or a default
        assert np.array_equal(np.asarray(start), np.asarray(expected))
    printed = capsys.readouterr().out.splitlines()
    comparisons = [line for line in printed if "a uniform random policy on the same" in line]
    assert len(comparisons) == 2 and "over 6 episodes" in comparisons[1]
    summary = json.loads((out / "summary.json").read_text())
    assert 0 <= summary["random_success_rate"] <= 1


def test_an_evaluations_return_has_its_standard_error_and_is_printed_where_it_is_not_success():
    from types import SimpleNamespace

    from comet.cli import _beside_random
    from comet.train.actor import EnvLoop

    returns = [3.0, 7.0, 12.0, 2.0, 9.0]
    episodes = [SimpleNamespace(ret=r, success=r > 5, length=10, timed_out=False)
                for r in returns]
    loop = SimpleNamespace(greedy_episodes=lambda n, temperature, on_episode: episodes[:n])
    result = EnvLoop.evaluate(loop, 5)
    mean = sum(returns) / 5
    se = math.sqrt(sum((r - mean) ** 2 for r in returns) / 4 / 5)  # sample std / sqrt(n)
    assert result["return"] == pytest.approx(mean) and result["return_se"] == pytest.approx(se)
    assert EnvLoop.evaluate(loop, 1)["return_se"] == 0.0
    kills = result | {"random_success_rate": 0.2, "random_return": 4.0, "random_return_se": 0.5}
    lines = _beside_random(kills).splitlines()
    assert len(lines) == 2 and lines[1] == (
        f"greedy return {mean:.3f} +- {se:.3f}; the random policy's 4.000 +- 0.500")
    reaching = {"episodes": 5, "success_rate": 0.6, "return": 0.6, "return_se": 0.2,
                "random_success_rate": 0.2, "random_return": 0.2, "random_return_se": 0.2}
    assert len(_beside_random(reaching).splitlines()) == 1  # its return is its success
    stuck = reaching | {"timeout_rate": 0.35, "random_timeout_rate": 0.05}
    assert _beside_random(stuck).splitlines()[1] == (
        "episodes the time limit ended: greedy 35%, random 5%")


def test_an_evaluation_counts_the_episodes_the_time_limit_ended():
    from comet.envs import make_vector_env
    from comet.train.actor import RandomActor
    from comet.train.states import build_states

    class Constant(RandomActor):  # a deterministic policy: one move, always
        def act(self, greedy, temperature):
            return np.full(self.num_envs, 2), None, np.zeros(self.num_envs), None

    rates = {}
    for max_steps in (15, 50):
        envs = make_vector_env("ObjectGoal", 4, max_steps=max_steps)
        states = build_states("comet", tiny().slots, envs.single_observation_space, "cpu",
                              envs.metadata)
        for actor in (Constant(envs, states), RandomActor(envs, states, seed=2)):
            episodes = actor.greedy_episodes(40)
            # the env's rule: an episode ends on a contact (terminated) or at max_steps
            # (truncated), never both; one the time limit ended touched nothing
            for e in episodes:
                assert not e.timed_out or (e.length == max_steps and not e.success
                                           and e.ret == 0)
            actor.rng = np.random.default_rng(2)  # the random one: the same draws again
            rates[type(actor).__name__, max_steps] = rate = actor.evaluate(40)["timeout_rate"]
            assert rate == np.mean([e.timed_out for e in episodes])
        envs.close()
    # walking one way, an agent that has not touched anything by the wall stays there:
    # its share of timeouts does not depend on the limit; a random walk's falls with it
    assert rates["Constant", 15] == rates["Constant", 50] > 0.3
    assert rates["RandomActor", 50] < rates["RandomActor", 15] - 0.2


def test_a_resume_drops_the_metrics_logged_past_its_checkpoint(tmp_path):
    out = tmp_path / "run"
    train(tiny("run.checkpoint_every=90"), out, progress=False)
    with open(out / "metrics.jsonl", "a") as f:  # logged after the checkpoint, then killed
        f.write(json.dumps({"step": 99, "eval/success_rate": 1.0}) + "\n{\"step\": 1")
    train(load_config(TrainConfig, out / "config.yaml", ["run.total_env_steps=120"]), out,
          resume=True, progress=False)
    steps = [json.loads(x)["step"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(steps) and 99 not in steps and steps[-1] == 120


def test_a_resume_whose_slots_do_not_fit_its_replay_is_refused_before_the_config_changes(
        tmp_path):
    out = tmp_path / "run"
    train(tiny(), out, progress=False)
    before = (out / "config.yaml").read_text()
    wider = load_config(TrainConfig, out / "config.yaml", ["slots.oracle_slots=8"])
    with pytest.raises(CometError, match=r"another config.*slots\.oracle_slots: 6 -> 8"):
        train(wider, out, resume=True, progress=False)
    assert (out / "config.yaml").read_text() == before
    assert train(None, out, resume=True, progress=False)["env_steps"] == 90  # still resumes


def test_sigterm_checkpoints_and_stops_cleanly_and_the_run_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out = tmp_path / "run"
    args = [sys.executable, "-m", "comet.cli", "train", "--out", str(out), "--quiet", *TINY,
            "env.kwargs={max_steps: 20}", "run.total_env_steps=30000",
            "run.checkpoint_every=30", "eval.every=30000"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while not (out / "latest.json").is_file() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr[-2000:]
    assert "stopped by SIGTERM" in stdout and "--resume" in stdout
    steps = json.loads((out / "latest.json").read_text())["counters"]["env_steps"]
    assert 0 < steps < 30000
    assert not (out / "summary.json").exists()  # not a finished run
    more = load_config(TrainConfig, out / "config.yaml", ["run.total_env_steps=" + str(
        steps + 30)])
    summary = train(more, out, resume=True, progress=False)
    assert summary["env_steps"] == steps + 30 and summary["session_env_steps"] == 30


def test_a_non_finite_loss_stops_the_step_before_any_update():
    from comet.errors import NonFiniteError

    t = trainer_with_replay()
    batch = t.buffer.sample(t.rng, 6, 4, 2, 0.997, t.pad_actions)
    batch.rewards[0, 0] = np.nan
    before = [p.detach().clone() for p in t.net.parameters()]
    with pytest.raises(NonFiniteError, match=r"loss went non-finite at gradient step 0: .*reward"):
        t.learner.step(batch, np.random.default_rng(0))
    assert all(torch.equal(a, b) for a, b in zip(before, t.net.parameters(), strict=True))
    t.close()


def test_a_run_whose_model_blows_up_stops_with_a_message_and_a_finite_checkpoint(tmp_path):
    from comet.cli import main
    from comet.train.checkpoint import load_weights

    out = tmp_path / "run"
    code = main(["train", "--out", str(out), "--quiet", *TINY, "env.kwargs={max_steps: 20}",
                 "optim.lr=1e6", "run.checkpoint_every=3", "run.total_env_steps=300"])
    assert code == 2
    state, step = load_weights(out, "cpu")
    assert 0 < step < 300
    assert all(torch.isfinite(v).all() for v in state["net"].values())


def test_a_diverging_but_finite_loss_is_warned_of_once():
    from comet.train.learner import LossWatch

    watch = LossWatch(factor=100, warmup=10, decay=0.5)
    # a loss that falls and settles, or wobbles near 0, is no climb
    quiet = [watch.update(v, i) for i, v in enumerate([50, 20, 5, 2, 1] + [0.01, 0.5] * 50)]
    assert quiet == [None] * len(quiet)
    climbing = [watch.update(10.0 ** (i / 10), 200 + i) for i in range(60)]
    said = [m for m in climbing if m]
    assert len(said) == 1 and "diverging" in said[0] and "learning rate" in said[0]
    # it speaks when the average passes 100x the lowest average (floored at 1): near 10**2
    assert 100 < 10 ** ((200 + climbing.index(said[0]) - 200) / 10) < 300
    # a real run at optim.lr=10 (finite throughout, loss to 1e8 before the check) warns
    t = trainer_with_replay("optim.lr=10")
    t.learner.watch = LossWatch(factor=100, warmup=5, decay=0.5)
    with pytest.warns(UserWarning, match="diverging"):
        for i in range(60):
            t.learner.step(t.buffer.sample(t.rng, 6, 4, 2, 0.997, t.pad_actions),
                           np.random.default_rng(i))
    t.close()


class NanReward(gym.Env):
    """An image env whose third step pays NaN."""

    observation_space = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros((16, 16, 3), np.uint8), {}

    def step(self, action):
        self.t += 1
        return np.zeros((16, 16, 3), np.uint8), np.nan if self.t == 3 else 0.0, False, False, {}


def test_a_non_finite_reward_stops_collection_naming_the_env_copy():
    from comet.errors import NonFiniteError

    if "test/NanReward-v0" not in gym.registry:
        gym.register("test/NanReward-v0", entry_point=NanReward)
    t = Trainer(tiny("algo=unizero", "env.task=test/NanReward-v0", short_episodes=False))
    t.collector.step()
    t.collector.step()
    with pytest.raises(NonFiniteError, match="env copy 0 returned a non-finite reward .* step 3"):
        t.collector.step()
    assert len(t.buffer) == 0
    t.close()


def test_a_damaged_newest_checkpoint_falls_back_to_the_intact_one_before_it(tmp_path):
    out = tmp_path / "run"
    train(tiny("run.checkpoint_every=30"), out, progress=False)  # checkpoints at 60 and 90
    (out / "checkpoints" / "step-0000000090.pt").write_bytes(b"torn" * 10)
    with pytest.warns(UserWarning, match="damaged.*resuming from the intact step-0000000060"):
        summary = train(load_config(TrainConfig, out / "config.yaml",
                                    ["run.total_env_steps=120"]), out, resume=True,
                        progress=False)
    assert (summary["env_steps"], summary["session_env_steps"]) == (120, 60)
    for stamp in ("0000000090", "0000000120"):  # the newer ones, rewritten whole
        (out / "checkpoints" / f"step-{stamp}.pt").write_bytes(b"torn")
    with pytest.raises(CometError, match="no intact older checkpoint"):
        train(None, out, resume=True, progress=False)


def test_a_pickle_that_would_run_code_is_refused_without_unsafe_advice(tmp_path):
    import pickle

    out = tmp_path / "run"
    train(tiny(), out, progress=False)
    marker = tmp_path / "ran"

    class Hostile:
        def __reduce__(self):
            import os
            return (os.system, (f"touch {marker}",))

    for path in (out / "checkpoints").glob("*.pt"):
        path.write_bytes(pickle.dumps({"net": Hostile()}))
    with pytest.raises(CometError) as e:
        evaluate_run(out, 2)
    assert "unpickling it could run code" in str(e.value)
    assert "weights_only" not in str(e.value) and not marker.exists()


def test_a_run_that_fails_to_start_leaves_nothing_to_resume_behind(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(CometError, match="unknown task"):
        train(tiny("env.task=NoSuchTask"), out, progress=False)
    assert not out.exists()
    assert train(tiny(), out, progress=False)["env_steps"] == 90  # no --overwrite needed


def test_a_run_directory_in_use_by_another_trainer_is_refused_untouched(tmp_path):
    """An orphaned sweep worker or a second sweep over the same folder holds its runs'
    locks; resuming, overwriting or starting there is refused before anything changes."""
    from comet.rundir import hold_run

    out = tmp_path / "run"
    train(tiny("run.total_env_steps=30", "eval.every=30"), out, progress=False)
    other = hold_run(out)  # another open file: the same lock conflict as another process
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    try:
        longer = load_config(TrainConfig, out / "config.yaml", ["run.total_env_steps=60"])
        for attempt in (lambda: train(longer, out, resume=True, progress=False),
                        lambda: train(tiny(), out, overwrite=True, progress=False)):
            with pytest.raises(CometError, match=rf"in use by another process \(PID {os.getpid()}"):
                attempt()
        assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    finally:
        other.close()
    assert train(longer, out, resume=True, progress=False)["env_steps"] == 60


def test_a_custom_env_by_module_and_id_is_imported_again_at_evaluation(tmp_path, monkeypatch):
    import sys

    (tmp_path / "my_envs_mod.py").write_text(
        "import gymnasium as gym\n"
        "from test_train import Countdown\n"
        "if 'mine/Countdown-v0' not in gym.registry:\n"
        "    gym.register('mine/Countdown-v0', entry_point=Countdown)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "run"
    train(tiny("algo=unizero", "env.task=my_envs_mod:mine/Countdown-v0",
               short_episodes=False), out, progress=False)
    assert "my_envs_mod:mine/Countdown-v0" in (out / "config.yaml").read_text()
    import gymnasium as gym

    del gym.registry["mine/Countdown-v0"]  # a new process, as `comet eval` is
    sys.modules.pop("my_envs_mod", None)
    assert evaluate_run(out, 2)["episodes"] == 2
    with pytest.raises(CometError, match="cannot import 'no_such_mod'"):
        Trainer(tiny("env.task=no_such_mod:X-v0"))
