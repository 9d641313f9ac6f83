"""The training loop of COMET and UniZero, top to bottom (CleanRL style):

    collect one step in every environment (one batched search)  -> segments into replay
    gradient steps at the replay ratio                           -> learner
    every eval_every env steps: greedy evaluation on separate environments
    every checkpoint_every env steps: a resumable checkpoint

A run directory holds config.yaml, metrics.jsonl, tb/ (TensorBoard), checkpoints/ and
latest.json; ``resume=True`` continues the newest checkpoint. OCRL-PPO runs use the same
directory, schedule and checkpoints around SB3's loop (comet/baselines/ocrl_ppo.py).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from comet.config import load_config
from comet.envs import make_vector_env, pixels_optional
from comet.errors import CometError, NonFiniteError, torch_device, torch_threads
from comet.metrics import MetricsLogger
from comet.rundir import (
    LOCK,
    StopOnSigterm,
    fresh_run_dir,
    hold_run,
    write_json_atomic,
    write_text_atomic,
)
from comet.train.actor import Actor, RandomActor
from comet.train.buffer import ReplayBuffer
from comet.train.checkpoint import load_checkpoint, load_weights, save_checkpoint
from comet.train.config import OWN_SECTIONS, TrainConfig
from comet.train.learner import Learner
from comet.train.legacy import upgrade_state
from comet.train.networks import action_shape, build_network
from comet.train.reanalyze import reanalyze
from comet.train.states import build_states


def build_task(c: TrainConfig, device, fit_slots: bool = True):
    """(collection envs, evaluation envs, states) of a config: what every algorithm acts
    in and stores. ``fit_slots=False`` leaves what the states fit to a checkpoint."""
    kwargs = dict(c.env.kwargs)
    table_only = c.algo == "random" or (c.algo != "unizero" and c.slots.extractor == "oracle")
    if kwargs.get("pixels") is False and not table_only:
        raise CometError(f"env.kwargs.pixels=false leaves only the object table, and "
                         f"{c.algo} on slots.extractor={c.slots.extractor} reads pixels")
    if table_only and not kwargs.get("masks") and pixels_optional(c.env.task):
        # oracle slots read the simulator's object table, and nothing its camera: on
        # Object Reaching rendering is about 80% of a step
        kwargs.setdefault("pixels", False)
    envs = make_vector_env(c.env.task, c.env.num_envs, reward_scale=c.env.reward_scale,
                           **kwargs)
    eval_envs = make_vector_env(c.env.task, c.eval.envs, **kwargs)
    try:
        states = build_states(c.algo, c.slots, envs.single_observation_space, device,
                              envs.metadata)
        if states.needs_fit and fit_slots:
            states.fit(c.env.task, c.env.kwargs, c.slots.fit_episodes, seed=c.seed)
    except BaseException:
        envs.close()
        eval_envs.close()
        raise
    return envs, eval_envs, states


def start_trainer(c: TrainConfig, fit_slots: bool = True):
    """What every trainer does first: torch's seed, threads and device, then the task.
    Returns (device, envs, evaluation envs, states)."""
    torch.manual_seed(c.seed)
    torch_threads(c.threads)
    device = torch_device(c.device)
    return (device, *build_task(c, device, fit_slots))


def evaluate_with_bar(evaluator, episodes: int, progress: bool, desc: str,
                      temperature: float = 1.0) -> dict[str, float]:
    """``evaluator.evaluate`` (an EnvLoop's greedy protocol) with a bar over its episodes."""
    from tqdm import tqdm

    with tqdm(total=episodes, desc=desc, unit="episode", leave=False,
              disable=not progress) as bar:
        return evaluator.evaluate(episodes, temperature, on_episode=lambda: bar.update(1))


class EvaluatesWithItsEvaluator:
    """``evaluate`` for a trainer whose ``evaluator`` plays its greedy episodes itself,
    with no network mode to switch (OCRL-PPO, the random policy)."""

    def evaluate(self, episodes: int | None = None, progress: bool = False,
                 desc: str = "eval") -> dict[str, float]:
        return evaluate_with_bar(self.evaluator, episodes or self.config.eval.episodes,
                                 progress, desc)


def with_random_baseline(t, result: dict[str, float], progress: bool = False) -> dict[str, float]:
    """``result`` (a greedy evaluation by trainer ``t``) with a uniform random policy's
    success rate and return on the same environments and episode seeds."""
    rand = evaluate_with_bar(RandomActor(t.eval_envs, t.states, seed=t.evaluator.seed),
                             result["episodes"], progress, "random policy")
    return result | {"random_success_rate": rand["success_rate"], "random_return": rand["return"],
                     "random_return_se": rand["return_se"],
                     "random_timeout_rate": rand["timeout_rate"]}


def trainer_class(algo: str):
    if algo == "ocrl_ppo":
        from comet.baselines.ocrl_ppo import PPOTrainer

        return PPOTrainer
    if algo == "ocdreamer":
        from comet.baselines.ocdreamer import DreamerTrainer

        return DreamerTrainer
    if algo == "sold":
        from comet.baselines.sold import SOLDTrainer

        return SOLDTrainer
    if algo == "random":
        from comet.baselines.random_policy import RandomTrainer

        return RandomTrainer
    return Trainer


def schedule_marks(at: int, eval_every: int, checkpoint_every: int,
                   reanalyze_every: int = 1) -> dict[str, int]:
    """The steps of the last evaluation, checkpoint and reanalysis: the last multiple of
    each interval, so that a resumed run has them at the same steps as one that was never
    stopped; logging counts from ``at``."""
    return {name: at - at % every for name, every in (
        ("eval", eval_every), ("ckpt", checkpoint_every), ("reanalyze", reanalyze_every))
    } | {"log": at}


def save_run_checkpoint(out: Path, t, buffer, rng) -> None:
    check_weights(t.net)
    save_checkpoint(out, t.state_dict(), buffer, dict(t.counters), rng,
                    keep_weights=t.config.run.keep_weights)


class Trainer:
    """Everything a run needs, built from a TrainConfig (also used by ``comet eval``).
    ``fit_slots=False`` leaves what the slot states fit at a run's start (the moments'
    scales of ``slots.appearance``) to ``load_state_dict``."""

    def __init__(self, config: TrainConfig, fit_slots: bool = True):
        self.config = c = config
        self.device, self.envs, self.eval_envs, self.states = start_trainer(c, fit_slots)
        obs_space = self.envs.single_observation_space
        slot_weights = (None if self.states.layout is None
                        else self.states.layout.loss_weights(c.loss.position_weight))
        self.net = build_network(c.algo, c.model, obs_space, self.envs.single_action_space,
                                 self.states.num_slots, self.states.slot_dim
                                 ).to(self.device).eval()
        grad_steps = int(c.run.total_env_steps * c.run.replay_ratio)
        try:
            self.learner = Learner(self.net, c, self.device, grad_steps, slot_weights)
        except ValueError as e:  # an option the task's actions do not allow
            raise CometError(str(e)) from e
        self.buffer = ReplayBuffer(c.replay.capacity)
        self.collector = Actor(self.envs, self.states, self.net, c.search,
                               c.acting.context_length, self.device, c.replay.segment_length,
                               record=True, seed=c.seed,
                               policy_targets=c.acting.policy_targets,
                               compile=c.compile)
        self.evaluator = Actor(self.eval_envs, self.states, self.net,
                               replace(c.search, num_simulations=c.eval.simulations),
                               c.acting.context_length, self.device, record=False,
                               seed=c.seed + 10_000, compile=c.compile)
        continuous, n = action_shape(self.envs.single_action_space)
        self.rng = np.random.default_rng(c.seed)
        if continuous:
            self.pad_actions = lambda k: self.rng.uniform(-1, 1, (k, n)).astype(np.float32)
        else:
            self.pad_actions = lambda k: self.rng.integers(0, n, k)
        self.counters = {"env_steps": 0, "episodes": 0, "grad_steps": 0}

    def ready(self) -> bool:
        return len(self.buffer) > 0

    def train_step(self) -> dict[str, float]:
        c = self.config
        batch = self.buffer.sample(self.rng, c.optim.batch_size, c.replay.unroll_steps,
                                   c.replay.td_steps, c.search.discount, self.pad_actions,
                                   c.replay.td_age_steps)
        return self.learner.step(batch, self.rng)

    def state_dict(self) -> dict:
        state = {"net": self.net.state_dict(), "target": self.learner.target.state_dict(),
                 "optimizer": self.learner.optimizer.state_dict(),
                 "learner_steps": self.learner.steps, "slots": self.states.state_dict()}
        if self.learner.entropy is not None:
            state["entropy"] = self.learner.entropy.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        state = upgrade_state(state)
        try:
            self.net.load_state_dict(state["net"])
            self.learner.target.load_state_dict(state["target"])
            self.learner.load_optimizer_state(state["optimizer"])
            self.states.load_state_dict(state["slots"])
            if self.learner.entropy is not None:
                self.learner.entropy.load_state_dict(state["entropy"])
        except (RuntimeError, KeyError, ValueError) as e:
            raise CometError(f"checkpoint does not fit this config: {e}") from e
        self.learner.steps = int(state["learner_steps"])
        torch.set_rng_state(state["torch_rng"])

    def evaluate(self, episodes: int | None = None, progress: bool = False,
                 desc: str = "eval") -> dict[str, float]:
        """Greedy evaluation; ``progress``: a bar over its episodes."""
        self.net.eval()
        return evaluate_with_bar(self.evaluator, episodes or self.config.eval.episodes,
                                 progress, desc, self.config.acting.temperature)

    def close(self) -> None:
        self.envs.close()
        self.eval_envs.close()


# what a resumed run may change: its length, its checkpoint and log schedule, where and
# how it runs, and the sections of other algorithms; anything else would change what it
# learns partway through, with no word
RESUMABLE_CHANGES = {"run.total_env_steps", "run.max_minutes", "run.checkpoint_every",
                     "run.log_every", "run.keep_weights", "device", "threads", "compile"}


def config_changes(old: dict, new: dict, prefix: str = "") -> list[tuple[str, object, object]]:
    """(dotted key, old value, new value) for every leaf of two config dicts that differs."""
    changes = []
    for key in sorted(old.keys() | new.keys()):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            changes += config_changes(a, b, f"{prefix}{key}.")
        elif a != b:
            changes.append((f"{prefix}{key}", a, b))
    return changes


def learning_changes(old: TrainConfig, new: TrainConfig) -> list[str]:
    """"key: old -> new" for each difference between two configs that changes what a run
    learns (not those in RESUMABLE_CHANGES, nor the sections of other algorithms)."""
    unread = {k for k, algo in OWN_SECTIONS.items() if algo != new.algo}
    return [f"{key}: {a!r} -> {b!r}" for key, a, b in config_changes(asdict(old), asdict(new))
            if key not in RESUMABLE_CHANGES and key.split(".", 1)[0] not in unread]


def prepare_run(out: Path, config: TrainConfig | None, resume: bool, overwrite: bool
                ) -> TrainConfig:
    if resume:
        if not (out / "config.yaml").is_file():
            raise CometError(f"nothing to resume in {out} (config.yaml is missing)")
        stored = load_config(TrainConfig, out / "config.yaml")
        if config is None:
            return stored
        changed = learning_changes(stored, config)
        if changed:
            raise CometError(f"{out} started with another config; resuming it would change "
                             f"what it learns partway through: {'; '.join(changed)}. Resume "
                             "it with its own config.yaml, or start it afresh")
        return config
    fresh_run_dir(out, overwrite)
    write_config(out, config)
    return config


def write_config(out: Path, config: TrainConfig) -> None:
    """A run's config.yaml (what resume and evaluation read back)."""
    write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(OmegaConf.structured(config)))


