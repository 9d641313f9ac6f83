"""Does what an agent stores tell which object pays? A set-transformer probe.

A uniform random policy plays a contact task (Object Goal, Object / Property
Comparison) in 8 environments, all reset every ``--reset-every`` steps so that many
scenes are seen; each step's stored states (the config's slots exactly as COMET and
OCRL-PPO store them, temporal seeding included) are paired with the rewarded object's
position. A small transformer over the slots with a learned output token (2 layers,
64 wide, 4 heads) regresses that position on the first 80% of the frames; printed for
the held-out 20%: the RMS error and how often the object nearest the prediction is the
rewarded one (a planner that must pick the odd object needs this near 1).

    python benchmarks/target_probe.py --config configs/cpu/object_comparison.yaml \\
        --config configs/cpu/pretrained_slots.yaml \\
        slots.extractor=docs/results/2d_cpu/extractor.safetensors

(docs/results/2d_cpu/README.md: on Object Comparison the extractor's stored slots reach
0.93 against the oracle's 1.00 from 960 scenes, 0.72 against 1.00 from 96, ``--steps 300
--reset-every 25``; scenes counted by the forced resets, episodes that end on a contact
add more.)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from comet.config import load_config
from comet.train.config import TrainConfig
from comet.train.run import build_task

ROOT = Path(__file__).resolve().parents[1]
POSITION = slice(3, 5)  # x, y columns of info["objects"] (colour, shape, size, x, y)


def frames(config: TrainConfig, steps: int, reset_every: int, seed: int = 0):
    """(stored states (N, K, D), target positions (N, 2), every object's (N, M, 2))."""
    envs, eval_envs, states = build_task(config, "cpu")
    rng = np.random.default_rng(seed)
    xs, targets, objects = [], [], []
    try:
        for t in range(steps):
            if t % reset_every == 0:
                obs, info = envs.reset(seed=seed + t)
                current, raw = states.encode(obs, info.get("objects"))
            table = np.asarray(info["objects"], np.float32)  # (envs, M, columns)
            xs.append(current)
            targets.append(table[np.arange(len(table)), info["target"], POSITION])
            objects.append(table[:, :, POSITION])
            obs, _, terminated, truncated, info = envs.step(
                rng.integers(0, envs.single_action_space.n, envs.num_envs))
            current, raw = states.encode(obs, info.get("objects"), prev=raw,
                                         first=terminated | truncated)
    finally:
        envs.close()
        eval_envs.close()
    return (torch.as_tensor(np.concatenate(xs)).float(),
            torch.as_tensor(np.concatenate(targets)), torch.as_tensor(np.concatenate(objects)))


class SetProbe(nn.Module):
    def __init__(self, dim: int, width: int = 64):
        super().__init__()
        self.inp = nn.Linear(dim, width)
        self.token = nn.Parameter(torch.zeros(1, 1, width))
        layer = nn.TransformerEncoderLayer(width, 4, 4 * width, 0.0, batch_first=True,
                                           norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, 2, enable_nested_tensor=False)
        self.out = nn.Linear(width, 2)

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.token.expand(len(slots), -1, -1), self.inp(slots)], 1)
        return self.out(self.encoder(x)[:, 0])


def probe(x, target, objects, steps: int, every: int, batch: int = 64):
    """-> [(step, held-out RMS error, rate the nearest object is the target)]."""
    torch.manual_seed(0)
    n = int(0.8 * len(x))
    net = SetProbe(x.shape[-1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    rows = []
    for step in range(1, steps + 1):
        i = torch.randint(n, (batch,), generator=gen)
        loss = (net(x[i]) - target[i]).square().sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % every == 0:
            with torch.no_grad():
                guess = net(x[n:])
            nearest = (objects[n:] - guess[:, None]).norm(dim=-1).argmin(1)
            picked = objects[n:][torch.arange(len(guess)), nearest]
            rows.append((step, (guess - target[n:]).norm(dim=-1).square().mean().sqrt().item(),
                         (picked - target[n:]).norm(dim=-1).lt(1e-6).float().mean().item()))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", action="append",
                        help="config files, layered (default: Object Comparison, oracle slots)")
    parser.add_argument("--steps", type=int, default=600, help="steps of the 8 envs")
    parser.add_argument("--reset-every", type=int, default=5)
    parser.add_argument("--train-steps", type=int, default=3000)
    parser.add_argument("--every", type=int, default=1000)
    parser.add_argument("overrides", nargs="*", help="config overrides (key=value)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    configs = args.config or [str(ROOT / "configs/cpu/object_comparison.yaml")]
    config = load_config(TrainConfig, configs, ["env.num_envs=8", "eval.envs=1",
                                                *args.overrides])
    tic = time.perf_counter()
    x, target, objects = frames(config, args.steps, args.reset_every)
    scenes = args.steps // args.reset_every * config.env.num_envs
    print(f"{config.env.task}, slots {config.slots.extractor}: {len(x)} frames of at least "
          f"{scenes} scenes, stored states {tuple(x.shape[1:])} "
          f"({time.perf_counter() - tic:.0f} s)")
    for step, rms, hit in probe(x, target, objects, args.train_steps, args.every):
        print(f"  step {step}: held-out RMS error {rms:.3f}, nearest object is the rewarded "
              f"one on {hit:.2f} of frames")


if __name__ == "__main__":
    main()
