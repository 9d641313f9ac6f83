"""The pieces of the object-centric Dreamer baselines against direct references: the slot
graph network against a loop over slot pairs, slot-permutation equivariance of the
OCRSSM and invariance of its readouts, lambda-returns by hand, two-hot and symlog round
trips, the return scale against numpy's percentiles, and replay chunks against the
record rules."""

import copy

import numpy as np
import pytest
import torch

from comet.baselines.dreamer_math import (
    ReturnScale,
    SymlogTwoHot,
    lambda_returns,
    symexp,
    symlog,
)
from comet.baselines.ocdreamer import OCDreamerNet
from comet.baselines.ocrssm import OCRSSM, categorical_kl
from comet.baselines.sequence_replay import records, sample_chunks
from comet.baselines.slot_gnn import SlotGNN
from comet.train.buffer import ReplayBuffer, Segment
from comet.train.config import DreamerConfig


def reference_gnn(gnn: SlotGNN, nodes: torch.Tensor, action: torch.Tensor | None):
    """C-SWM message passing written as loops, in float64: for every receiver j, the sum
    over senders i != j of edge_mlp([n_i, n_j, a]), then node_mlp([n_j, sum, a])."""
    g = copy.deepcopy(gnn).double()

    def edge_mlp(x):
        return g.edge_out(g.edge_in(x))

    nodes = nodes.double()
    out = []
    for b in range(len(nodes)):
        a = [] if action is None else [action[b].double()]
        rows = []
        for j in range(nodes.shape[1]):
            total = torch.zeros(g.edge_in.out_features, dtype=torch.float64)
            for i in range(nodes.shape[1]):
                if i != j:
                    total = total + edge_mlp(torch.cat([nodes[b, i], nodes[b, j], *a]))
            rows.append(g.node(torch.cat([nodes[b, j], total, *a])))
        out.append(torch.stack(rows))
    return torch.stack(out)


@pytest.mark.parametrize("action_dim", [0, 3])
def test_slot_gnn_equals_a_loop_over_slot_pairs(action_dim):
    torch.manual_seed(0)
    gnn = SlotGNN(5, 7, hidden=16, action_dim=action_dim)
    nodes = torch.randn(3, 4, 5)
    action = torch.randn(3, action_dim) if action_dim else None
    with torch.no_grad():
        got = gnn(nodes, action)
    torch.testing.assert_close(got.double(), reference_gnn(gnn, nodes, action), atol=1e-5,
                               rtol=1e-5)
    # a single slot receives no message: only its own node MLP
    with torch.no_grad():
        alone = gnn(nodes[:, :1], action)
    torch.testing.assert_close(alone.double(), reference_gnn(gnn, nodes[:, :1], action),
                               atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="expects an action"):
        gnn(nodes, None if action_dim else torch.randn(3, 2))
    with pytest.raises(ValueError, match="expects nodes"):
        gnn(torch.randn(3, 4, 6), action)


def mode_sampling(rssm: OCRSSM) -> None:
    """Latent samples as modes, so that two passes can be compared."""
    sample = rssm.sample
    rssm.sample = lambda log_probs, mode=False: sample(log_probs, mode=True)