def train(config: TrainConfig | None, out: str | Path, resume: bool = False,
          overwrite: bool = False, progress: bool = True) -> dict[str, float]:
    """Run (or resume) training; returns the final evaluation. On resume, a given
    ``config`` replaces the run's (it must fit its checkpoint)."""

    out = Path(out)
    new_config = resume and config is not None
    created = not out.exists()
    lock = hold_run(out)  # a folder another process trains in is refused before it changes
    config_written = False
    try:
        config = prepare_run(out, config, resume, overwrite)
        config_written = not resume
        t = trainer_class(config.algo)(config, fit_slots=not resume)
    except BaseException:
        lock.close()
        if config_written:  # a run that never started leaves nothing to resume behind
            (out / "config.yaml").unlink(missing_ok=True)
        if created or config_written:
            (out / LOCK).unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    try:
        return _train(t, config, out, resume, new_config, progress)
    finally:
        lock.close()


def _train(t, config: TrainConfig, out: Path, resume: bool, new_config: bool,
           progress: bool) -> dict[str, float]:
    """train()'s run, once its folder is held and its trainer built."""
    c = config
    has_buffer = hasattr(t, "buffer")  # the replay algorithms; PPO keeps no buffer
    if resume:
        try:
            state, buffer, t.counters, rng_state = load_checkpoint(
                out, c.replay.capacity, t.device, with_buffer=has_buffer)
            t.load_state_dict(state)
        except BaseException:
            t.close()
            raise
        if has_buffer:
            t.buffer = buffer
            t.rng.bit_generator.state = rng_state
            stored = t.buffer.segments[0].states.shape[1:] if t.buffer.segments else None
            if stored is not None and tuple(stored) != tuple(t.states.shape):
                t.close()
                raise CometError(f"checkpoint does not fit this config: its replay holds "
                                 f"states of shape {tuple(stored)}, this config makes "
                                 f"{tuple(t.states.shape)}")
        if new_config:  # only once the checkpoint is known to fit it
            write_config(out, config)
    logger = MetricsLogger(out, t.counters["env_steps"] if resume else None)
    first_step = t.counters["env_steps"]
    started = time.time()
    stop = StopOnSigterm()
    try:
        if has_buffer:
            final, learn_time = _replay_loop(t, out, logger, stop, progress)
        else:
            from comet.baselines.ocrl_ppo import run_ppo

            final, learn_time = run_ppo(t, out, logger, stop, progress)
    finally:
        stop.restore()
        logger.close()
        t.close()
    # wall and learner minutes are this invocation's (after a resume: since the resume)
    summary = {**final, "env_steps": t.counters["env_steps"],
               "session_env_steps": t.counters["env_steps"] - first_step,
               "wall_minutes": (time.time() - started) / 60, "learn_minutes": learn_time / 60}
    if stop.signalled:  # not finished: no summary.json, which marks a finished run
        return summary | {"stopped_by": "SIGTERM"}
    write_json_atomic(out / "summary.json", summary | {"config": asdict(c)})
    return summary


