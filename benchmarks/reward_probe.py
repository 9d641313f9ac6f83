"""What does a COMET run's world model predict at the rewarded steps of its own replay?

Draws ``--windows`` replay windows (the learner's H unrolled steps each) from one of the
run's saved buffers and, for each of its checkpoints, prints the mean predicted reward
at the rewarded records and elsewhere, the share of rewarded records predicted above
0.5, and the mean and spread of the predicted values.

    python benchmarks/reward_probe.py --run runs/demo [--steps 15072,20000]
        [--buffer-step 20000] [--windows 2048]

With ``--offline-steps N`` a fresh learner of the run's config instead trains N gradient
steps on that fixed buffer, probed every 1,000 steps on the same windows (drawn once:
they overlap its training data); ``--rewarded-half`` draws half of each of its batches
among the windows that hold a reward (from 16 uniform candidates per batch row), to
see whether reward learning is limited by how few rewarded records uniform replay
gives (docs/decisions.md#demo).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from comet.config import load_config
from comet.train.checkpoint import load_buffer, load_weights
from comet.train.config import TrainConfig
from comet.train.run import Trainer


def stamps(run: Path, suffix: str) -> list[int]:
    return sorted(int(p.stem.split("-")[1]) for p in (run / "checkpoints").glob(f"step-*{suffix}"))


def sample(t: Trainer, rng: np.random.Generator, n: int):
    c = t.config
    return t.buffer.sample(rng, n, c.replay.unroll_steps, c.replay.td_steps, c.search.discount,
                           t.pad_actions)


def rewarded(batch) -> np.ndarray:
    """(B, H) the real steps that paid a reward."""
    return (batch.rewards != 0) & batch.mask.astype(bool)


@torch.no_grad()
def probe(t: Trainer, windows) -> dict[str, float]:
    """The predicted rewards at rewarded records and elsewhere, and the values."""
    net, h = t.net.eval(), t.config.replay.unroll_steps
    wm = net.world_model
    out = wm(net.encode(torch.as_tensor(windows.states[:, :h])),
             torch.as_tensor(windows.actions[:, :h]), 0)
    reward = wm.reward_scalar(out.dynamics.reward).numpy()
    value = wm.value_scalar(out.prediction.value).numpy()
    real = windows.mask.astype(bool)
    hit = rewarded(windows)
    rest = real & ~hit
    return {"rewarded": int(hit.sum()), "at_rewarded": float(reward[hit].mean()),
            "elsewhere": float(reward[rest].mean()),
            "above_half": float((reward[hit] > 0.5).mean()),
            "above_half_elsewhere": float((reward[rest] > 0.5).mean()),
            "value_mean": float(value[real].mean()), "value_std": float(value[real].std())}


def show(label: str, p: dict[str, float]) -> None:
    print(f"{label}: predicted reward {p['at_rewarded']:.3f} at {p['rewarded']} rewarded "
          f"records, {p['elsewhere']:.3f} elsewhere (above 0.5: {p['above_half']:.2f} / "
          f"{p['above_half_elsewhere']:.3f}); value {p['value_mean']:.3f} +- "
          f"{p['value_std']:.3f}", flush=True)


def half_rewarded(t: Trainer, rng: np.random.Generator, batch_size: int):
    """A batch half of whose windows hold a reward (fewer if the candidates lack them)."""
    pool = sample(t, rng, 16 * batch_size)
    hit = rewarded(pool).any(1)
    n = min(int(hit.sum()), batch_size // 2)
    rows = np.concatenate([np.flatnonzero(hit)[:n], np.flatnonzero(~hit)[:batch_size - n]])
    return dataclasses.replace(pool, **{
        f.name: getattr(pool, f.name)[rows] for f in dataclasses.fields(pool)
        if getattr(pool, f.name) is not None})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, required=True)
    p.add_argument("--steps", help="comma-separated checkpoints (default: every one kept)")
    p.add_argument("--buffer-step", type=int, help="whose buffer (default: the newest)")
    p.add_argument("--windows", type=int, default=2048)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--offline-steps", type=int, default=0)
    p.add_argument("--rewarded-half", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    config = load_config(TrainConfig, [args.run / "config.yaml"])
    t = Trainer(config)
    buffers = stamps(args.run, ".npz")
    if not buffers:
        raise SystemExit(f"{args.run} keeps no replay buffer (checkpoints/step-*.npz)")
    at = args.buffer_step or buffers[-1]
    t.buffer = load_buffer(args.run / "checkpoints" / f"step-{at:010d}.npz",
                           config.replay.capacity)
    windows = sample(t, np.random.default_rng(args.seed), args.windows)
    print(f"{args.run}: {args.windows} windows of the buffer at {at} env steps")
    if args.offline_steps:
        tic = time.perf_counter()
        for i in range(1, args.offline_steps + 1):
            batch = (half_rewarded(t, t.rng, config.optim.batch_size) if args.rewarded_half
                     else sample(t, t.rng, config.optim.batch_size))
            t.learner.step(batch, t.rng)
            if i % 1000 == 0:
                show(f"offline step {i} ({time.perf_counter() - tic:.0f} s)", probe(t, windows))
        return
    steps = ([int(s) for s in args.steps.split(",")] if args.steps else stamps(args.run, ".pt"))
    for step in steps:
        t.load_state_dict(load_weights(args.run, t.device, step)[0])
        show(f"checkpoint {step}", probe(t, windows))


if __name__ == "__main__":
    main()