def test_permuting_the_slots_permutes_every_per_slot_state_and_not_the_readouts():
    torch.manual_seed(0)
    d = DreamerConfig(deter=16, stoch=4, classes=3, hidden=16)
    net = OCDreamerNet(slot_dim=6, num_actions=4, continuous=False, d=d).eval()
    mode_sampling(net.rssm)
    slots = torch.randn(2, 5, 4, 6)  # B, L, K, D
    actions = torch.nn.functional.one_hot(torch.randint(0, 4, (2, 5)), 4).float()
    first = torch.zeros(2, 5, dtype=torch.bool)
    first[:, 0] = first[1, 3] = True
    perm = torch.tensor([2, 0, 3, 1])
    with torch.no_grad():
        post, prior, posterior = net.rssm.observe(slots, actions, first)
        post_p, prior_p, posterior_p = net.rssm.observe(slots[:, :, perm], actions, first)
        for a, b in ((post.deter, post_p.deter), (post.stoch, post_p.stoch),
                     (prior, prior_p), (posterior, posterior_p)):
            torch.testing.assert_close(a[:, :, perm], b, atol=1e-5, rtol=1e-5)
        feat, feat_p = post.features, post_p.features
        torch.testing.assert_close(net.decoder(feat)[:, :, perm], net.decoder(feat_p),
                                   atol=1e-5, rtol=1e-5)
        for head in (net.reward, net.cont, net.actor, net.critic):
            torch.testing.assert_close(head(feat), head(feat_p), atol=1e-5, rtol=1e-5)
        # the slots' contents matter, and so does the action
        other = slots.clone()
        other[:, :, 1] += 1.0
        assert (net.rssm.observe(other, actions, first)[0].deter - post.deter).abs().max() > 1e-3
        assert (net.actor(feat) - net.actor(feat.roll(1, dims=0))).abs().max() > 1e-4


def test_an_episode_start_resets_the_state_and_the_action():
    torch.manual_seed(0)
    rssm = OCRSSM(slot_dim=3, action_dim=2, deter=8, stoch=2, classes=2, hidden=8)
    mode_sampling(rssm)
    slots = torch.randn(1, 4, 2, 3)
    actions = torch.randn(1, 4, 2)
    first = torch.tensor([[True, False, True, False]])
    with torch.no_grad():
        whole = rssm.observe(slots, actions, first)[0]
        tail = rssm.observe(slots[:, 2:], actions[:, 2:], first[:, 2:])[0]
        zeroed = actions.clone()
        zeroed[:, 2] = 0.0
        again = rssm.observe(slots, zeroed, first)[0]
    # from a start on, what came before is forgotten, and the action recorded at the start
    # is not read
    torch.testing.assert_close(whole.deter[:, 2:], tail.deter)
    torch.testing.assert_close(whole.stoch[:, 2:], tail.stoch)
    torch.testing.assert_close(whole.deter, again.deter)
    assert (whole.deter[:, 1] - whole.deter[:, 2]).abs().max() > 1e-3


def test_categorical_kl_against_a_direct_sum():
    torch.manual_seed(0)
    p = torch.log_softmax(torch.randn(3, 4, 5), -1).double()
    q = torch.log_softmax(torch.randn(3, 4, 5), -1).double()
    direct = sum(p[:, s, c].exp() * (p[:, s, c] - q[:, s, c]) for s in range(4) for c in range(5))
    torch.testing.assert_close(categorical_kl(p, q), direct)
    assert torch.allclose(categorical_kl(p, p), torch.zeros(3, dtype=torch.float64))


def test_lambda_returns_against_a_hand_computed_example():
    rewards = torch.tensor([1.0, 2.0])
    continues = torch.tensor([1.0, 0.0])  # the state after step 1 is terminal
    values = torch.tensor([0.5, 1.0, 3.0])
    got = lambda_returns(rewards, continues, values, discount=0.9, lam=0.5)
    # R_1 = 2 + 0.9 * 0 * (...) = 2; R_0 = 1 + 0.9 * (0.5 * 1.0 + 0.5 * 2) = 2.35
    torch.testing.assert_close(got, torch.tensor([2.35, 2.0]))
    # lam = 0: one-step TD targets; lam = 1: discounted sums bootstrapped at the end
    rewards, continues = torch.tensor([1.0, 2.0, 3.0]), torch.ones(3)
    values = torch.tensor([0.0, 10.0, 20.0, 30.0])
    torch.testing.assert_close(lambda_returns(rewards, continues, values, 0.5, 0.0),
                               rewards + 0.5 * values[1:])
    torch.testing.assert_close(lambda_returns(rewards, continues, values, 0.5, 1.0),
                               torch.tensor([1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 30,
                                             2 + 0.5 * 3 + 0.25 * 30, 3 + 0.5 * 30]))
    with pytest.raises(ValueError, match="H\\+1 values"):
        lambda_returns(rewards, continues, values[:3], 0.5, 0.5)


