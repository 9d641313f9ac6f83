"""OCRL-PPO (SPEC §9): Stable-Baselines3's PPO over frozen slots, pooled by a one-layer
transformer with a learned CLS token (Yoon et al.'s OCRL agent). Only the features
extractor and the glue are written here: SB3 collects, computes advantages and updates.

    the task's vector env -> slots (the same frozen extractor as COMET, batched over the
    envs, each env's previous slots seeding its next frame)  -> SlotVecEnv (SB3's VecEnv)
    SB3 PPO.learn, with a callback that evaluates (greedy, on separate envs, COMET's
    protocol), logs metrics.jsonl / TensorBoard and checkpoints

Checkpoints hold the policy and optimiser state dicts (loaded with weights_only=True;
SB3's own zip format pickles). One is written at the first rollout start at or past each
multiple of run.checkpoint_every, where the rollout buffer is empty, so a resume loses
nothing it had learned from; a SIGTERM stops at once and a resume redoes the steps since
that checkpoint.
"""

from __future__ import annotations

import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from comet.errors import CometError, torch_device, torch_threads
from comet.train.actor import EnvLoop, Episode, check_finite
from comet.train.config import PPOConfig, TrainConfig
from comet.train.run import (
    EvaluatesWithItsEvaluator,
    build_task,
    save_run_checkpoint,
    schedule_marks,
    with_random_baseline,
)


class SlotPooling(BaseFeaturesExtractor):
    """(B, K, D) slots -> (B, shared[-1]): Linear(D, E), a learned CLS token (zero at
    start) before the slots, one post-LN transformer encoder layer with no positional
    encoding (so the output does not depend on the slots' order), the CLS token's output,
    then the shared ReLU MLP of OCRL's actor-critic."""

    def __init__(self, observation_space: gym.spaces.Box, embed_dim: int = 128,
                 num_heads: int = 8, ff_dim: int = 2048, dropout: float = 0.1,
                 shared: tuple[int, ...] = (64, 64)):
        if len(observation_space.shape) != 2:
            raise CometError(f"OCRL-PPO pools slots of shape (K, D), got observations of "
                             f"shape {observation_space.shape}")
        super().__init__(observation_space, features_dim=shared[-1] if shared else embed_dim)
        self.project = nn.Linear(observation_space.shape[-1], embed_dim)
        self.cls = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.encoder = nn.TransformerEncoderLayer(embed_dim, num_heads, ff_dim, dropout,
                                                  batch_first=True)
        layers, width = [], embed_dim
        for hidden in shared:
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        self.mlp = nn.Sequential(*layers)

    def pooled(self, slots: torch.Tensor) -> torch.Tensor:
        """(B, K, D) -> the CLS token's output (B, E)."""
        x = self.project(slots)
        x = torch.cat([self.cls.expand(len(x), -1, -1), x], 1)
        return self.encoder(x)[:, 0]

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.pooled(slots))


def policy_kwargs(p: PPOConfig) -> dict:
    return dict(features_extractor_class=SlotPooling,
                features_extractor_kwargs=dict(embed_dim=p.embed_dim, num_heads=p.num_heads,
                                               ff_dim=p.ff_dim, dropout=p.dropout,
                                               shared=tuple(p.shared)),
                net_arch=dict(pi=list(p.head), vf=list(p.head)), activation_fn=nn.Tanh,
                ortho_init=False)


