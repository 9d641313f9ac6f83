"""SOLD (comet/baselines/sold.py, slot_transformers.py): the ALiBi bias against a loop,
slot-order equivariance of the dynamics and invariance of the aggregators, causality in
time, the dynamics overfitting fixed sequences, the agent learning a one-step reaching
task (and not with dynamics blind to the action), the refusal on discrete tasks, and
runs through COMET's run loop with resume, after a clean stop and after a kill."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from killed_runs import kill_at, resume_after_kill
from slot_stubs import IdentityStates, same_step_vector, train_and_evaluate

from comet.baselines.slot_transformers import (
    OCVPDynamics,
    SlotAggregator,
    alibi_bias,
    alibi_slopes,
)
from comet.baselines.sold import SOLDActor, SOLDLearner, SOLDNet, single_episode
from comet.config import load_config
from comet.errors import CometError
from comet.train.checkpoint import load_checkpoint
from comet.train.config import SOLDConfig, TrainConfig
from comet.train.run import evaluate_run, train, trainer_class


def test_alibi_bias_against_a_loop():
    times = torch.tensor([0, 0, 0, 1, 1, 1, 2, 2, 2])
    bias = alibi_bias(times, 4)
    slopes = [2 ** (-8 * (h + 1) / 4) for h in range(4)]
    assert torch.allclose(alibi_slopes(4), torch.tensor(slopes))
    for h in range(4):
        for i in range(len(times)):
            for j in range(len(times)):
                gap = int(times[i] - times[j])
                expect = -math.inf if gap < 0 else -slopes[h] * gap
                assert bias[h, i, j].item() == pytest.approx(expect)


def test_the_dynamics_follow_the_slots_and_the_aggregator_ignores_their_order():
    torch.manual_seed(0)
    dyn = OCVPDynamics(6, 3, dim=16, layers=2, heads=4, ff=32).eval()
    agg = SlotAggregator(6, 5, dim=16, layers=2, heads=4, ff=32).eval()
    slots, actions = torch.randn(2, 4, 5, 6), torch.randn(2, 4, 3)
    perm = torch.tensor([3, 0, 4, 1, 2])
    with torch.no_grad():
        pred, out = dyn(slots, actions), agg(slots)
        torch.testing.assert_close(dyn(slots[:, :, perm], actions), pred[:, :, perm],
                                   atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(agg(slots[:, :, perm]), out, atol=1e-5, rtol=1e-5)
        # causal in time: frame t's outputs do not read later frames, but do read earlier
        later = slots.clone()
        later[:, 3] += 1.0
        torch.testing.assert_close(dyn(later, actions)[:, :3], pred[:, :3])
        torch.testing.assert_close(agg(later)[:, :3], out[:, :3])
        earlier = slots.clone()
        earlier[:, 0] += 1.0
        assert (agg(earlier)[:, 3] - out[:, 3]).abs().max() > 1e-4
        assert (dyn(earlier, actions)[:, 3] - pred[:, 3]).abs().max() > 1e-4
        # and the action is read
        assert (dyn(slots, actions + 1.0) - pred).abs().max() > 1e-4


def test_single_episode_marks_the_frames_before_the_next_start():
    first = torch.tensor([[True, False, False, True, False], [False, True, False, False, True]])
    assert single_episode(first).tolist() == [[True, True, True, False, False],
                                              [True, False, False, False, False]]


def test_the_dynamics_overfit_a_handful_of_fixed_sequences():
    torch.manual_seed(0)
    s = SOLDConfig(dim=32, heads=4, ff=64, dynamics_layers=2, head_layers=1, context=3,
                   start_frames=2, batch_length=6, model_lr=1e-3)
    net = SOLDNet(3, 2, s)
    learner = SOLDLearner(net, s, "cpu")
    rng = np.random.default_rng(0)
    # a point moved by the action: slot 0 at x_t, x_{t+1} = x_t + 0.3 a_t; slot 1 still
    slots = np.zeros((4, 6, 2, 3), np.float32)
    taken = rng.uniform(-1, 1, (4, 5, 2)).astype(np.float32)
    slots[:, 0, 0, :2] = rng.uniform(-1, 1, (4, 2))
    slots[:, :, 1] = rng.normal(size=(4, 1, 3))
    for t in range(5):
        slots[:, t + 1, 0, :2] = slots[:, t, 0, :2] + 0.3 * taken[:, t]
    args = (torch.as_tensor(slots), torch.as_tensor(taken), torch.zeros(4, 6), torch.ones(4, 6),
            torch.ones(4, 6, dtype=torch.bool))
    first = learner.world_model_loss(*args)[1]["dynamics_loss"]
    for _ in range(300):
        loss, metrics = learner.world_model_loss(*args)
        learner.apply(loss, learner.model_opt, net.world_model(), 100.0, "world model")
    assert metrics["dynamics_loss"] < 0.05 * first


K, D = 2, 3


class ReachTheTarget(gym.Env):
    """An agent (mark 1) and a target at x in [-1, 1] (mark 0), in random slot order. One
    step: the agent moves to x = action; reward 1 - (action - target)^2, success within
    0.2. The slots' order says nothing."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (K, D), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def _obs(self):
        obs = np.zeros((K, D), np.float32)
        obs[self.order[0]] = (1.0, self.agent, 0.0)
        obs[self.order[1]] = (0.0, self.target, 1.0)
        return obs

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.order = self.np_random.permutation(K)
        self.agent, self.target = 0.0, float(self.np_random.uniform(-1, 1))
        return self._obs(), {}

    def step(self, action):
        self.agent = float(np.clip(action[0], -1, 1))
        gap = abs(self.agent - self.target)
        return self._obs(), 1.0 - gap ** 2, True, False, {"is_success": gap < 0.2}