def _replay_loop(t, out: Path, logger: MetricsLogger, stop, progress: bool
                 ) -> tuple[dict[str, float], float]:
    """The loop of the algorithms that learn from replay (all but OCRL-PPO): a
    trainer with a collector, a buffer, ``ready()`` and ``train_step()``; returns (the
    final evaluation, seconds learning)."""
    from tqdm import tqdm

    c = t.config
    t.collector.reset()
    owed = 0.0  # gradient steps earned by collection, not yet taken
    recent: list[bool] = []
    run, replay = c.run, c.replay
    # evaluations, checkpoints and reanalyses from the last multiple of their interval,
    # so that a resumed run has them at the same steps as one that was never stopped
    last = schedule_marks(t.counters["env_steps"], c.eval.every, run.checkpoint_every,
                          max(replay.reanalyze_every, 1))
    started, collect_time, learn_time = time.time(), 0.0, 0.0
    bar = tqdm(total=run.total_env_steps, initial=t.counters["env_steps"], unit="step",
               desc=f"train {c.algo} {c.env.task}", disable=not progress)
    train_metrics: dict[str, float] = {}
    final: dict[str, float] = {}
    try:
        while t.counters["env_steps"] < run.total_env_steps:
            tic = time.time()
            episodes, segments = t.collector.step(temperature=c.acting.temperature)
            collect_time += time.time() - tic
            for seg in segments:
                t.buffer.add(seg)
            t.counters["env_steps"] += c.env.num_envs
            t.counters["episodes"] += len(episodes)
            recent = (recent + [e.success for e in episodes])[-100:]
            bar.update(c.env.num_envs)
            if t.counters["env_steps"] >= run.learning_starts and t.ready():
                owed += c.env.num_envs * run.replay_ratio
                tic = time.time()
                while owed >= 1:
                    train_metrics = t.train_step()
                    t.counters["grad_steps"] += 1
                    owed -= 1
                learn_time += time.time() - tic
            steps = t.counters["env_steps"]
            if replay.reanalyze_every and steps - last["reanalyze"] >= replay.reanalyze_every:
                reanalyze(t.buffer, t.learner.target, c.search, c.acting.context_length,
                          c.acting.policy_targets, t.rng, replay.reanalyze_segments,
                          t.device)
                last["reanalyze"] = steps
            if steps - last["log"] >= run.log_every:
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
            out_of_time = (run.max_minutes is not None
                           and time.time() - started > 60 * run.max_minutes)
            finished = steps >= run.total_env_steps or out_of_time
            # a scheduler's SIGTERM: checkpoint now (no evaluation: its grace is short)
            if (steps - last["eval"] >= c.eval.every or finished) and not stop.signalled:
                final = t.evaluate(progress=progress, desc=f"eval at {steps} env steps")
                if finished and c.eval.beside_random:
                    final = with_random_baseline(t, final, progress)
                logger.log(steps, {f"eval/{k}": v for k, v in final.items()})
                last["eval"] = steps
            if steps - last["ckpt"] >= run.checkpoint_every or finished or stop.signalled:
                save_run_checkpoint(out, t, t.buffer, t.rng)
                last["ckpt"] = steps
            if out_of_time or stop.signalled:
                break
    finally:
        bar.close()
    return final, learn_time


