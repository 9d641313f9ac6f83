"""Shared helpers of the throughput benchmarks: time collection and learner steps of a
Trainer, and the share of search time spent in the network."""

from __future__ import annotations

import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from comet.train.run import Trainer


class TimedSearch:
    """Wraps a WorldModelSearch to add up the seconds spent in the network."""

    def __init__(self, search):
        self.search, self.seconds = search, 0.0

    def root(self, *args, **kwargs):
        tic = time.perf_counter()
        out = self.search.root(*args, **kwargs)
        self.seconds += time.perf_counter() - tic
        return out

    def expand(self, *args, **kwargs):
        tic = time.perf_counter()
        out = self.search.expand(*args, **kwargs)
        self.seconds += time.perf_counter() - tic
        return out


def collection_rate(trainer: Trainer, warmup_steps: int, steps: int,
                    search=None) -> dict[str, float]:
    """Env steps/s of the collector (search, extraction, env stepping) after warm-up
    steps that fill the histories; also the network's share of the acting time. With
    ``search``, the timed steps use that search instead of the collector's own."""
    actor = trainer.collector
    actor.reset()
    for _ in range(warmup_steps):
        for seg in actor.step(temperature=trainer.config.acting.temperature)[1]:
            trainer.buffer.add(seg)
    own = actor.search
    timed = TimedSearch(own if search is None else search)
    actor.search = timed
    tic = time.perf_counter()
    for _ in range(steps):
        for seg in actor.step(temperature=trainer.config.acting.temperature)[1]:
            trainer.buffer.add(seg)
    seconds = time.perf_counter() - tic
    actor.search = own
    return {"env_steps_per_s": steps * actor.num_envs / seconds,
            "network_share": timed.seconds / seconds}


def learner_step(trainer: Trainer) -> None:
    """One gradient step on a batch sampled from the trainer's buffer."""
    c = trainer.config
    batch = trainer.buffer.sample(trainer.rng, c.optim.batch_size, c.replay.unroll_steps,
                                  c.replay.td_steps, c.search.discount, trainer.pad_actions)
    trainer.learner.step(batch, trainer.rng)


def learner_rate(trainer: Trainer, steps: int) -> float:
    """Seconds per gradient step, replay sampling included, after one warm-up step."""
    learner_step(trainer)
    tic = time.perf_counter()
    for _ in range(steps):
        learner_step(trainer)
    return (time.perf_counter() - tic) / steps


def gemm_peak(n: int = 512, repeats: int = 20) -> float:
    """GFLOP/s of a float32 n x n matrix product on this thread (the best of repeats)."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    best = float("inf")
    for _ in range(repeats):
        tic = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - tic)
    return 2 * n**3 / best / 1e9


def gflops(fn) -> float:
    """GFLOPs of one call of ``fn()``, counted by torch's FLOP counter."""
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops() / 1e9
