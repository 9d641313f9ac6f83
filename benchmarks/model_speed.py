"""Recurrent-inference latency of the COMET world model, with and without the KV cache.

Paper sizes (K=6 slots of 192, E=192, 2 layers, 8 heads), a 10-block context, batch 8
and 64, one torch thread, eval mode. "No cache" is what the authors' release does per
search expansion: a full forward over context + node to read the next slots and
reward, then another with the predicted slots appended to read policy and value.

    python benchmarks/model_speed.py [--threads 1] [--repeats 20]
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from comet.model import WorldModel, WorldModelConfig


def timed(fn, repeats: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def measure(model: WorldModel, batch: int, ctx: int, repeats: int) -> tuple[float, float]:
    """Seconds per expansion (cached, uncached) at a ``ctx``-block context."""
    k, d = model.config.num_slots, model.config.slot_dim
    slots = torch.randn(batch, ctx + 1, k, d)
    actions = torch.randint(0, 4, (batch, ctx + 1))
    _, context = model.initial_inference(slots[:, :ctx], actions[:, :ctx - 1])
    node, action = slots[:, ctx - 1], actions[:, ctx - 1]

    def cached():
        model.recurrent_inference(context, node, action)

    def uncached():
        dynamics = model(slots[:, :ctx], actions[:, :ctx]).dynamics
        imagined = torch.cat([slots[:, :ctx], dynamics.next_slots[:, -1:]], dim=1)
        model(imagined, actions[:, :ctx + 1])

    return timed(cached, repeats), timed(uncached, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--context", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = WorldModel(WorldModelConfig()).eval()
    c = model.config
    print(f"threads {args.threads}, K={c.num_slots}, D=E={c.slot_dim}, "
          f"context {args.context} blocks")
    print(f"{'batch':>5s} {'cached ms':>10s} {'no cache ms':>12s} {'speed-up':>9s} {'load':>5s}")
    for batch in (8, 64):
        with torch.no_grad():
            t_cached, t_full = measure(model, batch, args.context, args.repeats)
        print(f"{batch:5d} {t_cached * 1e3:10.2f} {t_full * 1e3:12.2f} {t_full / t_cached:8.1f}x "
              f"{os.getloadavg()[0]:5.1f}")


if __name__ == "__main__":
    main()
