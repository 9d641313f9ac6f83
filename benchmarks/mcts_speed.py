"""Search throughput: simulations per second (trees x simulations / wall time).

(a) tree operations only, with a trivial model that returns precomputed random values,
    rewards and priors: selection, expansion, backup and the Python loop around them;
(b) with the COMET world model on CPU (paper sizes, one torch thread), 10-block root
    histories, each node evaluated on root history + path through the KV cache.

For comparison, LightZero's C++ tree measured on this machine does about 85,000 sims/s
at batch 1, 200,000 at batch 8 and 265,000 at batch 64 (5 actions, tree operations plus
its Python glue), printed beside (a) as a ratio.

    python benchmarks/mcts_speed.py [--simulations 50] [--skip-model]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from comet.mcts import NodeEval, SearchConfig, run_search
from comet.mcts.world_model_search import WorldModelSearch
from comet.model import WorldModel, WorldModelConfig

LIGHTZERO_5_ACTIONS = {1: 85_000, 8: 200_000, 64: 265_000}


class TrivialModel:
    def __init__(self, batch: int, num_actions: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        self.evals = [NodeEval(rng.normal(size=batch), rng.dirichlet(np.ones(num_actions), batch),
                               rng.normal(size=batch)) for _ in range(64)]

    def expand(self, parents, actions, paths, depths, new_node):
        return self.evals[new_node % 64]


def sims_per_second(make_root, model, config, batch, min_seconds: float) -> float:
    rng = np.random.default_rng(0)
    run_search(model, make_root(), config, rng)  # warm-up (and Numba compilation)
    searches, start = 0, time.perf_counter()
    while time.perf_counter() - start < min_seconds:
        run_search(model, make_root(), config, rng)
        searches += 1
    return searches * batch * config.num_simulations / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulations", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--skip-model", action="store_true")
    args = parser.parse_args()
    config = SearchConfig(num_simulations=args.simulations)
    print(f"(a) tree operations, trivial model, {args.simulations} simulations")
    print(f"{'actions':>7s} {'batch':>5s} {'sims/s':>10s} {'vs LightZero (5 actions)':>25s} "
          f"{'load':>5s}")
    for num_actions in (4, 5, 18):
        for batch in (1, 8, 64):
            model = TrivialModel(batch, num_actions)
            root = model.evals[0]
            rate = sims_per_second(lambda root=root: root, model, config, batch, args.seconds)
            ratio = f"{rate / LIGHTZERO_5_ACTIONS[batch]:.2f}x" if num_actions == 5 else ""
            print(f"{num_actions:7d} {batch:5d} {rate:10.0f} {ratio:>25s} "
                  f"{os.getloadavg()[0]:5.1f}")
    if args.skip_model:
        return
    torch.set_num_threads(1)
    torch.manual_seed(0)
    print(f"(b) COMET world model (K=6 x 192, E=192), CPU, 1 thread, {args.simulations} sims")
    print(f"{'actions':>7s} {'batch':>5s} {'sims/s':>10s} {'ms/search':>10s} {'load':>5s}")
    for num_actions in (4, 18):
        world_model = WorldModel(WorldModelConfig(num_actions=num_actions)).eval()
        search = WorldModelSearch(world_model, args.simulations)
        for batch in (1, 8, 64):
            slots = torch.randn(batch, 10, 6, 192)
            actions = torch.randint(0, num_actions, (batch, 9))
            rate = sims_per_second(lambda s=slots, a=actions, m=search: m.root(s, a), search,
                                   config, batch, args.seconds)
            print(f"{num_actions:7d} {batch:5d} {rate:10.0f} "
                  f"{batch * args.simulations / rate * 1e3:10.1f} {os.getloadavg()[0]:5.1f}")


if __name__ == "__main__":
    main()