class SlotVecEnv(VecEnv):
    """The task's gymnasium vector env (SAME_STEP autoreset) seen through the slot
    extractor, as SB3's VecEnv: observations are the stored slots (N, K, D). A truncated
    episode's last frame is encoded too (``terminal_observation``, which SB3 bootstraps
    from); finished episodes are kept in ``episodes`` for the caller to drain."""

    def __init__(self, envs: gym.vector.VectorEnv, states):
        self.envs, self.states = envs, states
        space = gym.spaces.Box(-np.inf, np.inf, states.shape, np.float32)
        super().__init__(envs.num_envs, space, envs.single_action_space)
        self.raw = None  # the extractor's slots of the current frames (the next seeds)
        self.returns = np.zeros(self.num_envs)
        self.lengths = np.zeros(self.num_envs, np.int64)
        self.episodes: list[Episode] = []
        self.actions = None

    def reset(self) -> np.ndarray:
        obs, info = self.envs.reset(seed=self._seeds[0])
        self._reset_seeds()
        states, self.raw = self.states.encode(obs, info.get("objects"))
        self.returns[:], self.lengths[:] = 0.0, 0
        return states

    def step_async(self, actions: np.ndarray) -> None:
        self.actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.envs.step(self.actions)
        check_finite(rewards, obs, self.lengths)
        done = terminated | truncated
        states, raw = self.states.encode(obs, info.get("objects"), prev=self.raw, first=done)
        self.returns += rewards
        self.lengths += 1
        infos = [{} for _ in range(self.num_envs)]
        cut = np.flatnonzero(truncated & ~terminated)
        if len(cut):
            objects = info.get("final_info", {}).get("objects")
            last, _ = self.states.encode(
                np.stack([info["final_obs"][i] for i in cut]),
                None if objects is None else objects[cut],
                prev=self.raw[torch.as_tensor(cut, device=self.raw.device)],
                first=np.zeros(len(cut), bool))
            for row, i in enumerate(cut):
                infos[i] = {"terminal_observation": last[row], "TimeLimit.truncated": True}
        final_info = info.get("final_info", {})
        for i in np.flatnonzero(done):
            success = "is_success" in final_info and bool(final_info["is_success"][i])
            self.episodes.append(Episode(int(i), float(self.returns[i]), int(self.lengths[i]),
                                         success, bool(truncated[i] and not terminated[i])))
            self.returns[i], self.lengths[i] = 0.0, 0
        self.raw = raw
        return states, np.asarray(rewards, np.float32), done, infos

    def close(self) -> None:
        self.envs.close()

    def get_attr(self, attr_name, indices=None):
        values = self.envs.get_attr(attr_name)
        return [values[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        raise CometError("SlotVecEnv does not set attributes of its environments")

    def env_method(self, method_name, *args, indices=None, **kwargs):
        values = self.envs.call(method_name, *args, **kwargs)
        return [values[i] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


class PolicyEvaluator(EnvLoop):
    """COMET's evaluation protocol (EnvLoop.evaluate) acting with the PPO policy's most
    probable action (its mean, for continuous actions)."""

    def __init__(self, envs, states, policy, seed: int):
        super().__init__(envs, states, seed=seed)
        self.policy = policy

    @torch.no_grad()
    def act(self, greedy: bool, temperature: float):
        self.policy.set_training_mode(False)
        actions, _ = self.policy.predict(self.current, deterministic=greedy)
        return actions, None, None, None


class PPOTrainer(EvaluatesWithItsEvaluator):
    """What an OCRL-PPO run needs, built from a TrainConfig; the same face as Trainer
    (state_dict, load_state_dict, evaluate, close) for ``comet eval`` and resume."""

    def __init__(self, config: TrainConfig, fit_slots: bool = True):
        self.config = c = config
        torch_threads(c.threads)
        self.device = torch_device(c.device)
        envs, self.eval_envs, self.states = build_task(c, self.device, fit_slots)
        self.vec_env = SlotVecEnv(envs, self.states)
        p = c.ppo
        self.model = PPO("MlpPolicy", self.vec_env, learning_rate=p.lr, n_steps=p.n_steps,
                         batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma,
                         gae_lambda=p.gae_lambda, clip_range=p.clip_range, ent_coef=p.ent_coef,
                         vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm,
                         policy_kwargs=policy_kwargs(p), seed=c.seed, device=self.device,
                         verbose=0)
        # metrics go to the run's own logs; a Logger without a folder writes nothing
        # (SB3's configure(None) makes an empty SB3-<time> folder in /tmp every time)
        self.model.set_logger(Logger(None, []))
        self.net = self.model.policy  # what checkpoints hold and check for finite weights
        self.evaluator = PolicyEvaluator(self.eval_envs, self.states, self.model.policy,
                                         seed=c.seed + 10_000)
        self.counters = {"env_steps": 0, "episodes": 0, "grad_steps": 0}

    def state_dict(self) -> dict:
        return {"policy": self.model.policy.state_dict(),
                "optimizer": self.model.policy.optimizer.state_dict(),
                "n_updates": self.model._n_updates, "slots": self.states.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        try:
            self.model.policy.load_state_dict(state["policy"])
            self.model.policy.optimizer.load_state_dict(state["optimizer"])
            self.states.load_state_dict(state["slots"])
        except (RuntimeError, KeyError, ValueError) as e:
            raise CometError(f"checkpoint does not fit this config: {e}") from e
        self.model._n_updates = int(state["n_updates"])
        torch.set_rng_state(state["torch_rng"])

    def close(self) -> None:
        self.vec_env.close()
        self.eval_envs.close()


class _RunCallback(BaseCallback):
    """The run's schedule inside SB3's loop: evaluation every eval.every env steps,
    metrics every run.log_every, checkpoints at rollout starts, and the stop (budget,
    max_minutes, SIGTERM)."""

    def __init__(self, t: PPOTrainer, out: Path, logger, stop, progress: bool):
        super().__init__()
        from tqdm import tqdm

        self.t, self.out, self.log, self.stop = t, out, logger, stop
        c = t.config
        self.last = schedule_marks(t.counters["env_steps"], c.eval.every,
                                   c.run.checkpoint_every)
        self.started = self.tick = time.time()
        self.recent: list[bool] = []
        # SB3 counts epochs; a gradient step here is one minibatch, as in COMET's count
        self.minibatches = -(-c.ppo.n_steps * c.env.num_envs // c.ppo.batch_size)
        self.final: dict[str, float] = {}
        self.learn_seconds, self.rollout_end = 0.0, None
        # updates and evaluations since the last log, left out of the collection rate
        self.not_collecting = 0.0
        self.bar = tqdm(total=c.run.total_env_steps, initial=t.counters["env_steps"],
                        unit="step", desc=f"train ocrl_ppo {c.env.task}", disable=not progress)

    def _on_rollout_end(self) -> None:
        self.rollout_end = time.time()

    def _on_rollout_start(self) -> None:
        if self.rollout_end is not None:  # the update of the last rollout ran since
            self.learn_seconds += time.time() - self.rollout_end
            self.not_collecting += time.time() - self.rollout_end
        steps = self.t.counters["env_steps"]
        if steps - self.last["ckpt"] >= self.t.config.run.checkpoint_every:
            save_run_checkpoint(self.out, self.t, None, None)
            self.last["ckpt"] = steps

    def _on_step(self) -> bool:
        t, c = self.t, self.t.config
        n = t.vec_env.num_envs
        t.counters["env_steps"] = steps = self.model.num_timesteps
        t.counters["grad_steps"] = self.model._n_updates * self.minibatches
        finished = t.vec_env.episodes
        t.counters["episodes"] += len(finished)
        self.recent = (self.recent + [e.success for e in finished])[-100:]
        finished.clear()
        self.bar.update(n)
        if self.stop.signalled:
            return False
        if steps - self.last["log"] >= c.run.log_every:
            now = time.time()
            logs = self.model.logger.name_to_value
            collecting = now - self.tick - self.not_collecting
            values = {"collect_steps_per_s": (steps - self.last["log"]) / max(collecting, 1e-9),
                      "success_recent": float(np.mean(self.recent)) if self.recent else 0.0,
                      "episodes": t.counters["episodes"], "grad_steps": t.counters["grad_steps"]}
            values |= {k: float(v) for k, v in logs.items() if k.startswith("train/")}
            self.log.log(steps, values)
            self.bar.set_postfix(episodes=t.counters["episodes"],
                                 success=f"{values['success_recent']:.2f}", refresh=False)
            self.last["log"], self.tick, self.not_collecting = steps, now, 0.0
        out_of_time = (c.run.max_minutes is not None
                       and time.time() - self.started > 60 * c.run.max_minutes)
        done = steps >= c.run.total_env_steps or out_of_time
        if steps - self.last["eval"] >= c.eval.every or done:
            tic = time.time()
            self.final = t.evaluate(desc=f"eval at {steps} env steps")
            if done and c.eval.beside_random:
                self.final = with_random_baseline(t, self.final)
            self.not_collecting += time.time() - tic
            self.log.log(steps, {f"eval/{k}": v for k, v in self.final.items()})
            self.last["eval"] = steps
        if done:  # the run's end: its last checkpoint, mid-rollout
            save_run_checkpoint(self.out, t, None, None)
            return False
        return True


def run_ppo(t: PPOTrainer, out: Path, logger, stop, progress: bool
            ) -> tuple[dict[str, float], float]:
    """PPO.learn up to the budget; returns (the final evaluation, empty when stopped by a
    signal; seconds spent in updates)."""
    c = t.config
    t.model.num_timesteps = t.counters["env_steps"]
    callback = _RunCallback(t, out, logger, stop, progress)
    try:
        t.model.learn(c.run.total_env_steps - t.model.num_timesteps, callback=callback,
                      reset_num_timesteps=False)
    finally:
        callback.bar.close()
    return callback.final, callback.learn_seconds
