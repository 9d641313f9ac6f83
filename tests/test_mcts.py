"""The batched search against a plain-Python reference, on exact models."""

import math

import numpy as np
import pytest
from mcts_models import ChainMDP, RandomTreeModel, random_eval

from comet.mcts import NodeEval, SearchConfig, run_search
from comet.mcts.search import visit_policy


class RefNode:
    def __init__(self, prior, reward):
        self.prior, self.reward = prior, reward
        self.children = {}
        self.visits, self.value_sum = 0, 0.0

    def value(self):
        return self.value_sum / self.visits

    def q(self, gamma):
        return self.reward + gamma * self.value()


def reference_search(tree_index, num_actions, sims, gamma, c1=1.25, c2=19652.0, delta=0.01,
                     legal=None):
    """MuZero search written plainly: dict children, Python floats, first-index ties."""
    legal = legal if legal is not None else [True] * num_actions
    _, v0, p0 = random_eval(tree_index, (), num_actions)
    p0 = np.where(legal, p0, 0)
    root = RefNode(p0 / p0.sum(), 0.0)
    lo, hi = math.inf, -math.inf
    root.visits, root.value_sum = 1, v0
    nodes = {(): root}
    for _ in range(sims):
        node, path, parent_q, actions = root, [root], 0.0, ()
        while True:
            is_root = node is root
            qs = [c.q(gamma) for c in node.children.values() if c.visits]
            if is_root and qs:
                mean_q = sum(qs) / len(qs)
            else:
                mean_q = (parent_q + sum(qs)) / (len(qs) + 1)
            best, best_score = None, -math.inf
            for a in range(num_actions):
                if is_root and not legal[a]:
                    continue
                child = node.children.get(a)
                n = child.visits if child else 0
                q = child.q(gamma) if child and child.visits else mean_q
                if hi >= lo:
                    q = (q - lo) / max(hi - lo, delta)
                q = min(max(q, 0.0), 1.0)
                pb = (math.log((node.visits + c2 + 1) / c2) + c1) * math.sqrt(node.visits)
                score = q + node.prior[a] * pb / (1 + n)
                if score > best_score:
                    best, best_score = a, score
            actions = actions + (best,)
            if best not in node.children:
                r, v, p = random_eval(tree_index, actions, num_actions)
                leaf = RefNode(p, r)
                node.children[best] = leaf
                nodes[actions] = leaf
                path.append(leaf)
                break
            node, parent_q = node.children[best], mean_q
            path.append(node)
        g = v
        for n in reversed(path):
            n.value_sum += g
            n.visits += 1
            if n is not root:
                q = n.q(gamma)
                lo, hi = min(lo, q), max(hi, q)
            g = n.reward + gamma * g
    return nodes


@pytest.mark.parametrize("num_actions,sims", [(2, 30), (4, 50), (9, 80), (18, 40)])
def test_visits_match_reference_node_by_node(num_actions, sims):
    batch = 3
    model = RandomTreeModel(batch, num_actions)
    config = SearchConfig(num_simulations=sims, discount=0.9, random_ties=False)
    result = run_search(model, model.root(), config, add_noise=False)
    tree = result.tree
    for b in range(batch):
        ref = reference_search(b, num_actions, sims, 0.9)
        assert len(ref) == sims + 1
        ours = {model.paths[b][n]: n for n in range(sims + 1)}
        assert set(ours) == set(ref)
        for actions, node in ours.items():
            assert tree.visits[b, node] == ref[actions].visits, actions
            assert tree.value_sum[b, node] == pytest.approx(ref[actions].value_sum, abs=1e-9)
        assert max(len(a) for a in ours) >= 3  # the search went several levels deep
        for a, q in enumerate(tree.root_q(0.9)[b]):
            child = ref[()].children.get(a)
            assert q == pytest.approx(child.q(0.9)) if child and child.visits else np.isnan(q)


def reference_completed_q_policy(tree_index, num_actions, sims, gamma, legal,
                                 c_visit=50.0, c_scale=0.1):
    """Gumbel MuZero's improved policy over the reference tree, in Python floats."""
    nodes = reference_search(tree_index, num_actions, sims, gamma, legal=legal)
    root = nodes[()]
    _, v0, _ = random_eval(tree_index, (), num_actions)
    visits = {a: c.visits for a, c in root.children.items()}
    total = sum(visits.values())
    seen_p = sum(root.prior[a] for a in visits)
    mixed = (v0 + total * sum(root.prior[a] * root.children[a].q(gamma) for a in visits)
             / seen_p) / (1 + total)
    completed = {a: root.children[a].q(gamma) if a in visits else mixed
                 for a in range(num_actions) if legal[a]}
    lo, hi = min(completed.values()), max(completed.values())
    scale = (c_visit + max(visits.values())) * c_scale
    logits = {a: math.log(root.prior[a]) + scale * (q - lo) / max(hi - lo, 1e-8)
              for a, q in completed.items()}
    z = sum(math.exp(x) for x in logits.values())
    return [math.exp(logits[a]) / z if a in logits else 0.0 for a in range(num_actions)]


