"""The training loop, top to bottom (CleanRL style):

    collect one step in every environment (one batched search)  -> segments into replay
    gradient steps at the replay ratio                           -> learner
    every eval_every env steps: greedy evaluation on separate environments
    every checkpoint_every env steps: a resumable checkpoint

A run directory holds config.yaml, metrics.jsonl, tb/ (TensorBoard), checkpoints/ and
latest.json; ``resume=True`` continues the newest checkpoint.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from comet.config import load_config
from comet.envs import make_vector_env
from comet.errors import CometError
from comet.mcts import SearchConfig
from comet.metrics import MetricsLogger
from comet.rundir import fresh_run_dir, write_json_atomic, write_text_atomic
from comet.slots.appearance import GEOMETRY_DIMS
from comet.train.actor import Actor
from comet.train.buffer import ReplayBuffer
from comet.train.checkpoint import load_checkpoint, load_weights, save_checkpoint
from comet.train.config import TrainConfig
from comet.train.learner import Learner
from comet.train.networks import action_shape, build_network
from comet.train.reanalyze import reanalyze
from comet.train.states import build_states


def search_config(config: TrainConfig, simulations: int) -> SearchConfig:
    return SearchConfig(num_simulations=simulations, discount=config.discount, c1=config.c1,
                        c2=config.c2, dirichlet_alpha=config.dirichlet_alpha,
                        dirichlet_weight=config.dirichlet_weight)


class Trainer:
    """Everything a run needs, built from a TrainConfig (also used by ``comet eval``).
    ``fit_slots=False`` leaves what the slot states fit at a run's start (the codebook of
    ``slot_codes``, the moments' scales of ``slot_appearance``) to ``load_state_dict``."""

    def __init__(self, config: TrainConfig, fit_slots: bool = True):
        self.config = c = config
        torch.manual_seed(c.seed)
        torch.set_num_threads(c.threads)
        self.device = torch.device(c.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise CometError("--device cuda was asked for but CUDA is not available")
        self.envs = make_vector_env(c.task, c.num_envs, **c.env_kwargs)
        self.eval_envs = make_vector_env(c.task, c.eval_envs, **c.env_kwargs)
        obs_space = self.envs.single_observation_space
        self.states = build_states(c.algo, c.extractor, obs_space, self.device, c.oracle_slots,
                                   c.oracle_slot_dim, c.slot_vector_scale, c.slot_codes,
                                   c.slot_appearance, c.sticky_appearance,
                                   c.extractor_overrides)
        if (c.slot_codes or c.slot_appearance) and fit_slots:
            self.states.fit(c.task, c.env_kwargs, c.slot_fit_episodes, seed=c.seed)
        if (c.model.position_octaves or c.position_loss_weight != 1.0) \
                and not self.states.has_positions:
            raise CometError("model.position_octaves and position_loss_weight read the slots' "
                             "last two dims as (x, y): they need an extractor with "
                             "slot_positions")
        slot_dim = self.states.slot_dim
        self.net = build_network(c, obs_space, self.envs.single_action_space,
                                 self.states.num_slots, slot_dim).to(self.device).eval()
        grad_steps = int(c.total_env_steps * c.replay_ratio)
        self.learner = Learner(self.net, c, self.device, grad_steps)
        self.buffer = ReplayBuffer(c.buffer_capacity)
        self.collector = Actor(self.envs, self.states, self.net,
                               search_config(c, c.num_simulations), c.context_length,
                               self.device, c.num_sampled_actions, c.segment_length,
                               record=True, seed=c.seed,
                               target_temperature=c.policy_target_temperature)
        self.evaluator = Actor(self.eval_envs, self.states, self.net,
                               search_config(c, c.eval_simulations), c.context_length,
                               self.device, c.num_sampled_actions, record=False,
                               seed=c.seed + 10_000)
        continuous, n = action_shape(self.envs.single_action_space)
        self.rng = np.random.default_rng(c.seed)
        if continuous:
            self.pad_actions = lambda k: self.rng.uniform(-1, 1, (k, n)).astype(np.float32)
        else:
            self.pad_actions = lambda k: self.rng.integers(0, n, k)
        self.counters = {"env_steps": 0, "episodes": 0, "grad_steps": 0}

    def state_dict(self) -> dict:
        state = {"net": self.net.state_dict(), "target": self.learner.target.state_dict(),
                 "optimizer": self.learner.optimizer.state_dict(),
                 "learner_steps": self.learner.steps}
        if self.config.slot_codes:
            state["slot_codebook"] = self.states.codebook
        if self.config.slot_appearance:
            state["slot_geometry_scale"] = self.states.geometry_scale
        return state

    def load_state_dict(self, state: dict) -> None:
        try:
            self.net.load_state_dict(state["net"])
            self.learner.target.load_state_dict(state["target"])
            self.learner.optimizer.load_state_dict(state["optimizer"])
            if self.config.slot_codes:
                codebook = state["slot_codebook"].cpu()
                if codebook.shape != (self.config.slot_codes, self.states.vector_dims):
                    raise ValueError(f"slot codebook of shape {tuple(codebook.shape)}")
                self.states.codebook = codebook
            if self.config.slot_appearance:
                scale = state["slot_geometry_scale"].cpu()
                if scale.shape != (2, GEOMETRY_DIMS):
                    raise ValueError(f"slot geometry scale of shape {tuple(scale.shape)}")
                self.states.geometry_scale = scale
        except (RuntimeError, KeyError, ValueError) as e:
            raise CometError(f"checkpoint does not fit this config: {e}") from e
        self.learner.steps = int(state["learner_steps"])
        torch.set_rng_state(state["torch_rng"])

    def evaluate(self, episodes: int | None = None) -> dict[str, float]:
        self.net.eval()
        return self.evaluator.evaluate(episodes or self.config.eval_episodes,
                                       self.config.temperature)

    def close(self) -> None:
        self.envs.close()
        self.eval_envs.close()


def prepare_run(out: Path, config: TrainConfig | None, resume: bool, overwrite: bool
                ) -> TrainConfig:
    if resume:
        if not (out / "config.yaml").is_file():
            raise CometError(f"nothing to resume in {out} (config.yaml is missing)")
        return config or load_config(TrainConfig, out / "config.yaml")
    fresh_run_dir(out, overwrite)
    write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))
    return config


