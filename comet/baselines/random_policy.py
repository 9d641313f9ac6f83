"""A uniform random policy as an algorithm of a comparison (``algo=random``): the level
every score is read against, run on the comparison's own schedule so that the report
shows it beside the others with no special case.

It steps its training environments for the whole budget and learns nothing; its
evaluations are the others' protocol (the evaluation environments and episode seeds of
the same seed, ``eval.episodes`` each). Its evaluator's random numbers run on from one
evaluation to the next (a checkpoint keeps them, so a resumed run evaluates as one never
stopped), so each evaluation is a fresh draw on the same episodes and the curve shows how
much one evaluation of that many episodes moves by chance.
"""

from __future__ import annotations

import numpy as np
import torch

from comet.errors import CometError
from comet.train.actor import RandomActor
from comet.train.buffer import ReplayBuffer
from comet.train.config import TrainConfig
from comet.train.run import EvaluatesWithItsEvaluator, start_trainer


class RandomTrainer(EvaluatesWithItsEvaluator):
    """The face ``_replay_loop``, checkpoints and ``comet eval`` use (a collector, an
    empty buffer, ``ready()`` never true, state_dict, evaluate, close)."""

    def __init__(self, config: TrainConfig, fit_slots: bool = True):
        self.config = c = config
        self.device, self.envs, self.eval_envs, self.states = start_trainer(c, fit_slots)
        self.net = torch.nn.Module()  # no weights: what a checkpoint holds of it is empty
        self.buffer = ReplayBuffer(1)  # nothing is recorded, so it stays empty
        self.collector = RandomActor(self.envs, self.states, seed=c.seed)
        self.evaluator = RandomActor(self.eval_envs, self.states, seed=c.seed + 10_000)
        self.rng = np.random.default_rng(c.seed)
        self.counters = {"env_steps": 0, "episodes": 0, "grad_steps": 0}

    def ready(self) -> bool:
        return False

    def state_dict(self) -> dict:
        return {"algo": "random", "collector_rng": self.collector.rng.bit_generator.state,
                "evaluator_rng": self.evaluator.rng.bit_generator.state,
                "slots": self.states.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        if state.get("algo") != "random":
            raise CometError("checkpoint does not fit this config: it is not a random "
                             "policy's run")
        try:
            self.collector.rng.bit_generator.state = state["collector_rng"]
            self.evaluator.rng.bit_generator.state = state["evaluator_rng"]
            self.states.load_state_dict(state["slots"])
        except (KeyError, ValueError, TypeError) as e:
            raise CometError(f"checkpoint does not fit this config: {e}") from e
        torch.set_rng_state(state["torch_rng"])

    def close(self) -> None:
        self.envs.close()
        self.eval_envs.close()