def check_weights(net: torch.nn.Module) -> None:
    """Never checkpoint a non-finite network: the run stops with the last good one."""
    bad = [name for name, p in net.named_parameters() if not torch.isfinite(p).all()]
    if bad:
        raise NonFiniteError(f"non-finite weights in {', '.join(bad[:3])}"
                             + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
                             + "; the last checkpoint is kept")


def steps_rate(now: int, then: int, seconds: float) -> float:
    return (now - then) / seconds if seconds > 0 else float("nan")


def evaluate_run(out: str | Path, episodes: int | None = None,
                 simulations: int | None = None, step: int | None = None,
                 progress: bool = False, beside_random: bool = False) -> dict[str, float]:
    """Greedy evaluation of a run's newest checkpoint, or of the one at ``step`` env steps
    (with the run's eval.simulations unless ``simulations`` is given). ``beside_random``:
    also a uniform random policy on the same episodes (``with_random_baseline``)."""
    out = Path(out)
    config = load_config(TrainConfig, out / "config.yaml") if (out / "config.yaml").is_file() \
        else None
    if config is None:
        raise CometError(f"{out} is not a training run (config.yaml is missing)")
    if simulations is not None:
        try:
            config = replace(config, eval=replace(config.eval, simulations=simulations))
        except ValueError as e:
            raise CometError(f"bad --simulations: {e}") from e
    t = trainer_class(config.algo)(config, fit_slots=False)
    try:  # a missing or damaged checkpoint still closes the environments
        state, step = load_weights(out, t.device, step)
        t.load_state_dict(state)
        result = t.evaluate(episodes, progress, f"eval {out} at {step} env steps") | {
            "env_steps": step}
        return with_random_baseline(t, result, progress) if beside_random else result
    finally:
        t.close()