def train(config: TrainConfig | None, out: str | Path, resume: bool = False,
          overwrite: bool = False, progress: bool = True) -> dict[str, float]:
    """Run (or resume) training; returns the final evaluation. On resume, a given
    ``config`` replaces the run's (it must fit its checkpoint)."""
    from tqdm import tqdm

    out = Path(out)
    new_config = resume and config is not None
    config = prepare_run(out, config, resume, overwrite)
    t = Trainer(config, fit_slots=not resume)
    c = config
    if resume:
        state, t.buffer, t.counters, rng_state = load_checkpoint(out, c.buffer_capacity,
                                                                 t.device)
        t.load_state_dict(state)
        t.rng.bit_generator.state = rng_state
        if new_config:  # only once the checkpoint is known to fit it
            write_text_atomic(out / "config.yaml",
                              OmegaConf.to_yaml(OmegaConf.structured(config)))
    logger = MetricsLogger(out)
    first_step = t.counters["env_steps"]
    t.collector.reset()
    owed = 0.0  # gradient steps earned by collection, not yet taken
    recent: list[bool] = []
    last = {"log": t.counters["env_steps"], "eval": t.counters["env_steps"],
            "ckpt": t.counters["env_steps"], "reanalyze": t.counters["env_steps"]}
    started, collect_time, learn_time = time.time(), 0.0, 0.0
    bar = tqdm(total=c.total_env_steps, initial=t.counters["env_steps"], unit="step",
               desc=f"train {c.algo} {c.task}", disable=not progress)
    train_metrics: dict[str, float] = {}
    final: dict[str, float] = {}
    try:
        while t.counters["env_steps"] < c.total_env_steps:
            tic = time.time()
            episodes, segments = t.collector.step(temperature=c.temperature)
            collect_time += time.time() - tic
            for seg in segments:
                t.buffer.add(seg)
            t.counters["env_steps"] += c.num_envs
            t.counters["episodes"] += len(episodes)
            recent = (recent + [e.success for e in episodes])[-100:]
            bar.update(c.num_envs)
            if t.counters["env_steps"] >= c.learning_starts and len(t.buffer) > 0:
                owed += c.num_envs * c.replay_ratio
                tic = time.time()
                while owed >= 1:
                    batch = t.buffer.sample(t.rng, c.batch_size, c.unroll_steps, c.td_steps,
                                            c.discount, t.pad_actions, c.td_age_steps)
                    train_metrics = t.learner.step(batch, t.rng)
                    t.counters["grad_steps"] += 1
                    owed -= 1
                learn_time += time.time() - tic
            steps = t.counters["env_steps"]
            if c.reanalyze_every and steps - last["reanalyze"] >= c.reanalyze_every:
                reanalyze(t.buffer, t.learner.target, search_config(c, c.num_simulations),
                          c.context_length, c.policy_target_temperature, t.rng,
                          c.reanalyze_segments,
                          t.device, c.num_sampled_actions)
                last["reanalyze"] = steps
            if steps - last["log"] >= c.log_every:
                rates = {"collect_steps_per_s": steps_rate(steps, last["log"], collect_time),
                         "success_recent": float(np.mean(recent)) if recent else 0.0,
                         "episodes": t.counters["episodes"], "buffer": len(t.buffer),
                         "grad_steps": t.counters["grad_steps"]}
                logger.log(steps, rates | {f"train/{k}": v for k, v in train_metrics.items()})
                bar.set_postfix(episodes=t.counters["episodes"],
                                success=f"{rates['success_recent']:.2f}",
                                loss=f"{train_metrics.get('loss', float('nan')):.3f}",
                                refresh=False)
                last["log"], collect_time = steps, 0.0
            out_of_time = (c.max_minutes is not None
                           and time.time() - started > 60 * c.max_minutes)
            finished = steps >= c.total_env_steps or out_of_time
            if steps - last["eval"] >= c.eval_every or finished:
                final = t.evaluate()
                logger.log(steps, {f"eval/{k}": v for k, v in final.items()})
                last["eval"] = steps
            if steps - last["ckpt"] >= c.checkpoint_every or finished:
                save_checkpoint(out, t.state_dict(), t.buffer, dict(t.counters), t.rng,
                                keep_weights=c.keep_weights)
                last["ckpt"] = steps
            if out_of_time:
                break
    finally:
        bar.close()
        logger.close()
        t.close()
    # wall and learner minutes are this invocation's (after a resume: since the resume)
    summary = {**final, "env_steps": t.counters["env_steps"],
               "session_env_steps": t.counters["env_steps"] - first_step,
               "wall_minutes": (time.time() - started) / 60, "learn_minutes": learn_time / 60}
    write_json_atomic(out / "summary.json", summary | {"config": asdict(c)})
    return summary


def steps_rate(now: int, then: int, seconds: float) -> float:
    return (now - then) / seconds if seconds > 0 else float("nan")


def evaluate_run(out: str | Path, episodes: int | None = None,
                 simulations: int | None = None, step: int | None = None) -> dict[str, float]:
    """Greedy evaluation of a run's newest checkpoint, or of the one at ``step`` env steps
    (with the run's eval_simulations unless ``simulations`` is given)."""
    out = Path(out)
    config = load_config(TrainConfig, out / "config.yaml") if (out / "config.yaml").is_file() \
        else None
    if config is None:
        raise CometError(f"{out} is not a training run (config.yaml is missing)")
    if simulations is not None:
        config = replace(config, eval_simulations=simulations)
    t = Trainer(config, fit_slots=False)
    try:  # a missing or damaged checkpoint still closes the environments
        state, step = load_weights(out, t.device, step)
        t.load_state_dict(state)
        return t.evaluate(episodes) | {"env_steps": step}
    finally:
        t.close()
