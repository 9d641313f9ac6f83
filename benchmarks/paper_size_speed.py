"""Collection and learner speed at the paper's sizes on Object Goal (K = 6 slots of 192,
8 collector envs, 10-block context, one torch thread, randomly initialised SLATE), in one
run against the same model searched the release's way (``release_way.py``: no cache,
two full passes of up to 10 blocks per simulation), and against the release's speed
recorded on this machine with these settings: 1.1 env steps/s at 25 simulations, 0.68
at 50, and 7.7 s per batch-128 learner step. Then the FLOP bound: the FLOPs of one
simulation at batch 64 and the GFLOP/s achieved, beside the GEMM peak measured here.

    python benchmarks/paper_size_speed.py [--steps 10] [--release-steps 3] [--learner-steps 3]
"""

from __future__ import annotations

import argparse
import copy
import functools
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from release_way import ReleaseWaySearch, search_both
from throughput import collection_rate, gemm_peak, gflops, learner_rate, learner_step

from comet.config import load_config
from comet.mcts import run_search
from comet.mcts.world_model_search import WorldModelSearch
from comet.slots import build_extractor, save_extractor
from comet.train.config import TrainConfig
from comet.train.run import Trainer

RELEASE = {25: 1.1, 50: 0.68}
RELEASE_LEARNER_SECONDS = 7.7
TARGET_COLLECTION, TARGET_LEARNER, TARGET_PEAK = 20.0, 3.0, 3.0
CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper" / "object_goal.yaml"


def verdict(met: bool) -> str:
    return "met" if met else "not met"


def same_search(trainer: Trainer) -> float:
    """Searches the collector's current roots with the cache and the release's way with
    its whole context kept; returns the largest difference of their root values (and
    raises if their visit counts differ): both benchmarks time the same model. The
    weights are perturbed first, since the zero-initialised heads predict constants."""
    actor = trainer.collector
    states, actions, lengths = actor.root_inputs()
    tokens = actor.net.encode(torch.as_tensor(states))
    model = copy.deepcopy(actor.net.world_model)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for param in model.parameters():
            param.add_(0.05 * torch.randn(param.shape, generator=gen))
    cached, full = search_both(model, tokens, torch.as_tensor(actions),
                               torch.as_tensor(lengths), actor.search_config)
    if not np.array_equal(cached.root_visits, full.root_visits):
        raise AssertionError("the cached and the full-context search visited differently")
    return float(np.abs(cached.root_value - full.root_value).max())


def flop_bound(trainer: Trainer, batch: int = 64, repeats: int = 3) -> tuple[float, float]:
    """(GFLOPs of one simulation, achieved GFLOP/s) of a search over ``batch`` roots with
    full 10-block histories, the network's FLOPs counted by torch's FLOP counter."""
    c = trainer.config
    model = trainer.net.world_model
    k, d = model.config.num_slots, model.config.slot_dim
    gen = torch.Generator().manual_seed(0)
    slots = torch.randn(batch, c.acting.context_length, k, d, generator=gen)
    actions = torch.randint(model.config.num_actions, (batch, c.acting.context_length - 1),
                            generator=gen)
    search = WorldModelSearch(model, c.search.num_simulations)

    def run():
        run_search(search, search.root(slots, actions), c.search, np.random.default_rng(0),
                   add_noise=False)

    flops = gflops(run)
    run()  # warm-up
    tic = time.perf_counter()
    for _ in range(repeats):
        run()
    seconds = (time.perf_counter() - tic) / repeats
    return flops / (c.search.num_simulations + 1), flops / seconds


