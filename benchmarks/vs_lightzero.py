"""UniZero throughput on CartPole-v1 beside LightZero 0.2.0's UniZero measured on this
machine with its stock CartPole sizes (2 layers, 2 heads, embedding 64, context 8 tokens
= 4 steps), 8 collector envs, 50 simulations, batch 64, one torch thread: 12.4 env
steps/s (91% of its search time inside the network) and 13 learner iterations/s.

    python benchmarks/vs_lightzero.py [--steps 30] [--learner-steps 20]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from throughput import collection_rate, learner_rate

from comet.config import load_config
from comet.train.config import TrainConfig
from comet.train.run import Trainer

LIGHTZERO = {"env_steps_per_s": 12.4, "network_share": 0.91, "iterations_per_s": 13.0}
SETTINGS = Path(__file__).resolve().parents[1] / "configs/cpu/unizero_cartpole_lightzero.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--learner-steps", type=int, default=20)
    args = parser.parse_args()
    torch.manual_seed(0)
    trainer = Trainer(load_config(TrainConfig, SETTINGS))
    rate = collection_rate(trainer, args.warmup, args.steps)
    seconds = learner_rate(trainer, args.learner_steps)
    trainer.close()
    ours = {"env_steps_per_s": rate["env_steps_per_s"], "network_share": rate["network_share"],
            "iterations_per_s": 1.0 / seconds}
    print("UniZero on CartPole-v1, 8 envs, 50 simulations, batch 64, 1 thread")
    print(f"{'':22s} {'ours':>8s} {'LightZero':>10s} {'ratio':>7s}")
    for key in ("env_steps_per_s", "iterations_per_s"):
        print(f"{key:22s} {ours[key]:8.2f} {LIGHTZERO[key]:10.2f} "
              f"{ours[key] / LIGHTZERO[key]:6.1f}x")
    print(f"{'network share':22s} {ours['network_share']:8.0%} {LIGHTZERO['network_share']:10.0%}")


if __name__ == "__main__":
    main()