def test_symlog_and_two_hot_round_trip():
    x = torch.tensor([-3e6, -1234.5, -1.0, -0.3, 0.0, 1e-4, 0.7, 1.0, 55.0, 4e7],
                     dtype=torch.float64)
    torch.testing.assert_close(symexp(symlog(x)), x)
    head = SymlogTwoHot(255)
    head.bins = torch.linspace(-20, 20, 255, dtype=torch.float64)
    target = head.target(x)
    torch.testing.assert_close(target.sum(-1), torch.ones_like(x))
    assert ((target > 0).sum(-1) <= 2).all()
    # its expectation is symlog(x), so logits log(target) decode to x (inside the bins)
    inside = symlog(x).abs() <= 20
    torch.testing.assert_close(head.mean(torch.log(target))[inside], x[inside], rtol=1e-6,
                               atol=1e-9)
    assert torch.allclose(head.mean(torch.log(target))[~inside].abs(), symexp(
        torch.tensor(20.0, dtype=torch.float64)))
    # the loss is the cross-entropy: smallest at the target's own distribution
    logits = torch.log(target[3:4] + 1e-12)
    assert head.loss(logits, x[3:4]) < head.loss(logits, x[7:8])


def test_the_return_scale_follows_the_percentiles_and_never_scales_up():
    rng = np.random.default_rng(0)
    scale = ReturnScale(decay=0.5)
    a, b = rng.normal(0, 10, 1000), rng.normal(0, 30, 1000)
    first = scale.update(torch.tensor(a))
    assert np.isclose(first.item(), np.percentile(a, 95) - np.percentile(a, 5), rtol=1e-5)
    second = scale.update(torch.tensor(b))
    expect = 0.5 * (np.percentile(a, 95) - np.percentile(a, 5)) + 0.5 * (
        np.percentile(b, 95) - np.percentile(b, 5))
    assert np.isclose(second.item(), expect, rtol=1e-5)
    small = ReturnScale()
    assert small.update(torch.full((10,), 0.01) + torch.arange(10) * 1e-3).item() == 1.0
    restored = ReturnScale(decay=0.5)
    restored.load_state_dict(scale.state_dict())
    assert restored.update(torch.tensor(a)).item() == pytest.approx(
        scale.update(torch.tensor(a)).item())


def segment(start: int, steps: int, terminated: bool) -> Segment:
    """States numbered start.. (record ids), actions = 100 + step, rewards = step."""
    states = np.arange(start, start + steps + 1, dtype=np.float32)[:, None, None]
    return Segment(states, np.arange(steps) + 100, np.arange(steps, dtype=np.float32),
                   np.zeros((steps, 1), np.float32), terminated)


def test_chunks_follow_the_record_rules_across_episodes():
    buffer = ReplayBuffer(1000)
    episodes = [(0, 3, True), (10, 2, False), (20, 4, True)]  # (first state, steps, terminated)
    for e in episodes:
        buffer.add(segment(*e))
    # the records in storage order: (state, action that led there, reward, first, terminal)
    expect = []
    for start, steps, terminated in episodes:
        for p in range(steps + 1):
            expect.append((start + p, 100 + p - 1 if p else 0, p - 1 if p else 0.0, p == 0,
                           terminated and p == steps))
    assert records(buffer) == len(expect) == 12
    chunks = sample_chunks(buffer, np.random.default_rng(0), 200, 5)
    seen = set()
    for b in range(200):
        ids = chunks.states[b, :, 0, 0].astype(int)
        offset = [e[0] for e in expect].index(ids[0])
        seen.add(offset)
        for q in range(5):
            state, action, reward, first, terminal = expect[offset + q]
            assert ids[q] == state and chunks.actions[b, q] == action
            assert chunks.rewards[b, q] == reward
            assert chunks.first[b, q] == first and chunks.terminal[b, q] == terminal
    assert seen == set(range(12 - 5 + 1))  # every start, uniformly drawn
    with pytest.raises(ValueError, match="fewer than one chunk of 13"):
        sample_chunks(buffer, np.random.default_rng(0), 2, 13)
