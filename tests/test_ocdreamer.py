"""OCDreamer (comet/baselines/ocdreamer.py): the agent learns a two-object task in which
the side of the marked object must be touched, and does not when its dynamics cannot see
the action; the world model overfits fixed sequences; runs checkpoint, evaluate and
resume through COMET's run loop, counters and RNG states continuing."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from killed_runs import kill_at, resume_after_kill
from slot_stubs import IdentityStates, same_step_vector, train_and_evaluate

from comet.baselines.ocdreamer import DreamerActor, DreamerLearner, OCDreamerNet
from comet.baselines.sequence_replay import sample_chunks
from comet.config import load_config
from comet.errors import CometError, NonFiniteError
from comet.train.buffer import ReplayBuffer
from comet.train.checkpoint import load_checkpoint
from comet.train.config import DreamerConfig, TrainConfig
from comet.train.run import evaluate_run, train, trainer_class

K, D = 2, 4


class TouchTheMarked(gym.Env):
    """Two objects, one at x = -1 (left) and one at x = +1, in random slot order; one of
    them is marked. Action 0 touches the left one, 1 the right one; one step, reward 1
    (success) for the marked one. The slots' order says nothing: a policy must read
    which slot is marked and where it is."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (K, D), np.float32)
    action_space = gym.spaces.Discrete(K)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.obs = self.np_random.normal(0, 0.3, (K, D)).astype(np.float32)
        self.side = self.np_random.permutation(K)  # slot k's object is on side[k]
        self.marked = int(self.np_random.integers(K))
        self.obs[:, 0] = 0.0
        self.obs[self.marked, 0] = 1.0
        self.obs[:, 1] = np.where(self.side == 0, -1.0, 1.0)
        return self.obs, {}

    def step(self, action):
        reward = float(int(action) == self.side[self.marked])
        return self.obs, reward, True, False, {"is_success": reward > 0}



def vector(n):
    return same_step_vector(TouchTheMarked, n)


TINY = DreamerConfig(deter=32, stoch=8, classes=8, hidden=32, batch_size=16, batch_length=8,
                     imag_horizon=1, model_lr=1e-3, critic_lr=1e-3, actor_lr=1e-4)


def train_on_touch(updates: int, blind_dynamics: bool = False) -> float:
    """Greedy success after ``updates`` gradient steps, one per step of 4 envs."""
    torch.manual_seed(0)
    net = OCDreamerNet(D, K, False, TINY)
    if blind_dynamics:  # the broken agent: its dynamics never see the action
        advance = net.rssm.advance
        net.rssm.advance = lambda state, action: advance(state, torch.zeros_like(action))
    learner = DreamerLearner(net, TINY, "cpu")
    return train_and_evaluate(DreamerActor, net, learner, vector, IdentityStates((K, D)), TINY,
                              updates)["success_rate"]


def test_ocdreamer_learns_to_touch_the_marked_object_and_not_with_blind_dynamics():
    # imagined rewards must depend on the action: without it the actor has no signal
    assert train_on_touch(700) > 0.9
    assert train_on_touch(700, blind_dynamics=True) < 0.7


def test_the_world_model_overfits_a_handful_of_fixed_sequences():
    torch.manual_seed(0)
    d = DreamerConfig(deter=32, stoch=4, classes=4, hidden=32, batch_size=4, batch_length=6,
                      model_lr=3e-3)
    net = OCDreamerNet(3, 2, False, d)
    learner = DreamerLearner(net, d, "cpu")
    rng = np.random.default_rng(0)
    from comet.baselines.sequence_replay import Chunks

    chunks = Chunks(rng.normal(size=(4, 6, 2, 3)).astype(np.float32), rng.integers(0, 2, (4, 6)),
                    rng.integers(0, 2, (4, 6)).astype(np.float32), np.eye(6, dtype=bool)[[0] * 4],
                    np.zeros((4, 6), bool))
    chunks.terminal[:, -1] = True
    first = None
    for _ in range(300):
        loss, _, m = learner.world_model_loss(chunks)
        m.pop("start_continues")
        first = first or m
        learner.apply(loss, learner.model_opt, net.world_model(), 1000.0, "world model")
    # the slots are reconstructed, the rewards and the ends predicted
    assert m["recon_loss"] < 0.1 * first["recon_loss"]
    assert m["cont_loss"] < 0.05
    with torch.no_grad():
        post = net.rssm.observe(torch.as_tensor(chunks.states), net.encode_actions(
            torch.as_tensor(chunks.actions)), torch.as_tensor(chunks.first))[0]
        rewards = learner.two_hot.mean(net.reward(post.features))
    target = torch.as_tensor(chunks.rewards)
    assert (rewards - target).abs().mean() < 0.2
    assert ((rewards > 0.5).float() == target).float().mean() > 0.85