@pytest.mark.parametrize("num_actions,sims", [(3, 2), (5, 16), (9, 30)])
def test_completed_q_policy_matches_reference(num_actions, sims):
    batch = 3
    legal = np.ones((batch, num_actions), bool)
    legal[1, 1] = legal[2, 0] = False
    model = RandomTreeModel(batch, num_actions)
    result = run_search(model, model.root(),
                        SearchConfig(num_simulations=sims, discount=0.9, random_ties=False),
                        legal=legal, add_noise=False)
    target = result.completed_q_policy()
    assert (result.root_visits == 0).any()  # some children take the mixed value
    for b in range(batch):
        ref = reference_completed_q_policy(b, num_actions, sims, 0.9, list(legal[b]))
        assert target[b] == pytest.approx(ref, abs=1e-12)


def test_completed_q_policy_uses_the_prior_before_noise():
    model = ChainMDP(2, 4, length=3)
    root = model.root()
    root.prior = np.array([[0.1, 0.2, 0.3, 0.4], [0.4, 0.3, 0.2, 0.1]])
    noisy = run_search(model, root, SearchConfig(num_simulations=3, discount=0.9),
                       rng=np.random.default_rng(0), add_noise=True)
    assert np.allclose(noisy.network_prior, root.prior)
    # three simulations on a chain whose only reward is three steps away: every Q is 0,
    # so the target is the prior, where the visits are one per tried action
    assert np.allclose(noisy.completed_q_policy(), root.prior)
    assert not np.allclose(noisy.policy(), root.prior)


def test_completed_q_policy_follows_the_searched_values():
    """A one-step bandit (action 2 pays 1) with a prior that ranks it third: 16
    simulations give it 0.75 of the visits, the completed-Q target nearly all its mass."""
    class Bandit:
        def expand(self, parents, actions, paths, depths, new_node):
            reward = np.where((parents == 0) & (actions == 2), 1.0, 0.0)
            return NodeEval(np.zeros(len(parents)), np.full((len(parents), 5), 0.2), reward)

    prior = np.array([[0.35, 0.3, 0.15, 0.1, 0.1]])
    result = run_search(Bandit(), NodeEval(np.zeros(1), prior),
                        SearchConfig(num_simulations=16, discount=0.9, random_ties=False),
                        add_noise=False)
    assert result.completed_q_policy()[0, 2] > 0.97
    assert result.policy()[0, 2] < 0.8


def test_legal_mask_at_root():
    num_actions, sims = 5, 40
    legal = np.array([[True, False, True, False, True]])
    model = RandomTreeModel(1, num_actions)
    result = run_search(model, model.root(),
                        SearchConfig(num_simulations=sims, discount=0.9, random_ties=False),
                        legal=legal, add_noise=False)
    assert (result.root_visits[0, ~legal[0]] == 0).all()
    assert result.root_visits.sum() == sims
    ref = reference_search(0, num_actions, sims, 0.9, legal=list(legal[0]))
    for a in range(num_actions):
        expected = ref[(a,)].visits if (a,) in ref else 0
        assert result.root_visits[0, a] == expected


def test_model_is_asked_with_the_true_path():
    model = RandomTreeModel(2, 3)
    result = run_search(model, model.root(), SearchConfig(num_simulations=25, random_ties=False),
                        add_noise=False)
    tree = result.tree
    for parents, actions, paths, depths, new_node in model.calls:
        for b in range(2):
            chain, node = [], int(parents[b])
            while node >= 0:
                chain.append(node)
                node = tree.parent[b, node]
            assert list(paths[b, :depths[b] + 1]) == chain[::-1]
            assert tree.children[b, parents[b], actions[b]] == new_node