def vector(n):
    return same_step_vector(ReachTheTarget, n)


TINY = SOLDConfig(dim=32, heads=4, ff=64, dynamics_layers=1, head_layers=2, context=2,
                  start_frames=1, batch_size=16, batch_length=4, imag_horizon=1,
                  model_lr=3e-3, critic_lr=1e-3, actor_lr=3e-4)


def train_on_reach(updates: int, blind_dynamics: bool = False) -> dict[str, float]:
    torch.manual_seed(0)
    net = SOLDNet(D, 1, TINY)
    if blind_dynamics:  # the broken agent: its dynamics never see the action
        dynamics = net.dynamics.forward
        net.dynamics.forward = lambda slots, actions: dynamics(slots, torch.zeros_like(actions))
    learner = SOLDLearner(net, TINY, "cpu")
    return train_and_evaluate(SOLDActor, net, learner, vector, IdentityStates((K, D)), TINY,
                              updates)


def test_sold_learns_to_reach_the_target_and_not_with_blind_dynamics():
    # acting at x = 0 (the untrained actor's mode) returns 1 - E[x^2] = 0.67 and succeeds
    # 20% of the time; the actor's gradient runs through the dynamics, so without the
    # action in them it gets none
    learned = train_on_reach(500)
    assert learned["return"] > 0.85 and learned["success_rate"] > 0.4, learned
    blind = train_on_reach(500, blind_dynamics=True)
    assert blind["return"] < 0.75 and blind["success_rate"] < 0.3, blind


TINY_RUN = ["algo=sold", "env.task=ObjectReaching", "env.kwargs={render_size: 16, max_steps: 20}",
            "env.num_envs=2", "eval.episodes=2",
            "eval.envs=2", "run.replay_ratio=0.25", "run.learning_starts=10", "run.log_every=20",
            "sold.dim=16", "sold.heads=2", "sold.ff=32", "sold.dynamics_layers=1",
            "sold.head_layers=1", "sold.batch_size=4", "sold.batch_length=6",
            "sold.imag_horizon=3"]


def test_sold_refuses_discrete_tasks_and_bad_values():
    config = load_config(TrainConfig, None, ["algo=sold", "env.task=ObjectGoal", "env.num_envs=2",
                                             "eval.envs=2"])
    with pytest.raises(CometError, match="SOLD is for continuous actions.*use ocdreamer"):
        trainer_class("sold")(config)
    with pytest.raises(CometError, match="must exceed sold.start_frames"):
        load_config(TrainConfig, None, ["algo=sold", "sold.batch_length=3"])
    with pytest.raises(CometError, match="not divisible"):
        load_config(TrainConfig, None, ["algo=sold", "sold.heads=7"])


def test_a_sold_run_on_object_reaching_trains_evaluates_and_resumes(tmp_path):
    pytest.importorskip("causal_world")
    out = tmp_path / "run"
    config = load_config(TrainConfig, None, TINY_RUN + [
        "run.total_env_steps=80", "run.checkpoint_every=40", "eval.every=40"])
    summary = train(config, out, progress=False)
    assert summary["env_steps"] == 80 and 0 <= summary["success_rate"] <= 1
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines if "eval/success_rate" in x] == [40, 80]
    trained = [x for x in lines if "train/dynamics_loss" in x]
    assert trained and all(np.isfinite(x["train/loss"]) for x in trained)
    state, buffer, counters, _ = load_checkpoint(out, 10**6, "cpu")
    t = trainer_class("sold")(config, fit_slots=False)
    t.load_state_dict(state)
    assert t.learner.steps == counters["grad_steps"] > 0 and len(buffer) > 0
    t.close()
    more = load_config(TrainConfig, out / "config.yaml", ["run.total_env_steps=100"])
    summary = train(more, out, resume=True, progress=False)
    assert summary["env_steps"] == 100 and summary["session_env_steps"] == 20
    after = torch.load(sorted((out / "checkpoints").glob("*.pt"))[-1], weights_only=True)
    assert after["learner"]["steps"] == after["counters"]["grad_steps"] == counters[
        "grad_steps"] + 5
    assert evaluate_run(out, 2)["env_steps"] == 100


def test_a_killed_sold_run_resumes_its_counters_and_rng_states(tmp_path):
    pytest.importorskip("causal_world")
    out = tmp_path / "run"
    kill_at(out, [*TINY_RUN, "run.total_env_steps=4000", "run.checkpoint_every=40",
                  "eval.every=4000"], 80)
    counters, after = resume_after_kill(out, "sold", 40)
    assert after["counters"]["grad_steps"] == counters["grad_steps"] + 40 * 0.25
