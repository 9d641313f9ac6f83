"""OCRL-PPO (comet/baselines/ocrl_ppo.py): the slot pooling against a hand-built
transformer pass, its invariance to slot order, SB3's PPO through SlotVecEnv learning a
two-state problem, and a killed run resuming its step counter."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from killed_runs import kill_at
from slot_stubs import IdentityStates, same_step_vector
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger

from comet.baselines.ocrl_ppo import PolicyEvaluator, SlotPooling, SlotVecEnv, policy_kwargs
from comet.config import load_config
from comet.errors import CometError
from comet.train.config import PPOConfig, TrainConfig
from comet.train.run import evaluate_run, train

SLOTS, DIM = 5, 6


def space(k=SLOTS, d=DIM):
    return gym.spaces.Box(-np.inf, np.inf, (k, d), np.float32)


def reference_pooling(pool: SlotPooling, slots: torch.Tensor) -> torch.Tensor:
    """A post-LN encoder layer written out in float64 from the module's own weights: the
    projection, the CLS token first, multi-head attention over all tokens (no mask, no
    positions), residual + LayerNorm, ReLU feed-forward, residual + LayerNorm; the CLS
    row, then the shared ReLU MLP."""
    p = {k: v.double() for k, v in pool.state_dict().items()}
    layer = pool.encoder
    heads, e = layer.self_attn.num_heads, pool.cls.shape[-1]
    x = slots.double() @ p["project.weight"].T + p["project.bias"]
    x = torch.cat([p["cls"].expand(len(x), 1, e), x], 1)

    def norm(y, name):
        mean, var = y.mean(-1, keepdim=True), y.var(-1, unbiased=False, keepdim=True)
        return (y - mean) / torch.sqrt(var + layer.norm1.eps) * p[f"{name}.weight"] + p[
            f"{name}.bias"]

    qkv = x @ p["encoder.self_attn.in_proj_weight"].T + p["encoder.self_attn.in_proj_bias"]
    q, k, v = qkv.split(e, -1)
    d = e // heads
    out = torch.zeros_like(x)
    for b in range(len(x)):
        for h in range(heads):
            cols = slice(h * d, (h + 1) * d)
            scores = q[b, :, cols] @ k[b, :, cols].T / np.sqrt(d)
            out[b, :, cols] = torch.softmax(scores, -1) @ v[b, :, cols]
    attn = out @ p["encoder.self_attn.out_proj.weight"].T + p["encoder.self_attn.out_proj.bias"]
    x = norm(x + attn, "encoder.norm1")
    ff = torch.relu(x @ p["encoder.linear1.weight"].T + p["encoder.linear1.bias"])
    x = norm(x + ff @ p["encoder.linear2.weight"].T + p["encoder.linear2.bias"], "encoder.norm2")
    y = x[:, 0]
    for i in range(0, len(pool.mlp), 2):
        y = torch.relu(y @ p[f"mlp.{i}.weight"].T + p[f"mlp.{i}.bias"])
    return y


def test_slot_pooling_equals_a_hand_built_transformer_pass_and_ignores_slot_order():
    torch.manual_seed(0)
    pool = SlotPooling(space(), embed_dim=16, num_heads=4, ff_dim=24, dropout=0.1,
                       shared=(12, 8)).eval()
    with torch.no_grad():  # a CLS token away from zero, so that its weights are read
        pool.cls.normal_()
    slots = torch.randn(3, SLOTS, DIM)
    with torch.no_grad():
        got = pool(slots)
        torch.testing.assert_close(got.double(), reference_pooling(pool, slots),
                                   atol=1e-5, rtol=1e-5)
        assert got.shape == (3, 8) and pool.features_dim == 8
        # no positional encoding: the slots' order does not matter, but their contents do
        perm = torch.randperm(SLOTS)
        torch.testing.assert_close(pool(slots[:, perm]), got, atol=1e-6, rtol=1e-5)
        changed = slots.clone()
        changed[:, 2] += 1.0
        assert (pool(changed) - got).abs().max() > 1e-3
    # OCRL's sizes: slot_dim -> 128, 8 heads, torch's default feed-forward, CLS at zero
    paper = SlotPooling(space())
    assert paper.project.out_features == 128 and paper.encoder.self_attn.num_heads == 8
    assert paper.encoder.linear1.out_features == 2048 and not paper.encoder.norm_first
    assert torch.count_nonzero(paper.cls) == 0 and paper.features_dim == 64


def test_slot_pooling_refuses_observations_that_are_not_slot_tables():
    with pytest.raises(CometError, match=r"shape \(K, D\)"):
        SlotPooling(gym.spaces.Box(0, 255, (64, 64, 3), np.uint8))


class TwoStates(gym.Env):
    """Each step shows one of two states; the agent is paid 1 for action 0 in state A and
    action 1 in state B, 0 otherwise. The state is written in a slot that moves to a
    random row with the other rows noise, so that the pooling has to find it by content.
    Episodes last 4 steps (truncated); success: every action right."""

    observation_space = space()
    action_space = gym.spaces.Discrete(2)

    def _obs(self):
        obs = self.np_random.normal(0, 0.3, (SLOTS, DIM)).astype(np.float32)
        obs[:, 0] = 0.0
        row = self.np_random.integers(SLOTS)
        obs[row, 0] = 1.0  # the marker
        obs[row, 1] = 1.0 if self.state else -1.0
        return obs

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.right = 0, 0
        self.state = int(self.np_random.integers(2))
        return self._obs(), {}

    def step(self, action):
        reward = float(int(action) == self.state)
        self.right += int(reward)
        self.t += 1
        self.state = int(self.np_random.integers(2))
        truncated = self.t >= 4
        return self._obs(), reward, False, truncated, {"is_success": self.right == 4}



def vector(n):
    return same_step_vector(TwoStates, n)


def test_ppo_through_slot_vec_env_learns_the_two_state_problem():
    torch.manual_seed(0)
    envs = SlotVecEnv(vector(4), IdentityStates((SLOTS, DIM)))
    p = PPOConfig(n_steps=64, batch_size=64, n_epochs=4, lr=1e-3, embed_dim=32, num_heads=4,
                  ff_dim=64, dropout=0.0, shared=[32], head=[32])
    model = PPO("MlpPolicy", envs, learning_rate=p.lr, n_steps=p.n_steps,
                batch_size=p.batch_size, n_epochs=p.n_epochs, ent_coef=0.0,
                policy_kwargs=policy_kwargs(p), seed=0, device="cpu")
    model.set_logger(Logger(None, []))  # no SB3-<time> folder in /tmp
    evaluator = PolicyEvaluator(vector(4), IdentityStates((SLOTS, DIM)), model.policy, seed=100)
    before = evaluator.evaluate(40)["return"]
    model.learn(6000)
    after = evaluator.evaluate(40)
    assert before < 3.0  # chance: 2 of 4 steps right
    assert after["return"] > 3.8 and after["success_rate"] > 0.85, after
    # the vec env counted every finished episode (4 steps each, all envs in step)
    assert len(envs.episodes) == model.num_timesteps // 4
    # truncated episodes carry their last frame for SB3's bootstrap
    envs.reset()
    for _ in range(3):
        envs.step(np.zeros(4, np.int64))
    _, _, done, infos = envs.step(np.zeros(4, np.int64))
    assert done.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert all(i["terminal_observation"].shape == (SLOTS, DIM) for i in infos)
    envs.close()
    evaluator.envs.close()


class NanAtThirdStep(TwoStates):
    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, float("nan") if self.t == 3 else reward, terminated, truncated, info


def test_a_non_finite_reward_stops_ppo_collection_naming_the_env_copy():
    from comet.errors import NonFiniteError

    envs = SlotVecEnv(gym.vector.SyncVectorEnv(
        [TwoStates, NanAtThirdStep], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP),
        IdentityStates((SLOTS, DIM)))
    envs.reset()
    for _ in range(2):
        envs.step(np.zeros(2, np.int64))
    with pytest.raises(NonFiniteError, match="env copy 1 .* at step 3 of its episode"):
        envs.step(np.zeros(2, np.int64))
    envs.close()


def tiny_ppo(*overrides):
    return load_config(TrainConfig, None, [
        "algo=ocrl_ppo", "env.task=ObjectGoal", "env.num_envs=2", "run.total_env_steps=400",
        "run.checkpoint_every=100", "run.log_every=50", "eval.every=100", "eval.episodes=2",
        "eval.envs=2", "ppo.n_steps=32", "ppo.batch_size=16", "ppo.n_epochs=2",
        "ppo.embed_dim=16", "ppo.num_heads=2", "ppo.ff_dim=32", *overrides])


def test_ppo_config_values_are_checked():
    with pytest.raises(CometError, match="batch_size=128 needs a rollout"):
        tiny_ppo("ppo.batch_size=128")
    with pytest.raises(CometError, match="not divisible"):
        tiny_ppo("ppo.num_heads=3")
    with pytest.raises(CometError, match="gae_lambda must be in"):
        tiny_ppo("ppo.gae_lambda=1.5")


def test_a_ppo_run_checkpoints_at_rollout_starts_and_evaluates(tmp_path):
    out = tmp_path / "run"
    summary = train(tiny_ppo("eval.beside_random=true"), out, progress=False)
    assert summary["env_steps"] == 400 and 0 <= summary["success_rate"] <= 1
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    evals = [x["step"] for x in lines if "eval/success_rate" in x]
    assert evals == [100, 200, 300, 400]
    # the random policy beside the last evaluation only
    assert [x["step"] for x in lines if "eval/random_success_rate" in x] == [400]
    assert any("train/value_loss" in x for x in lines)
    # checkpoints at rollout starts (multiples of 64) past each 100, and the end
    stamps = sorted(p.stem for p in (out / "checkpoints").glob("*.pt"))
    assert stamps == ["step-0000000384", "step-0000000400"]
    state = torch.load(out / "checkpoints" / "step-0000000384.pt", weights_only=True)
    assert state["counters"]["env_steps"] == 384 and state["n_updates"] == 6 * 2
    assert evaluate_run(out, 4)["env_steps"] == 400


def test_a_killed_ppo_run_resumes_from_its_checkpoint_and_continues_the_counter(tmp_path):
    out = tmp_path / "run"
    args = ["algo=ocrl_ppo", "env.num_envs=2", "run.total_env_steps=3000",
            "run.checkpoint_every=200", "eval.every=1000", "eval.episodes=2", "eval.envs=2",
            "ppo.n_steps=32", "ppo.batch_size=16", "ppo.n_epochs=1", "ppo.embed_dim=16",
            "ppo.num_heads=2", "ppo.ff_dim=32"]
    killed_at = kill_at(out, ["--task", "ObjectGoal", *args], 400, timeout=120)
    resumed_from = json.loads((out / "latest.json").read_text())["counters"]["env_steps"]
    assert resumed_from >= killed_at and resumed_from % 64 == 0  # a rollout start
    shorter = load_config(TrainConfig, out / "config.yaml",
                          [f"run.total_env_steps={resumed_from + 128}"])
    summary = train(shorter, out, resume=True, progress=False)
    assert summary["env_steps"] == resumed_from + 128 and summary["session_env_steps"] == 128
    steps = [json.loads(x)["step"] for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert steps == sorted(steps) and steps[-1] == resumed_from + 128
    state = torch.load(sorted((out / "checkpoints").glob("*.pt"))[-1], weights_only=True)
    # the update counter went on from the checkpoint's: one more update of one epoch (the
    # second rollout ends at the budget, before its update)
    assert state["n_updates"] == resumed_from // 64 + 1