def step_gflops(trainer: Trainer, search=None) -> float:
    """GFLOPs of one collection step (extraction and search) from the collector's
    current histories, with ``search`` in place of its own if given."""
    actor = trainer.collector
    own = actor.search
    actor.search = own if search is None else search
    result = gflops(lambda: actor.step(temperature=trainer.config.acting.temperature))
    actor.search = own
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10, help="timed collection steps, ours")
    parser.add_argument("--release-steps", type=int, default=3,
                        help="timed collection steps, the release's way")
    parser.add_argument("--warmup", type=int, default=10, help="steps that fill the histories")
    parser.add_argument("--learner-steps", type=int, default=3)
    args = parser.parse_args()
    torch.manual_seed(0)
    with tempfile.TemporaryDirectory() as tmp:
        slate = Path(tmp) / "slate.safetensors"
        save_extractor(build_extractor("slate"), slate)  # OCRL configuration, random weights
        print("COMET at paper sizes, Object Goal, random SLATE (6 x 192), 8 envs, 1 thread")
        print(f"{'simulations':>11s} {'ours':>7s} {'release way':>12s} {'ratio':>7s} "
              f"{'recorded':>9s} {'ratio':>7s} {'network share':>14s} {'load':>5s}   env steps/s")
        flops = {}
        for sims in (25, 50):
            config = load_config(TrainConfig, CONFIG, [f"slots.extractor={slate}", "threads=1",
                                                      f"search.num_simulations={sims}",
                                                      "optim.batch_size=128"])
            trainer = Trainer(config)
            ours = collection_rate(trainer, args.warmup, args.steps)
            if sims == 25:
                diff = same_search(trainer)
            release = collection_rate(trainer, args.warmup, args.release_steps,
                                      ReleaseWaySearch(trainer.net.world_model, sims))
            flops[sims] = (step_gflops(trainer),
                           step_gflops(trainer, ReleaseWaySearch(trainer.net.world_model, sims)))
            rate, way = ours["env_steps_per_s"], release["env_steps_per_s"]
            print(f"{sims:11d} {rate:7.2f} {way:12.3f} {rate / way:6.1f}x "
                  f"{RELEASE[sims]:9.2f} {rate / RELEASE[sims]:6.1f}x "
                  f"{ours['network_share']:13.0%} {os.getloadavg()[0]:5.1f}")
            if sims == 50:
                met = verdict(rate / way >= TARGET_COLLECTION)
                print(f"collection over the release's way at 50 simulations: {rate / way:.1f}x "
                      f"(target >= {TARGET_COLLECTION:.0f}x: {met})")
                seconds = learner_rate(trainer, args.learner_steps)
                learner_gflops = gflops(functools.partial(learner_step, trainer))
                speedup = RELEASE_LEARNER_SECONDS / seconds
                print(f"learner: {seconds:.2f} s per batch-128 step (H=10); release recorded "
                      f"{RELEASE_LEARNER_SECONDS} s: {speedup:.1f}x (target >= "
                      f"{TARGET_LEARNER:.0f}x: {verdict(speedup >= TARGET_LEARNER)}); "
                      f"{learner_gflops:.0f} GFLOP per step, "
                      f"{learner_gflops / seconds:.1f} GFLOP/s (load {os.getloadavg()[0]:.1f})")
                sim_gflops, achieved = flop_bound(trainer)
                peak = gemm_peak()
                print(f"FLOP bound, batch 64, 50 simulations: {sim_gflops:.3f} GFLOP per "
                      f"simulation, {achieved:.1f} GFLOP/s achieved, GEMM peak {peak:.1f} "
                      f"GFLOP/s: {peak / achieved:.1f}x below (target within "
                      f"{TARGET_PEAK:.0f}x: {verdict(peak / achieved <= TARGET_PEAK)}; load "
                      f"{os.getloadavg()[0]:.1f})")
            trainer.close()
        for sims, (mine, theirs) in flops.items():
            print(f"{sims} simulations, GFLOPs per collection step of 8 envs: ours {mine:.1f}, "
                  f"the release's way {theirs:.1f}: at equal GFLOP/s the ratio is at most "
                  f"{theirs / mine:.1f}x")
        print(f"the cached and the release-way search (whole context kept) agree on every "
              f"visit count; largest root-value difference {diff:.1e}")


if __name__ == "__main__":
    main()