@pytest.mark.parametrize("length,sims", [(3, [10, 50, 200, 800]), (4, [50, 200, 800, 2000])])
def test_finds_the_only_rewarding_path(length, sims):
    gamma = 0.9
    true_value = gamma ** (length - 1)  # reward 1 on the length-th step, values all 0
    errors = []
    for n in sims:
        model = ChainMDP(1, 4, length)
        result = run_search(model, model.root(), SearchConfig(num_simulations=n, discount=gamma),
                            rng=np.random.default_rng(0), add_noise=False)
        errors.append(abs(result.root_value[0] - true_value))
        if n >= sims[-2]:
            assert result.select_actions(greedy=True)[0] == 0
    assert errors == sorted(errors, reverse=True) and errors[0] > 0.5 * true_value
    assert errors[-1] < 0.15 * true_value


def test_root_noise_and_random_ties_are_seeded():
    def run(seed):
        model = RandomTreeModel(4, 4)
        return run_search(model, model.root(), SearchConfig(num_simulations=30),
                          rng=np.random.default_rng(seed)).root_visits

    assert np.array_equal(run(1), run(1))
    assert not np.array_equal(run(1), run(2))


def test_visit_policy_and_action_selection():
    visits = np.array([[0, 10, 30, 10], [5, 5, 0, 0]])
    p1 = visit_policy(visits, 1.0)
    assert np.allclose(p1[0], [0, 0.2, 0.6, 0.2])
    p = visit_policy(visits, 0.25)
    assert np.allclose(p[0], np.array([0, 1, 81, 1]) / 83)
    assert np.allclose(p[1], [0.5, 0.5, 0, 0])
    assert np.allclose(visit_policy(np.array([[1e6, 1]]), 0.01).sum(), 1)
    with pytest.raises(ValueError):
        visit_policy(visits, 0)


def test_sampling_actions_follows_the_visit_distribution():
    model = RandomTreeModel(1, 3)
    result = run_search(model, model.root(), SearchConfig(num_simulations=40, random_ties=False),
                        add_noise=False)
    rng = np.random.default_rng(0)
    probs = result.policy(1.0)[0]
    picks = np.bincount([result.select_actions(rng, 1.0)[0] for _ in range(4000)], minlength=3)
    assert np.allclose(picks / 4000, probs, atol=0.03)
    assert result.select_actions(greedy=True)[0] == result.root_visits[0].argmax()


class Bandit1D:
    """Continuous 1-D bandit: reward -(a - 0.4)^2 * 4, episode over; the policy is a wide
    Gaussian, so the search must find the good samples itself."""

    def __init__(self, k, seed=0):
        self.k = k
        self.rng = np.random.default_rng(seed)

    def sample(self, batch):
        return np.tanh(self.rng.normal(0, 1.0, size=(batch, self.k, 1))).astype(np.float32)

    def root(self, batch):
        return NodeEval(np.zeros(batch), np.full((batch, self.k), 1 / self.k),
                        child_actions=self.sample(batch))

    def expand(self, parents, actions, paths, depths, new_node):
        batch = len(parents)
        at_root = parents == 0
        reward = np.where(at_root, -4 * (actions[:, 0] - 0.4) ** 2, 0.0)
        return NodeEval(np.zeros(batch), np.full((batch, self.k), 1 / self.k), reward,
                        self.sample(batch))


def test_sampled_search_concentrates_near_the_optimum():
    model = Bandit1D(k=20)
    sims = 200
    result = run_search(model, model.root(8), SearchConfig(num_simulations=sims, discount=0.9),
                        rng=np.random.default_rng(0), add_noise=False)
    actions = result.root_actions[..., 0]  # (B, K)
    visits = result.root_visits
    assert visits.sum(axis=1).tolist() == [sims] * 8
    near = np.abs(actions - 0.4) < 0.3
    share = (visits * near).sum(axis=1) / sims
    # most visits go to the samples near the optimum, far more than their share of samples
    assert share.mean() > 0.6 and (share > 1.5 * near.mean(axis=1)).all()
    chosen = actions[np.arange(8), result.select_actions(greedy=True)]
    assert np.abs(chosen - 0.4).mean() < 0.5 * np.abs(actions - 0.4).mean()


def test_config_and_input_checks():
    with pytest.raises(ValueError):
        SearchConfig(num_simulations=0)
    with pytest.raises(ValueError):
        SearchConfig(discount=1.5)
    model = RandomTreeModel(1, 3)
    with pytest.raises(ValueError, match="rng"):
        run_search(model, model.root(), SearchConfig())
    with pytest.raises(ValueError, match="legal"):
        run_search(model, model.root(), SearchConfig(random_ties=False), add_noise=False,
                   legal=np.zeros((1, 3), bool))