def test_a_non_finite_loss_stops_before_any_update():
    net = OCDreamerNet(D, K, False, TINY)
    learner = DreamerLearner(net, TINY, "cpu")
    buffer = ReplayBuffer(100)
    collector = DreamerActor(vector(2), IdentityStates((K, D)), net, "cpu", record=True)
    while len(buffer) < 10:
        for seg in collector.step()[1]:
            buffer.add(seg)
    chunks = sample_chunks(buffer, np.random.default_rng(0), 4, 4)
    chunks.rewards[0, 1] = np.nan
    before = [p.detach().clone() for p in net.parameters()]
    with pytest.raises(NonFiniteError, match="world model loss went non-finite at gradient step 0"):
        learner.step(chunks)
    assert all(torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))


TINY_RUN = ["algo=ocdreamer", "env.task=ObjectGoal", "env.kwargs={max_steps: 20}",
            "env.num_envs=2", "eval.episodes=2",
            "eval.envs=2", "run.replay_ratio=0.25", "run.learning_starts=20",
            "dreamer.deter=16", "dreamer.hidden=16", "dreamer.stoch=4", "dreamer.classes=4",
            "dreamer.batch_size=4", "dreamer.batch_length=8", "dreamer.imag_horizon=3"]


def test_ocdreamer_config_values_are_checked():
    with pytest.raises(CometError, match="reanalyze_every"):
        load_config(TrainConfig, None, TINY_RUN + ["replay.reanalyze_every=100"])
    with pytest.raises(CometError, match="compile speeds up the search"):  # it has none
        load_config(TrainConfig, None, TINY_RUN + ["compile=true"])
    with pytest.raises(CometError, match="discount must be in"):
        load_config(TrainConfig, None, TINY_RUN + ["dreamer.discount=1.5"])
    with pytest.raises(CometError, match="imag_starts must be >= 0"):
        load_config(TrainConfig, None, TINY_RUN + ["dreamer.imag_starts=-1"])


def test_an_ocdreamer_run_trains_evaluates_and_its_checkpoint_holds_the_state(tmp_path):
    out = tmp_path / "run"
    config = load_config(TrainConfig, None, TINY_RUN + [
        "run.total_env_steps=120", "run.checkpoint_every=60", "eval.every=60",
        "run.log_every=20"])
    summary = train(config, out, progress=False)
    assert summary["env_steps"] == 120 and 0 <= summary["success_rate"] <= 1
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines if "eval/success_rate" in x] == [60, 120]
    trained = [x for x in lines if "train/actor_loss" in x]
    assert trained and 0 < trained[-1]["grad_steps"] <= (120 - 20) * 0.25
    state, buffer, counters, _ = load_checkpoint(out, 10**6, "cpu")
    assert counters["env_steps"] == 120 and len(buffer) > 0
    t = trainer_class("ocdreamer")(config, fit_slots=False)
    t.load_state_dict(state)
    for k, v in state["net"].items():
        assert torch.equal(t.net.state_dict()[k], v)
    assert t.learner.steps == counters["grad_steps"] > 0
    t.close()
    assert evaluate_run(out, 2)["env_steps"] == 120


def test_a_killed_ocdreamer_run_resumes_its_counters_and_rng_states(tmp_path):
    out = tmp_path / "run"
    kill_at(out, [*TINY_RUN, "run.total_env_steps=4000", "run.checkpoint_every=40",
                  "eval.every=4000"], 80)
    counters, after = resume_after_kill(out, "ocdreamer", 40)
    assert after["counters"]["grad_steps"] == counters["grad_steps"] + 40 * 0.25
